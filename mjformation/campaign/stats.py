"""Campaign statistics: binomial bounds, distribution summaries and breakdowns by label."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import stats

Record = dict[str, Any]


def clopper_pearson_upper(k: int, n: int, confidence: float = 0.95) -> float:
    """One-sided Clopper-Pearson upper bound of a rate seen ``k`` times in ``n`` trials.

    With ``k = 0`` it is ``1 - (1 - confidence)^(1/n)``, about ``3 / n`` at 95 %.
    """
    if n <= 0:
        return 1.0
    if k >= n:
        return 1.0
    return float(stats.beta.ppf(confidence, k + 1, n - k))


def clopper_pearson_interval(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Two-sided Clopper-Pearson interval of a rate seen ``k`` times in ``n`` trials."""
    if n <= 0:
        return 0.0, 1.0
    tail = (1.0 - confidence) / 2.0
    lo = 0.0 if k == 0 else float(stats.beta.ppf(tail, k, n - k + 1))
    hi = 1.0 if k == n else float(stats.beta.ppf(1.0 - tail, k + 1, n - k))
    return lo, hi


def values(records: Sequence[Record], key: str) -> np.ndarray:
    """The non-null values of ``key`` over the records, as floats."""
    return np.array([float(r[key]) for r in records if r.get(key) is not None], dtype=float)


def quantiles(x: np.ndarray, qs: Sequence[float]) -> list[float | None]:
    """Percentiles ``qs`` (0-100) of ``x``, None when ``x`` is empty."""
    if x.size == 0:
        return [None for _ in qs]
    return [float(np.percentile(x, q)) for q in qs]


def collided(r: Record) -> bool:
    """A vehicle touched another vehicle or a box (floor contacts are not collisions)."""
    return bool(r["collisions"] > 0)


def reached(r: Record) -> bool:
    """Every vehicle reached its final target."""
    return r.get("reached_all") is True


def min_clearance(r: Record) -> float | None:
    """The episode's smallest clearance to a box or another vehicle (m)."""
    found = [
        r[k] for k in ("min_clearance_obstacle_m", "min_clearance_vehicles_m") if r[k] is not None
    ]
    return min(found) if found else None


@dataclass(frozen=True)
class Row:
    """One group of a breakdown."""

    label: str
    episodes: int
    collisions: int
    reached: int
    failed: int
    min_clearance_m: float | None
    max_tilt_deg: float | None


def breakdown(records: Sequence[Record], key: Callable[[Record], Any]) -> list[Row]:
    """Rows grouped by ``key(record)``, in sorted group order."""
    groups: dict[Any, list[Record]] = {}
    for r in records:
        groups.setdefault(key(r), []).append(r)
    rows = []
    for label in sorted(groups):
        g = groups[label]
        clear = [c for c in map(min_clearance, g) if c is not None]
        tilt = values(g, "max_tilt_deg")
        rows.append(
            Row(
                label=str(label),
                episodes=len(g),
                collisions=sum(map(collided, g)),
                reached=sum(map(reached, g)),
                failed=sum(1 for r in g if r["failed"]),
                min_clearance_m=min(clear) if clear else None,
                max_tilt_deg=float(tilt.max()) if tilt.size else None,
            )
        )
    return rows


def loss_bin(r: Record, width: float = 0.1) -> str:
    """The message-loss bin of an episode, e.g. ``"10-20 %"``."""
    k = max(0, math.ceil(r["loss_probability"] / width) - 1)  # 0.1 falls in 00-10 %
    return f"{round(100 * k * width):02d}-{round(100 * (k + 1) * width):02d} %"


def noise_bin(r: Record, width: float = 0.005) -> str:
    """The sensor position-noise bin of an episode (std, mm), e.g. ``"5-10 mm"``; exact
    sensors are ``"none"``."""
    noise = r.get("position_noise_m", 0.0)
    if noise == 0.0:
        return "none"
    k = max(0, math.ceil(noise / width) - 1)
    return f"{round(1000 * k * width):02d}-{round(1000 * (k + 1) * width):02d} mm"


def fault_bin(r: Record) -> str:
    """The degraded rotor's thrust-scale bin of an episode, e.g. ``"70-80 %"``; a healthy
    vehicle set is ``"none"``."""
    scale = r.get("rotor_fault_scale", 1.0)
    if scale >= 1.0:
        return "none"
    k = math.floor(scale * 10)
    return f"{10 * k}-{10 * (k + 1)} %"


def worst(records: Sequence[Record], count: int = 10) -> list[Record]:
    """The ``count`` worst episodes: collisions first, then other unsafe ones (floor strikes,
    broken rules, left the arena, too much tilt), then other failures, then by the smallest
    clearance."""

    def rank(r: Record) -> tuple[int, int, int, float]:
        clear = min_clearance(r)
        unsafe = r.get("status") == "unsafe"
        return (
            -int(collided(r)),
            -int(unsafe),
            -int(r["failed"]),
            np.inf if clear is None else clear,
        )

    return sorted(records, key=rank)[:count]
