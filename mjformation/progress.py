"""Liveness of a run: did every vehicle reach its target, when, and did it stall on the way.

Definitions (per vehicle, from its tracking error ``e(t) = |r(t) - target(t)|`` sampled at the
start of every control period):

* reached: ``e <= REACHED_M`` at the end of the run;
* time to reach: the first time from which ``e <= REACHED_M`` holds to the end;
* stall event: a stretch of at least ``STALL_WINDOW_S`` during which ``e > STALL_FAR_M`` and
  the error never dropped more than ``STALL_PROGRESS_M`` below its value at the stretch's
  start (no progress). Each maximal stretch counts once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

REACHED_M = 0.1
"""Final tracking error (m) at or below which a vehicle has reached its target."""
STALL_WINDOW_S = 3.0
"""Length (s) of a stretch without progress that counts as a stall."""
STALL_FAR_M = 0.5
"""Tracking error (m) above which a vehicle without progress is stalled."""
STALL_PROGRESS_M = 0.05
"""Error decrease (m) that counts as progress."""


@dataclass(frozen=True)
class VehicleProgress:
    """One vehicle's liveness figures.

    Attributes:
        reached: final tracking error <= :data:`REACHED_M`.
        time_to_reach_s: first time from which it stays within :data:`REACHED_M` (s), or None.
        final_error_m: tracking error at the end (m).
        stall_events: number of stalls.
        stalled_s: total time stalled (s).
    """

    reached: bool
    time_to_reach_s: float | None
    final_error_m: float
    stall_events: int
    stalled_s: float


def vehicle_progress(time: NDArray[np.float64], error: NDArray[np.float64]) -> VehicleProgress:
    """Liveness of one vehicle from its error ``error`` (K,) (m) at times ``time`` (K,) (s)."""
    if error.size == 0:
        return VehicleProgress(False, None, float("nan"), 0, 0.0)
    within = error <= REACHED_M
    reached = bool(within[-1])
    since = None
    if reached:
        outside = np.flatnonzero(~within)
        since = float(time[0] if outside.size == 0 else time[outside[-1] + 1])
    events, stalled = _stalls(time, error)
    return VehicleProgress(reached, since, float(error[-1]), events, stalled)


def period_progress(
    time: NDArray[np.float64],
    error: NDArray[np.float64],
    record_steps: int,
    steps_per_period: int,
    final: tuple[float, NDArray[np.float64]],
) -> tuple[VehicleProgress, ...]:
    """Liveness of every vehicle from the logged tracking errors ``error`` (T, n) (m) at times
    ``time`` (T,) (s), one record every ``record_steps`` physics steps from the first: sampled
    at the start of every period whose first step is a record, and at ``final`` = (time (s),
    (n,) errors (m)) of the last physics step, logged or not. Every logging rate that records
    each period's start (1 or ``steps_per_period`` steps, the library's and the CLI's) gives
    the same figures."""
    idx = np.flatnonzero(np.arange(time.size) * record_steps % steps_per_period == 0)
    t_final, e_final = final
    sampled_t, sampled_e = time[idx], error[idx]
    if np.isfinite(t_final) and (sampled_t.size == 0 or t_final > sampled_t[-1]):
        sampled_t = np.append(sampled_t, t_final)
        sampled_e = np.vstack([sampled_e, e_final])
    return tuple(vehicle_progress(sampled_t, sampled_e[:, i]) for i in range(sampled_e.shape[1]))


def _stalls(time: NDArray[np.float64], error: NDArray[np.float64]) -> tuple[int, float]:
    """(events, total seconds) of stalls in one error trace."""
    events, stalled, start = 0, 0.0, 0
    in_stall = False
    for k in range(error.size):
        far = error[k] > STALL_FAR_M
        progressed = error[k] < error[start] - STALL_PROGRESS_M
        if not far or progressed:
            if in_stall:
                stalled += time[k] - time[start]
            in_stall = False
            start = k
            continue
        if not in_stall and time[k] - time[start] >= STALL_WINDOW_S:
            in_stall = True
            events += 1
    if in_stall:
        stalled += time[-1] - time[start]
    return events, float(stalled)
