"""A small TOML writer for generated scenarios: what ``tomllib`` reads back exactly.

Handles the subset scenarios use: strings, booleans, integers, finite floats (written with
``repr``, the shortest text that parses back to the same double, so a saved scenario reloads
bit-identically), arrays of those and of arrays, tables and arrays of tables.
"""

from __future__ import annotations

import json
import math
from typing import Any


def dumps(data: dict[str, Any], header: str = "") -> str:
    """TOML text of ``data``; ``header`` lines are written first as ``#`` comments."""
    lines = [f"# {line}".rstrip() for line in header.splitlines()]
    _table(data, "", lines)
    return "\n".join(lines).strip("\n") + "\n"


def _table(data: dict[str, Any], path: str, lines: list[str]) -> None:
    scalars = {k: v for k, v in data.items() if not _is_table(v) and not _is_table_array(v)}
    for key, value in scalars.items():
        lines.append(f"{_key(key)} = {_value(value, f'{path}{key}')}")
    for key, value in data.items():
        full = f"{path}{_key(key)}"
        if _is_table(value):
            lines += ["", f"[{full}]"]
            _table(value, f"{full}.", lines)
        elif _is_table_array(value):
            for item in value:
                lines += ["", f"[[{full}]]"]
                _table(item, f"{full}.", lines)


def _is_table(value: Any) -> bool:
    return isinstance(value, dict)


def _is_table_array(value: Any) -> bool:
    return isinstance(value, list) and bool(value) and all(isinstance(v, dict) for v in value)


def _key(key: str) -> str:
    bare = key.replace("_", "").replace("-", "").isalnum() and key.isascii()
    return key if bare else json.dumps(key)


def _value(value: Any, path: str) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"{path}: {value} cannot be written (finite numbers only)")
        return repr(float(value))  # float(): numpy scalars repr as np.float64(...)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_value(v, path) for v in value) + "]"
    if isinstance(value, dict):
        items = ", ".join(f"{_key(k)} = {_value(v, f'{path}.{k}')}" for k, v in value.items())
        return "{ " + items + " }"
    raise TypeError(f"{path}: cannot write a {type(value).__name__} as TOML")
