"""Typed reading of one TOML table: getters that check the TOML type of each value and record
the keys they consumed, and the mapping of domain errors to the TOML path.

Range rules are the domain types' own; this module checks only what TOML can get wrong (type,
array length, NaN and infinities) and reports ``<file>: <path>: <problem>; allowed: <values>``.
"""

from __future__ import annotations

import contextlib
import difflib
import math
from collections.abc import Iterator, Sequence
from typing import Any

from mjformation.errors import FieldError, ScenarioError

REQUIRED: Any = object()
"""Default of a getter whose key must be present."""


def join(path: str, key: str | int) -> str:
    """``path`` extended by a key (``a.b``) or an index (``a[2]``)."""
    if isinstance(key, int):
        return f"{path}[{key}]"
    if not path:
        return key
    return f"{path}{key}" if key.startswith("[") else f"{path}.{key}"


def kind(value: Any) -> str:
    """Type and value, for messages."""
    text = repr(value)
    return f"{type(value).__name__} {text if len(text) <= 60 else text[:57] + '...'}"


class Table:
    """One TOML table being read.

    A getter returns ``default`` when the key is absent (raising if it is ``REQUIRED``) and
    otherwise the value, checked for its TOML type only.
    """

    def __init__(self, data: Any, path: str, file: str) -> None:
        self.path = path
        self.file = file
        if not isinstance(data, dict):
            raise self.error(path, f"expected a table, got {kind(data)}", "a TOML table")
        self.data: dict[str, Any] = data
        self.known: list[str] = []

    def error(self, path: str, problem: str, allowed: str) -> ScenarioError:
        return ScenarioError(f"{self.file}: {path or '<top level>'}: {problem}; allowed: {allowed}")

    def key(self, key: str | int) -> str:
        """Dotted path of ``key`` in this table."""
        return join(self.path, key)

    @contextlib.contextmanager
    def domain(self, path: str | None = None) -> Iterator[None]:
        """Turn a :class:`FieldError` of a domain type built here into a ScenarioError at
        ``path`` (default: this table) joined with the error's field."""
        try:
            yield
        except FieldError as exc:
            where = join(self.path if path is None else path, exc.field)
            raise self.error(where, str(exc), exc.allowed) from exc

    def lookup(self, key: str, default: Any) -> tuple[bool, Any]:
        """(present, value); raises for a missing required key."""
        self.known.append(key)
        if key in self.data:
            return True, self.data[key]
        if default is REQUIRED:
            typo = difflib.get_close_matches(key, [k for k in self.data if k not in self.known])
            hint = f" (is {typo[0]!r} a typo of it?)" if typo else ""
            raise self.error(self.key(key), f"missing required key{hint}", "see docs/scenarios.md")
        return False, default

    def number(self, key: str, default: Any = REQUIRED) -> Any:
        present, value = self.lookup(key, default)
        return self.as_number(value, self.key(key)) if present else value

    def integer(self, key: str, default: Any = REQUIRED) -> Any:
        present, value = self.lookup(key, default)
        return self.as_integer(value, self.key(key)) if present else value

    def string(self, key: str, default: Any = REQUIRED, choices: Sequence[str] = ()) -> Any:
        present, value = self.lookup(key, default)
        if not present:
            return value
        allowed = f"one of {list(choices)}" if choices else "a string"
        if not isinstance(value, str) or (choices and value not in choices):
            raise self.error(self.key(key), f"got {kind(value)}", allowed)
        return value

    def boolean(self, key: str, default: Any = REQUIRED) -> Any:
        present, value = self.lookup(key, default)
        if present and not isinstance(value, bool):
            raise self.error(self.key(key), f"got {kind(value)}", "true or false")
        return value

    def vector(self, key: str, default: Any = REQUIRED, size: int = 3) -> Any:
        present, value = self.lookup(key, default)
        return self.as_vector(value, self.key(key), size) if present else value

    def vectors(self, key: str, default: Any = REQUIRED, size: int = 3) -> Any:
        present, value = self.lookup(key, default)
        if not present:
            return value
        path = self.key(key)
        if not isinstance(value, list) or not value:
            raise self.error(path, f"got {kind(value)}", f"a non-empty array of {size}-arrays")
        return tuple(self.as_vector(v, join(path, k), size) for k, v in enumerate(value))

    def integers(self, key: str, default: Any = REQUIRED) -> Any:
        present, value = self.lookup(key, default)
        if not present:
            return value
        path = self.key(key)
        if not isinstance(value, list):
            raise self.error(path, f"got {kind(value)}", "an array of integers")
        return tuple(self.as_integer(v, join(path, k)) for k, v in enumerate(value))

    def table(self, key: str) -> Table:
        return Table(self.lookup(key, {})[1], self.key(key), self.file)

    def tables(self, key: str) -> list[Table]:
        value = self.lookup(key, [])[1]
        path = self.key(key)
        if not isinstance(value, list):
            raise self.error(path, f"got {kind(value)}", f"an array of tables ([[{path}]])")
        return [Table(v, join(path, k), self.file) for k, v in enumerate(value)]

    def close(self) -> None:
        """Reject keys nobody read, suggesting the closest known one."""
        for key in self.data:
            if key not in self.known:
                close = difflib.get_close_matches(key, self.known, n=1, cutoff=0.5)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                raise self.error(self.key(key), f"unknown key{hint}", f"keys {sorted(self.known)}")

    # ------------------------------------------------------------------ value checks

    def as_number(self, value: Any, path: str) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.error(path, f"expected a number, got {kind(value)}", "a finite number")
        try:
            number = float(value)
        except OverflowError:
            number = math.inf  # an integer beyond the float range
        if not math.isfinite(number):
            raise self.error(
                path, f"got {kind(value)} (NaN and infinities are not allowed)", "a finite number"
            )
        return number

    def as_integer(self, value: Any, path: str) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(path, f"expected an integer, got {kind(value)}", "an integer")
        return value

    def as_vector(self, value: Any, path: str, size: int) -> tuple[float, ...]:
        if not isinstance(value, list) or len(value) != size:
            raise self.error(path, f"got {kind(value)}", f"an array of {size} finite numbers")
        return tuple(self.as_number(v, join(path, k)) for k, v in enumerate(value))
