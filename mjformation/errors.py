"""Errors for bad input: a domain value out of range, and a scenario file that cannot run."""

from __future__ import annotations


class FieldError(ValueError):
    """A domain type's invariant broken by one of its fields.

    Attributes:
        field: the field's dotted path inside the object that raised, e.g. ``"times"`` or
            ``"switches[1].time"``; a reader prefixes the path of the object in its input.
        allowed: the values the field accepts, in words.
    """

    def __init__(self, field: str, message: str, allowed: str = "see docs/scenarios.md") -> None:
        super().__init__(message)
        self.field = field
        self.allowed = allowed


class ScenarioError(ValueError):
    """A scenario file that cannot run; the message names the file, the field and the fix."""
