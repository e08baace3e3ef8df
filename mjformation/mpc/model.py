"""Incremental-input double-integrator model (36)-(49) and prediction matrices (50)-(52).

State ``x = [r_x v_x r_y v_y r_z v_z]`` (world frame, m and m/s), input ``u = f/m - g e3``
(m/s^2), output ``y = r`` (m). The incremental form uses ``xi = [x(k) - x(k-1); y(k)]`` (9,)
and the input increment ``du(k) = u(k) - u(k-1)``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mjformation.mpc.kernels import trajectory

Array = NDArray[np.float64]


def discrete_double_integrator(Ts: float) -> tuple[Array, Array, Array]:
    """Zero-order-hold discretization (42)-(44) of (37)-(41) with period ``Ts`` (s).

    Returns ``(Ad (6,6), Bd (6,3), Cd (3,6))``. ``Bd`` holds ``Ts^2/2`` in the position rows
    (0.0002 for Ts = 0.02 s), which is the exact discretization the paper prints.
    """
    Ad = np.eye(6)
    Bd = np.zeros((6, 3))
    Cd = np.zeros((3, 6))
    for axis in range(3):
        p, v = 2 * axis, 2 * axis + 1
        Ad[p, v] = Ts
        Bd[p, axis] = 0.5 * Ts**2
        Bd[v, axis] = Ts
        Cd[axis, p] = 1.0
    return Ad, Bd, Cd


def incremental_model(Ts: float) -> tuple[Array, Array, Array]:
    """Incremental-input model (45)-(49): ``(A~ (9,9), B~ (9,3), C~ (3,9))``."""
    Ad, Bd, Cd = discrete_double_integrator(Ts)
    At = np.zeros((9, 9))
    At[:6, :6] = Ad
    At[6:, :6] = Cd @ Ad
    At[6:, 6:] = np.eye(3)
    Bt = np.vstack([Bd, Cd @ Bd])
    Ct = np.hstack([np.zeros((3, 6)), np.eye(3)])
    return At, Bt, Ct


def incremental_state(
    position: Array, velocity: Array, prev_position: Array, prev_velocity: Array
) -> Array:
    """``xi(k) = [x(k) - x(k-1); y(k)]`` (9,) from the current and previous states (m, m/s)."""
    x = interleave(position, velocity)
    x_prev = interleave(prev_position, prev_velocity)
    return np.concatenate([x - x_prev, position])


def interleave(position: Array, velocity: Array) -> Array:
    """The paper's state ordering ``[r_x v_x r_y v_y r_z v_z]`` from (3,) position and velocity."""
    x = np.empty(6)
    x[0::2] = position
    x[1::2] = velocity
    return x


@dataclass(frozen=True)
class PredictionModel:
    """``Y = G dU + Phi xi(k)`` (50)-(52) over ``N`` prediction and ``M`` control steps.

    ``Y`` stacks the predicted positions ``y(k+1) .. y(k+N)`` (3N,), ``dU`` the increments
    ``du(k) .. du(k+M-1)`` (3M,); ``du = 0`` after ``M`` steps, so ``u`` is then held.
    ``F = Phi @ xi`` is the free response (52).

    Attributes:
        Ts: control period (s).
        N: prediction horizon (steps).
        M: control horizon (steps), ``1 <= M <= N``.
        G: (3N, 3M) forced-response matrix (51).
        Phi: (3N, 9) free-response matrix, ``F = Phi xi``.
        S: (3M, 3M) block lower-triangular ones: ``U - 1 (x) u(k-1) = S dU`` stacks the
            absolute inputs ``u(k) .. u(k+M-1)`` relative to ``u(k-1)``.
        reach_gain: (N,) position change of any axis at step ``j`` per unit change of that
            axis' input, all ``M`` inputs moved together: ``(j Ts)^2 / 2`` for this model (s^2).
        Gv: (3N, 3m) velocity response: ``v(k+j) = v(k) + j dv(k) + (Gv dU)_j`` with
            ``dv(k) = v(k) - v(k-1)`` the velocity part of ``xi`` (s).
        moves: (m,) the prediction steps at which ``dU`` holds an increment: ``0 .. M-1``,
            then the optional late ``brake_step`` (``m = M`` or ``M + 1``). Matrices with a
            ``3M`` dimension above have ``3m`` with the late move.
    """

    Ts: float
    N: int
    M: int
    G: Array
    Phi: Array
    S: Array
    reach_gain: Array
    Gv: Array
    moves: NDArray[np.int64]

    @property
    def n_inputs(self) -> int:
        """Length of ``dU``: 3 per move."""
        return 3 * int(self.moves.size)

    @classmethod
    @functools.lru_cache(maxsize=256)
    def build(cls, Ts: float, N: int, M: int, brake_step: int | None = None) -> PredictionModel:
        """Build the matrices for period ``Ts`` (s), horizons ``N >= M >= 1``, and optionally
        one late increment at step ``brake_step`` (``M <= brake_step < N``). Built once per
        arguments and shared (the tube QPs' aligned late steps, every vehicle): its arrays are
        read-only."""
        if not (Ts > 0 and np.isfinite(Ts)):
            raise ValueError(f"PredictionModel: Ts = {Ts} must be a positive number of seconds")
        if not 1 <= M <= N:
            raise ValueError(f"PredictionModel: need 1 <= M <= N, got M = {M}, N = {N}")
        if brake_step is not None and not M <= brake_step < N:
            raise ValueError(
                f"PredictionModel: need M <= brake_step < N, got {brake_step} (M = {M}, N = {N})"
            )
        At, Bt, Ct = incremental_model(Ts)
        Phi = np.zeros((3 * N, 9))
        markov = np.zeros((N, 3, 3))  # C~ A~^i B~, i = 0..N-1
        power = np.eye(9)
        for i in range(N):
            markov[i] = Ct @ power @ Bt
            power = At @ power
            Phi[3 * i : 3 * i + 3] = Ct @ power
        moves = np.arange(M) if brake_step is None else np.append(np.arange(M), brake_step)
        G = np.zeros((3 * N, 3 * moves.size))
        for j in range(N):
            for c, move in enumerate(moves.tolist()):
                if move <= j:
                    G[3 * j : 3 * j + 3, 3 * c : 3 * c + 3] = markov[j - move]
        S = np.kron(np.tril(np.ones((moves.size, moves.size))), np.eye(3)).astype(np.float64)
        # Moving every input of axis 0 by one unit is dU = e_0 (x) (1, 0, ..., 0).
        reach_gain = G[0::3, 0].copy()
        # dv(k+i) = dv(k) + Ts sum_{l < i} du(k+l), so v(k+j) - v(k) - j dv(k)
        # = Ts sum_l (j - l) du(k+l) over the moves l < j.
        lag = np.arange(1, N + 1)[:, None] - moves[None, :]
        Gv = np.kron(Ts * np.maximum(lag, 0), np.eye(3))
        for array in (G, Phi, S, reach_gain, Gv, moves):
            array.flags.writeable = False
        return cls(Ts=Ts, N=N, M=M, G=G, Phi=Phi, S=S, reach_gain=reach_gain, Gv=Gv, moves=moves)

    def positions(self, xi: Array, dU: Array) -> Array:
        """Predicted positions ``y(k+1) .. y(k+N)`` as (N, 3) (m) for increments ``dU`` (3M,)."""
        return self.trajectory(xi, dU)[1:]

    def trajectory(self, xi: Array, dU: Array) -> Array:
        """(N+1, 3) positions ``y(k) .. y(k+N)`` (m): now (from ``xi``), then as predicted for
        increments ``dU`` (3M,)."""
        as_array = np.ascontiguousarray
        return trajectory(self.G, self.Phi, as_array(xi, dtype=float), as_array(dU, dtype=float))

    def free_velocity(self, xi: Array, velocity: Array) -> Array:
        """(3N,) predicted velocities ``v(k+1) .. v(k+N)`` with ``u`` held (m/s), from ``xi``
        and the current velocity (3,)."""
        dv = xi[1:6:2]
        steps = np.arange(1, self.N + 1)[:, None]
        return (velocity + steps * dv).reshape(-1)

    def inputs(self, u_prev: Array, dU: Array) -> Array:
        """Absolute inputs at the moves as (m, 3) (m/s^2): ``u(k) .. u(k+M-1)``, then the
        input from the late move on."""
        m = int(self.moves.size)
        return (np.tile(u_prev, m) + self.S @ dU).reshape(m, 3)
