"""Scenario files as TOML documents: locating, decoding, and resolving ``extends``.

``extends = "paper"`` (a built-in name) or ``extends = "base.toml"`` (a path relative to the
extending file) makes a file state only what differs from its base: tables merge key by key,
any other value (arrays, arrays of tables included) replaces the base's. A table whose ``type``
differs from the base table's replaces it whole (a ``hover`` reference keeps nothing of a
``spiral``). ``name`` is never inherited: it defaults to the stem of the file loaded.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from mjformation.errors import ScenarioError

SCENARIO_DIR = Path(__file__).resolve().parent.parent / "scenarios"
MAX_FILE_BYTES = 1024 * 1024
"""A scenario file is a few kB; a larger one is not a scenario (and TOML parsing is in memory)."""
MAX_EXTENDS_DEPTH = 8
"""Longest chain of bases."""


def builtin_scenarios() -> list[str]:
    """Names of the scenarios shipped in ``mjformation/scenarios``."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def locate(name_or_path: str | Path) -> Path:
    """The file of a built-in name (no suffix, no such file) or of a path."""
    path = Path(name_or_path)
    if path.suffix or path.exists():
        return path
    builtin = SCENARIO_DIR / f"{name_or_path}.toml"
    if not builtin.is_file():
        raise ScenarioError(
            f"{name_or_path}: no such built-in scenario; allowed: {builtin_scenarios()} "
            "or a path to a .toml file"
        )
    return builtin


def _decode(path: Path) -> dict[str, Any]:
    try:
        with path.open("rb") as handle:
            raw = handle.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read ({exc.strerror})") from exc
    if len(raw) > MAX_FILE_BYTES:
        raise ScenarioError(f"{path}: larger than {MAX_FILE_BYTES} bytes; not a scenario file")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(
            f"{path}: not UTF-8 text (byte {exc.start}: {raw[exc.start : exc.start + 1]!r}); "
            "allowed: a TOML file in UTF-8"
        ) from exc
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from exc
    except RecursionError as exc:  # tomllib recurses per nesting level
        raise ScenarioError(f"{path}: not valid TOML: nested too deeply") from exc


def merge(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    """``override`` on top of ``base``: tables merge key by key (unless their ``type``
    differs), every other value replaces."""
    out = dict(base)
    for key, value in override.items():
        below = out.get(key)
        if (
            isinstance(value, dict)
            and isinstance(below, dict)
            and value.get("type", below.get("type")) == below.get("type")
        ):
            out[key] = merge(below, value)
        else:
            out[key] = value
    return out


def _base_path(value: Any, path: Path) -> Path:
    if not isinstance(value, str) or not value:
        raise ScenarioError(
            f"{path}: extends: got {value!r}; allowed: a built-in name {builtin_scenarios()} "
            "or a path relative to this file"
        )
    if Path(value).suffix or "/" in value:
        base = path.parent / value
        if not base.is_file():
            raise ScenarioError(f"{path}: extends: {base}: no such file")
        return base
    try:
        return locate(value)
    except ScenarioError as exc:
        raise ScenarioError(f"{path}: extends: {exc}") from exc


def read_document(path: Path, chain: tuple[Path, ...] = ()) -> dict[str, Any]:
    """The document of ``path`` with its ``extends`` chain resolved (``extends`` removed)."""
    data = _decode(path)
    if "extends" not in data:
        return data
    base = _base_path(data.pop("extends"), path)
    resolved = base.resolve()
    if resolved in chain or resolved == path.resolve():
        raise ScenarioError(f"{path}: extends: {base} extends itself through its bases")
    if len(chain) >= MAX_EXTENDS_DEPTH:
        raise ScenarioError(f"{path}: extends: more than {MAX_EXTENDS_DEPTH} bases in a chain")
    inherited = read_document(base, (*chain, path.resolve()))
    inherited.pop("name", None)
    return merge(inherited, data)
