"""The paper's Figures 7-10 and a clearance plot, drawn from a run's log (matplotlib, Agg).

Figure 7: 3D trajectories with the obstacle boxes; Figure 8: the 2D projections; Figure 9:
realized and commanded inclination against ``phi_max``; Figure 10: commanded thrust magnitude
against its limits; plus the geometric clearances over time. All vehicles on every figure.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

from mjformation.obstacles import Box

if TYPE_CHECKING:
    from mjformation.sim import SimLog


@dataclass(frozen=True)
class Limits:
    """Limits drawn on the figures.

    Attributes:
        tilt_max_deg: the inclination limit ``phi_max`` (deg).
        thrust_min: smallest commanded thrust magnitude (N).
        thrust_max: largest commanded thrust magnitude (N).
    """

    tilt_max_deg: float = 30.0
    thrust_min: float = 2.0
    thrust_max: float = 20.0


_AXES = ("x", "y", "z")


def _colour(i: int) -> tuple[float, float, float, float]:
    return plt.get_cmap("tab10")(i % 10)


# Corner c of a box has coordinate k at the upper face when bit k of c is set; each face lists
# its four corners in order around it.
_FACES = ((0, 2, 6, 4), (1, 3, 7, 5), (0, 1, 5, 4), (2, 3, 7, 6), (0, 1, 3, 2), (4, 5, 7, 6))


def _box_faces(lower: np.ndarray, upper: np.ndarray) -> list[list[np.ndarray]]:
    corners = [np.where([(c >> k) & 1 for k in range(3)], upper, lower) for c in range(8)]
    return [[corners[c] for c in face] for face in _FACES]


def trajectories_3d(log: SimLog, obstacles: Sequence[Box]) -> Figure:
    """Figure 7: realized (solid) and desired (dashed) CoM paths with the obstacles (m)."""
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    for box in obstacles:
        lower, upper = box.at(0.0)
        ax.add_collection3d(
            Poly3DCollection(_box_faces(lower, upper), facecolor="grey", alpha=0.35, edgecolor="k")
        )
    for i in range(log.position.shape[1]):
        c = _colour(i)
        p = log.position[:, i]
        ax.plot(p[:, 0], p[:, 1], p[:, 2], color=c, label=f"vehicle {i + 1}")
        r = log.target[:, i]
        ax.plot(r[:, 0], r[:, 1], r[:, 2], color=c, linestyle="--", linewidth=0.8)
        ax.scatter(*p[0], color=c, marker="o")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.set_title("Formation flight (solid: realized, dashed: reference)")
    ax.legend(loc="upper left")
    return fig


def projections_2d(log: SimLog, obstacles: Sequence[Box]) -> Figure:
    """Figure 8: the paths projected on the x-y, x-z and y-z planes with the obstacles (m)."""
    fig, axes = plt.subplots(1, 3, figsize=(15, 5))
    for ax, (a, b) in zip(axes, ((0, 1), (0, 2), (1, 2)), strict=True):
        for box in obstacles:
            lower, upper = box.at(0.0)
            ax.add_patch(
                Rectangle(
                    (lower[a], lower[b]),
                    upper[a] - lower[a],
                    upper[b] - lower[b],
                    facecolor="grey",
                    alpha=0.4,
                    edgecolor="k",
                )
            )
        for i in range(log.position.shape[1]):
            c = _colour(i)
            ax.plot(log.position[:, i, a], log.position[:, i, b], color=c, label=f"vehicle {i + 1}")
            ax.plot(log.target[:, i, a], log.target[:, i, b], color=c, linestyle="--", lw=0.8)
        ax.set_xlabel(f"{_AXES[a]} (m)")
        ax.set_ylabel(f"{_AXES[b]} (m)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
    axes[0].legend()
    fig.suptitle("Projections (solid: realized, dashed: reference)")
    fig.tight_layout()
    return fig


def _per_vehicle_axes(n: int, title: str) -> tuple[Figure, np.ndarray]:
    fig, axes = plt.subplots(n, 1, figsize=(9, 2.4 * n), sharex=True, squeeze=False)
    fig.suptitle(title)
    return fig, axes[:, 0]


def tilt(log: SimLog, limits: Limits) -> Figure:
    """Figure 9: realized and commanded inclination ``phi`` (deg) against ``phi_max``."""
    n = log.position.shape[1]
    fig, axes = _per_vehicle_axes(n, "Inclination angle")
    for i, ax in enumerate(axes):
        ax.plot(log.time, log.tilt_deg[:, i], color=_colour(i), label="realized")
        ax.step(
            log.control_time,
            log.commanded_tilt_deg[:, i],
            where="post",
            color="k",
            lw=0.7,
            label="commanded",
        )
        ax.axhline(limits.tilt_max_deg, color="r", linestyle="--", label="phi_max")
        ax.set_ylabel(f"phi{i + 1} (deg)")
        ax.grid(True, alpha=0.3)
    return _finish_per_vehicle(fig, axes)


def _finish_per_vehicle(fig: Figure, axes: np.ndarray) -> Figure:
    """Legend on the top panel, time axis on the bottom one, tight layout."""
    axes[0].legend(loc="upper right")
    axes[-1].set_xlabel("t (s)")
    fig.tight_layout()
    return fig


def thrust(log: SimLog, limits: Limits) -> Figure:
    """Figure 10: commanded thrust magnitude ``|f|`` (N) against ``f_min`` and ``f_max``."""
    n = log.position.shape[1]
    fig, axes = _per_vehicle_axes(n, "Commanded thrust magnitude")
    for i, ax in enumerate(axes):
        ax.step(log.control_time, log.commanded_thrust[:, i], where="post", color=_colour(i))
        ax.axhline(limits.thrust_min, color="r", linestyle="--", label="f_min, f_max")
        ax.axhline(limits.thrust_max, color="r", linestyle="--")
        ax.set_ylabel(f"f{i + 1} (N)")
        ax.grid(True, alpha=0.3)
    return _finish_per_vehicle(fig, axes)


def clearance(log: SimLog) -> Figure:
    """Geometric clearances (m) over time: vehicle-obstacle and vehicle-vehicle."""
    fig, (ax_o, ax_v) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for i in range(log.clearance_obstacle.shape[1]):
        ax_o.plot(
            log.time, log.clearance_obstacle[:, i], color=_colour(i), label=f"vehicle {i + 1}"
        )
    for p, (i, j) in enumerate(log.pairs):
        ax_v.plot(log.time, log.clearance_vehicles[:, p], label=f"vehicles {i + 1}-{j + 1}")
    for ax, what in ((ax_o, "to obstacles"), (ax_v, "between vehicles")):
        ax.axhline(0.0, color="r", lw=0.8)
        ax.set_ylabel(f"clearance {what} (m)")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right")
    ax_v.set_xlabel("t (s)")
    fig.suptitle(f"Clearance on the collision geometry (capped at {log.distmax:g} m)")
    fig.tight_layout()
    return fig


def write_figures(
    log: SimLog, obstacles: Sequence[Box], out_dir: str | Path, limits: Limits
) -> list[Path]:
    """Draws all figures and saves them as PNG files in ``out_dir``; returns their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    figures = {
        "fig7_trajectories_3d.png": trajectories_3d(log, obstacles),
        "fig8_projections.png": projections_2d(log, obstacles),
        "fig9_tilt.png": tilt(log, limits),
        "fig10_thrust.png": thrust(log, limits),
        "clearance.png": clearance(log),
    }
    paths = []
    for name, fig in figures.items():
        path = out / name
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths
