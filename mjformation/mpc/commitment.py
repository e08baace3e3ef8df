"""Committed plans and the schedule on which vehicles may change them.

Every vehicle always holds a *committed plan*: CoM positions at whole control periods that end
at rest (velocity 0 at the last step, held there forever), checked against every neighbour's
committed plan and every obstacle when it was made. It broadcasts that plan every period and
flies within ``tube_radius`` of it (the tube QP of :mod:`mjformation.mpc.controller`), so its
neighbours can plan around the plan alone.

A vehicle replaces its plan only in its own commit window of a fixed round-robin schedule
(:class:`CommitSchedule`), at most once per window, and only when it holds, for every
neighbour, a message that settles that neighbour's last window: sent after the window closed,
or carrying a plan committed in it. Its view of every committed plan is then exact, and no
other vehicle changes its plan while this one's new plan travels (windows are at least the bus
latency apart). Two committed plans are therefore never made against each other's stale
versions, which is what lets symmetric set-ups collide when every vehicle replans at once. On a
bus that loses messages, windows are two periods long and start one period further apart than
the latency (by default; ``comms.slot_margin`` sets the extra periods): a vehicle whose view is
stale in the window's first period tries again in its second, and a plan committed in the
first has two send periods to reach the next vehicle in time. See docs/safety.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mjformation.values import is_whole

Array = NDArray[np.float64]


@dataclass(frozen=True)
class CommitSchedule:
    """Round-robin commit windows: vehicle ``i`` may commit, once, in the ``window`` periods
    from each ``k`` with ``k mod (n spacing) == i spacing`` (its slots).

    Attributes:
        n: number of vehicles.
        spacing: periods between consecutive slots (>= 1).
        window: periods from a slot in which its vehicle may commit (1 <= window <= spacing).
            ``spacing - window + 1`` must be at least the bus latency (periods from a send to
            the first period a receiver acts on it), so that a plan committed in the last
            period of a window reaches every receiver that hears it by the next slot;
            :meth:`for_bus` sees to it.
    """

    n: int
    spacing: int = 1
    window: int = 1

    def __post_init__(self) -> None:
        if not all(is_whole(v) for v in (self.n, self.spacing, self.window)) or not (
            self.n >= 1 and 1 <= self.window <= self.spacing
        ):
            raise ValueError(
                f"CommitSchedule: need integers n >= 1 vehicles, spacing >= 1 period and "
                f"1 <= window <= spacing, got n = {self.n!r}, spacing = {self.spacing!r}, "
                f"window = {self.window!r}"
            )

    @classmethod
    def for_bus(
        cls,
        n: int,
        delay_periods: int,
        loss_probability: float = 0.0,
        slot_margin: int | None = None,
    ) -> CommitSchedule:
        """The schedule for ``n`` vehicles on a bus with ``delay_periods`` of delay: slots
        ``max(1, delay_periods)`` apart (the latency: every vehicle receives before anyone
        sends) plus ``slot_margin`` periods, by default 1 on a bus that can lose messages and 0
        on a lossless one; each window is the slot and its margin (``slot_margin + 1``
        periods), so the last period of a window is still the latency before the next slot."""
        if slot_margin is None:
            slot_margin = 1 if loss_probability > 0.0 else 0
        if not is_whole(slot_margin) or slot_margin < 0:
            raise ValueError(
                f"CommitSchedule: slot_margin must be an integer >= 0 periods, got {slot_margin!r}"
            )
        return cls(n, max(1, delay_periods) + slot_margin, slot_margin + 1)

    @property
    def cycle(self) -> int:
        """Periods between two slots of the same vehicle."""
        return self.n * self.spacing

    def window_start(self, vehicle: int, k: int) -> int | None:
        """The slot whose window holds period ``k`` (``k`` itself when it is a slot), None when
        ``k`` is outside ``vehicle``'s windows."""
        into = (k - vehicle * self.spacing) % self.cycle
        return k - into if into < self.window else None

    def may_commit(self, vehicle: int, k: int, committed: int) -> bool:
        """Whether period ``k`` lies in a window of ``vehicle`` whose vehicle has not yet
        committed in it (``committed``: the period of its committed plan)."""
        start = self.window_start(vehicle, k)
        return start is not None and committed < start

    def last_slot(self, vehicle: int, k: int) -> int:
        """The last slot of ``vehicle`` strictly before period ``k`` (-1: none yet, the
        pre-flight plan holds)."""
        offset = vehicle * self.spacing
        if k <= offset:
            return -1
        return offset + ((k - 1 - offset) // self.cycle) * self.cycle

    def settles(self, vehicle: int, k: int, sent: int, origin: int) -> bool:
        """Whether a message of ``vehicle`` sent in period ``sent`` with a plan committed in
        period ``origin`` is its committed plan as of period ``k`` outside its window: sent
        after its last window before ``k`` closed, or sent in it with a plan committed in it
        (a window has at most one commit)."""
        slot = self.last_slot(vehicle, k)
        if slot < 0:
            return True  # no window yet: the pre-flight plan holds
        return sent >= slot + self.window - 1 or (sent >= slot and origin >= slot)


@dataclass(frozen=True)
class CommittedPlan:
    """A plan a vehicle has promised to fly within its tube.

    Attributes:
        period: control period index ``k_c`` of ``positions[0]``.
        positions: (K, 3) CoM positions (m, world) at periods ``k_c .. k_c + K - 1``; at rest
            from the last one on.
    """

    period: int
    positions: Array

    @classmethod
    def rest(cls, period: int, position: Array) -> CommittedPlan:
        """Rest at ``position`` (3,) from ``period`` on (the pre-flight plan; a read-only
        copy, as a broadcast plan must stay what it was when first sent)."""
        positions = np.array(position, dtype=float).reshape(1, 3)
        positions.flags.writeable = False
        return cls(period, positions)

    def position(self, k: int) -> Array:
        """(3,) the promised position at period ``k`` (m): as :meth:`at` gives it (a copy)."""
        return self.positions[min(max(k - self.period, 0), len(self.positions) - 1)].copy()

    def at(self, k: int, steps: int) -> Array:
        """(steps, 3) promised positions at periods ``k + 1 .. k + steps`` (m): the plan, then
        its rest point (and its first point before ``k_c``)."""
        first = k - self.period + 1
        if first >= 0:  # the plan from ``first`` on, then its rest point
            out = np.empty((steps, 3))
            inside = min(max(len(self.positions) - first, 0), steps)
            out[:inside] = self.positions[first : first + inside]
            out[inside:] = self.positions[-1]
            return out
        idx = first + np.arange(steps)
        # minimum(maximum()) is np.clip without its 10 us of checks (several calls a period)
        return self.positions[np.minimum(np.maximum(idx, 0), len(self.positions) - 1)]
