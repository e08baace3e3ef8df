"""Constraint rows of the per-vehicle MIQP, all on the condensed increments ``dU`` (3M,).

Rows are returned in OSQP form ``l <= A x <= u`` with ``x = [dU; binaries]``. A period's plain
rows (slew, thrust, arena, speed, then the tube or the terminal rest) are written in one compiled
pass, :func:`mjformation.mpc.kernels.plain_rows`; this module holds what is built once (the
polytope, the thrust matrix, the slew bounds) and the exclusion groups.

* Thrust (Problem 1): the tilt cone ``phi <= phi_max`` is replaced by an inscribed pyramid with
  ``K`` faces whose edges lie on the cone. ``|f| <= f_max`` is made linear from the inside by
  ``K`` cap facets spanned by the top point ``(0, 0, f_max)`` and the pyramid edges cut at
  ``|f| = f_max``; every vertex lies in the ball, hence so does their hull. ``|f| >= f_min`` is
  made linear from the inside by ``f_z >= f_min``. The polytope is thus inside the true set
  ``{phi <= phi_max, f_min <= |f| <= f_max}`` and touches it at the vertices (full thrust at
  full tilt on the pyramid edges, and ``f_max`` straight up).
* Position box ``r_min <= r <= r_max`` on the predicted outputs.
* Exclusion boxes (obstacles (17)-(19), neighbours (33)-(35)): for a box ``[L, U]`` at step
  ``j`` the faces ``r_n >= U_n`` (face ``n``) and ``r_n <= L_n`` (face ``n + 3``) are relaxed by
  ``M_p b_p``; the cardinality row ``sum_p b_p <= (faces - 1)`` keeps at least one face.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mjformation.mpc.kernels import exclusion_groups as _exclusion_groups
from mjformation.mpc.kernels import row_violation, toward
from mjformation.mpc.model import PredictionModel

Array = NDArray[np.float64]

BIG_M_PAD = 0.1
"""Slack (m) added to every big-M beyond the largest violation the arena allows."""

N_FACES = 6
"""Faces of an axis-aligned exclusion box: ``r_x >= U_x, r_y >= U_y, r_z >= U_z`` then
``r_x <= L_x, r_y <= L_y, r_z <= L_z`` (the order of (17)-(18))."""


@dataclass(frozen=True)
class ThrustPolytope:
    """Inner polytope of the thrust limits, in thrust ``f`` (N, world frame) and ``u`` (m/s^2).

    Attributes:
        H: (2K+1, 3) rows on ``u``: ``H u <= h`` (K side faces, K cap facets, one floor row).
        h: (2K+1,) right-hand sides.
        u_lower: (3,) per-axis minimum of ``u`` over the polytope (m/s^2).
        u_upper: (3,) per-axis maximum of ``u`` over the polytope (m/s^2).
    """

    H: Array
    h: Array
    u_lower: Array
    u_upper: Array

    @classmethod
    def build(
        cls,
        mass: float,
        g: float,
        tilt_max_deg: float,
        thrust_min: float,
        thrust_max: float,
        faces: int,
    ) -> ThrustPolytope:
        """Pyramid with ``faces`` sides inscribed in the cone of half-angle ``tilt_max_deg``.

        Requires ``thrust_min < thrust_max cos(tilt_max)`` (checked by :class:`MPCConfig`), so
        that the floor row cuts the pyramid below its caps.
        """
        phi = np.radians(tilt_max_deg)
        half = np.pi / faces
        alpha = 2.0 * np.pi * np.arange(faces) / faces  # edge azimuths (on the cone)
        theta = alpha + half  # face-normal azimuths
        cos_t, sin_t = np.cos(theta), np.sin(theta)
        side = np.column_stack([cos_t, sin_t, -np.tan(phi) * np.cos(half) * np.ones(faces)])
        c = (1.0 - np.cos(phi)) / (np.sin(phi) * np.cos(half))
        cap = np.column_stack([c * cos_t, c * sin_t, np.ones(faces)])
        floor = np.array([[0.0, 0.0, -1.0]])
        Hf = np.vstack([side, cap, floor])
        hf = np.concatenate([np.zeros(faces), np.full(faces, thrust_max), [-thrust_min]])
        # f = m (u + g e3):  Hf m u <= hf - m g Hf e3
        H = mass * Hf
        h = hf - mass * g * Hf[:, 2]
        edge = np.column_stack([np.cos(alpha), np.sin(alpha)])
        bottom = thrust_min * np.column_stack([np.tan(phi) * edge, np.ones(faces)])
        rim = thrust_max * np.column_stack([np.sin(phi) * edge, np.full(faces, np.cos(phi))])
        top = np.array([[0.0, 0.0, thrust_max]])
        vertices_u = np.vstack([bottom, rim, top]) / mass - np.array([0.0, 0.0, g])
        return cls(H=H, h=h, u_lower=vertices_u.min(axis=0), u_upper=vertices_u.max(axis=0))

    def violation(self, u: Array) -> float:
        """Largest row violation ``max(H u - h)`` at ``u`` (3,); <= 0 inside (m/s^2 scale)."""
        return float(np.max(self.H @ u - self.h))

    def toward(self, inside: Array, target: Array) -> Array:
        """The point of the segment from ``inside`` (strictly inside) to ``target`` that is
        closest to ``target`` and still in the polytope (m/s^2)."""
        as_array = np.ascontiguousarray
        return toward(
            as_array(self.H, dtype=float),
            as_array(self.h, dtype=float),
            as_array(inside, dtype=float),
            as_array(target, dtype=float),
        )


@dataclass(frozen=True)
class Rows:
    """A block of rows on ``dU`` only: ``l <= A dU <= u`` with ``A`` (m, 3M)."""

    A: Array
    l: Array
    u: Array

    def violation(self, dU: Array) -> float:
        """Largest violation at ``dU`` (0 when satisfied, inf at a nan)."""
        as_array = np.ascontiguousarray
        A, l, u = as_array(self.A, dtype=float), as_array(self.l, dtype=float), self.u
        u, x = as_array(u, dtype=float), as_array(dU, dtype=float)
        if (
            A.ndim != 2
            or l.shape != (A.shape[0],)
            or u.shape != l.shape
            or x.shape != (A.shape[1],)
        ):
            raise ValueError(
                f"Rows.violation: need A (m, n), l and u (m,) and dU (n,), got A {A.shape}, "
                f"l {l.shape}, u {u.shape}, dU {x.shape}"
            )
        return float(row_violation(A, l, u, x))


def thrust_matrix(poly: ThrustPolytope, model: PredictionModel) -> Array:
    """The thrust rows of :func:`~mjformation.mpc.kernels.plain_rows` on ``dU``: the polytope
    on the input of every move, ``u(k-1)`` plus the increments so far (the same every
    period)."""
    return np.vstack([poly.H @ model.S[3 * i : 3 * i + 3] for i in range(int(model.moves.size))])


LATE_MOVE_RAMP = 2
"""Periods over which a plan's late increment (``MPCConfig.brake_periods``) may be realized:
it is bounded by ``LATE_MOVE_RAMP max_du``. The late move lies ``N - brake_periods`` (45)
steps ahead and is never flown as one jump: by the time it comes near, the tube QP's early
moves, each within ``max_du``, realize it as a ramp over ``LATE_MOVE_RAMP`` periods
(``max_du/2, max_du, max_du/2`` for twice the bound), which departs from the plan by about
``max_du Ts^2 / 4`` (0.1 mm at 1 m/s^2 per period), far inside the tube. Bounded by ``max_du``
alone, the late move could not absorb the braking of a plan that must end at rest, so every
plan decelerated from its first move and a vehicle trailed a moving reference (a point mass
on a 0.92 m/s circle: 0.129 m behind on average, 0.019 m with the ramp;
``tests/mpc/test_mpc_controller.py``)."""


def slew_bounds(model: PredictionModel, max_du: float) -> Array:
    """(3m,) bound on ``|du_n(k+i)|`` per axis and control step (m/s^2 per period): the thrust
    vector the attitude loop must follow changes at a bounded rate. The late move, if the model
    has one, gets :data:`LATE_MOVE_RAMP` times the bound."""
    bound = np.full(model.n_inputs, max_du)
    if model.moves.size > model.M:
        bound[3 * model.M :] *= LATE_MOVE_RAMP
    return bound


class GroupKind(enum.IntEnum):
    """What an exclusion group keeps the plan away from."""

    OBSTACLE = 0
    """A box at the time of a prediction step."""
    SWEEP = 1
    """A segment of a moving box's path after the horizon, kept from the rest point."""
    NEIGHBOUR = 2
    """A neighbour's committed position at a prediction step."""


@dataclass(frozen=True)
class ExclusionGroups:
    """Exclusion boxes that enter the MIQP, one "at least one face holds" group each.

    Attributes:
        steps: (g,) prediction step ``j`` (1..N) of each group.
        lower: (g, 3) box corner ``L`` (m, world frame), already inflated.
        upper: (g, 3) box corner ``U`` (m).
        big_m: (g, 6) big-M of each face (m), face order as :data:`N_FACES`.
        active: (g, 6) faces that some reachable point satisfies; the others can never hold
            and are left out. A group with one active face is a plain linear row.
        satisfiable: (g,) whether some reachable point satisfies some face; when one group
            is not, the MIQP is infeasible.
        key: (g, 3) who and when, per group: ``(kind, source, label)`` with ``kind`` a
            :class:`GroupKind`, ``source`` the box or neighbour index and ``label`` the
            absolute period ``k + j`` (the sweep segment for :attr:`GroupKind.SWEEP`); it
            names the same group in the next period's problem (face hints).
    """

    steps: NDArray[np.int64]
    lower: Array
    upper: Array
    big_m: Array
    active: NDArray[np.bool_]
    satisfiable: NDArray[np.bool_]
    key: NDArray[np.int64]

    @property
    def count(self) -> int:
        """Number of groups."""
        return int(self.steps.size)

    def face_rows(self, model: PredictionModel, free: Array) -> tuple[Array, Array]:
        """Face rows ``a_p' dU >= lo_p`` (before big-M) as ``(a (g, 6, 3M), lo (g, 6))``."""
        Gs = model.G.reshape(model.N, 3, model.n_inputs)[self.steps - 1]
        F = free.reshape(model.N, 3)[self.steps - 1]
        a = np.concatenate([Gs, -Gs], axis=1)
        lo = np.concatenate([self.upper - F, F - self.lower], axis=1)
        return a, lo


def face_slack(active: NDArray[np.bool_], a: Array, lo: Array, dU: Array) -> Array:
    """(g, 6) slack ``a_p' dU - lo_p`` of face rows ``(a, lo)`` (see
    :meth:`ExclusionGroups.face_rows`) at ``dU`` (m); a face holds when its slack is >= 0.
    ``-inf`` where not ``active``."""
    return np.where(active, np.einsum("gpk,k->gp", a, dU) - lo, -np.inf)


def exclusion_groups(
    key: NDArray[np.int64],
    steps: NDArray[np.int64],
    lower: Array,
    upper: Array,
    r_min: Array,
    r_max: Array,
    reach_lo: Array,
    reach_hi: Array,
    prune: bool,
) -> ExclusionGroups:
    """Big-M per face from the arena intersected with the reachable box, and pruning.

    Over the set the predictions can occupy, ``r_n`` lies in ``[lo_n, hi_n]`` with
    ``lo = max(r_min, reach_lo_j)`` and ``hi = min(r_max, reach_hi_j)``, so ``M = U_n - lo_n``
    relaxes face ``r_n >= U_n`` for every such point, and ``M = hi_n - L_n`` relaxes
    ``r_n <= L_n``; :data:`BIG_M_PAD` is added for the solver's tolerance.

    With ``prune`` (both exact: the feasible set of ``dU``, hence the optimum, is unchanged):
    a group where one face has ``M <= 0`` holds at every reachable point and is left out; a
    face that no reachable point satisfies (``hi_n < U_n`` or ``lo_n > L_n``) is left out of its
    group. A group with no satisfiable face keeps all six, and the MIQP is infeasible. One
    compiled pass (:func:`mjformation.mpc.kernels.exclusion_groups`).
    """
    f, i = np.float64, np.int64
    steps = np.asarray(steps, dtype=i).reshape(-1)
    key, lower, upper = np.asarray(key, dtype=i), np.asarray(lower, f), np.asarray(upper, f)
    r_min, r_max = np.asarray(r_min, dtype=f), np.asarray(r_max, dtype=f)
    reach_lo, reach_hi = np.asarray(reach_lo, dtype=f), np.asarray(reach_hi, dtype=f)
    g = (steps.size, 3)
    if key.shape != g or lower.shape != g or upper.shape != g:
        raise ValueError(
            f"exclusion_groups: key, lower and upper must be {g} (one row per step), got "
            f"{key.shape}, {lower.shape}, {upper.shape}"
        )
    if r_min.shape != (3,) or r_max.shape != (3,):
        raise ValueError(f"exclusion_groups: r_min and r_max must be (3,), got {r_min.shape}")
    if reach_lo.ndim != 2 or reach_lo.shape[1:] != (3,) or reach_hi.shape != reach_lo.shape:
        raise ValueError(
            f"exclusion_groups: reach_lo and reach_hi must be (N, 3), got {reach_lo.shape} and "
            f"{reach_hi.shape}"
        )
    n_steps = reach_lo.shape[0]
    if steps.size and not (steps.min() >= 1 and steps.max() <= n_steps):
        raise ValueError(
            f"exclusion_groups: steps must be prediction steps 1..{n_steps} (the rows of the "
            f"reachable box), got {steps.min()}..{steps.max()}"
        )
    return ExclusionGroups(
        *_exclusion_groups(
            key, steps, lower, upper, r_min, r_max, reach_lo, reach_hi, bool(prune), BIG_M_PAD
        )
    )


def corner_margin(speed: Array | float, other_speed: Array, segment: Array | float) -> Array:
    """Per-axis inflation (m) so that no straight or curved path between two samples that
    lie outside the inflated box enters the box inflated by the protection radius alone.

    Let each axis of the relative velocity stay within ``speed_n + other_speed_n`` (m/s) over
    a segment of ``segment`` s. Every point of the segment is within half the segment's time
    of one end sample, hence within ``(speed_n + other_speed_n) segment / 2`` of it on every
    axis; that sample lies beyond some face of the inflated box by at least 0, so the point
    lies beyond the same face of the box inflated by the protection radius. Arrays broadcast
    (one row per segment).
    """
    return (speed + np.abs(other_speed)) * segment / 2.0


def align_plan(positions: Array, stamp: float, t: float, Ts: float, N: int) -> Array:
    """A neighbour's broadcast plan, resampled at ``t + j Ts``, ``j = 1..N`` (N, 3) (m).

    ``positions[i]`` is the neighbour's predicted position at ``stamp + i Ts``. Times between
    samples interpolate linearly; times after the last sample extrapolate the last segment's
    velocity (the neighbour holds its last input, so this stays close for a few steps).
    Times before ``stamp`` use the first sample.
    """
    tau = (t - stamp) / Ts + np.arange(1, N + 1)
    tau = np.where(np.abs(tau - np.round(tau)) < 1e-9, np.round(tau), tau)
    tau = np.maximum(tau, 0.0)
    K = positions.shape[0]
    if K == 1:
        return np.repeat(positions, N, axis=0)
    i0 = np.minimum(np.floor(tau).astype(np.int64), K - 2)
    w = (tau - i0)[:, None]
    return (1.0 - w) * positions[i0] + w * positions[i0 + 1]
