"""Committed plans and the schedule on which vehicles may change them.

Every vehicle always holds a *committed plan*: CoM positions at whole control periods that end
at rest (velocity 0 at the last step, held there forever), checked against every neighbour's
committed plan and every obstacle when it was made. It broadcasts that plan every period and
flies within ``tube_radius`` of it (the tube QP of :mod:`mjformation.mpc.controller`), so its
neighbours can plan around the plan alone.

A vehicle replaces its plan only in its own commit slot of a fixed round-robin schedule
(:class:`CommitSchedule`), and only when it holds, for every neighbour, a message sent at or
after that neighbour's last slot: its view of every committed plan is then exact, and no other
vehicle changes its plan while this one's new plan travels (slots are at least the bus
latency apart). Two committed plans are therefore never made against each other's stale
versions, which is what lets symmetric set-ups collide when every vehicle replans at once. On a
bus that loses messages, slots are one period further apart than the latency (by default;
``comms.slot_margin`` sets it): the plan a vehicle sends in its slot then has two chances to
reach the next vehicle in time, not one, so that vehicle finds its view stale with probability
``p^2`` instead of ``p`` (loss ``p``), at the price of a longer cycle. See docs/safety.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mjformation.values import is_whole

Array = NDArray[np.float64]


@dataclass(frozen=True)
class CommitSchedule:
    """Round-robin commit slots: vehicle ``i`` may commit in the periods ``k`` with
    ``k mod (n spacing) == i spacing``.

    Attributes:
        n: number of vehicles.
        spacing: periods between consecutive slots (>= 1). It must be at least the bus
            latency (periods from a send to the first period a receiver acts on it), so that
            a plan committed in one slot reaches every receiver that hears it before the next
            slot; :meth:`for_bus` sees to it.
    """

    n: int
    spacing: int = 1

    def __post_init__(self) -> None:
        if not is_whole(self.n) or not is_whole(self.spacing) or self.n < 1 or self.spacing < 1:
            raise ValueError(
                f"CommitSchedule: need integers n >= 1 vehicles and spacing >= 1 period, "
                f"got n = {self.n!r}, spacing = {self.spacing!r}"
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
        sends) plus ``slot_margin`` periods, by default 1 on a bus that can lose messages (two
        chances for a slot's plan to reach the next vehicle in time) and 0 on a lossless one."""
        if slot_margin is None:
            slot_margin = 1 if loss_probability > 0.0 else 0
        if not is_whole(slot_margin) or slot_margin < 0:
            raise ValueError(
                f"CommitSchedule: slot_margin must be an integer >= 0 periods, got {slot_margin!r}"
            )
        return cls(n, max(1, delay_periods) + slot_margin)

    @property
    def cycle(self) -> int:
        """Periods between two slots of the same vehicle."""
        return self.n * self.spacing

    def is_slot(self, vehicle: int, k: int) -> bool:
        """Whether period ``k`` is ``vehicle``'s commit slot."""
        return k % self.cycle == vehicle * self.spacing

    def last_slot(self, vehicle: int, k: int) -> int:
        """The last slot of ``vehicle`` strictly before period ``k`` (-1: none yet, the
        pre-flight plan holds)."""
        offset = vehicle * self.spacing
        if k <= offset:
            return -1
        return offset + ((k - 1 - offset) // self.cycle) * self.cycle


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
        """Rest at ``position`` (3,) from ``period`` on (the pre-flight plan)."""
        return cls(period, np.asarray(position, dtype=float).reshape(1, 3))

    def at(self, k: int, steps: int) -> Array:
        """(steps, 3) promised positions at periods ``k + 1 .. k + steps`` (m): the plan, then
        its rest point (and its first point before ``k_c``)."""
        idx = k - self.period + np.arange(1, steps + 1)
        # minimum(maximum()) is np.clip without its 10 us of checks (several calls a period)
        return self.positions[np.minimum(np.maximum(idx, 0), len(self.positions) - 1)]
