"""One period's optimization problem of a vehicle's MPC and its big-M MIQP form.

The cost (65) over the 3M increments ``dU``, the thrust-polytope and arena rows, and one
"at least one face" group per (obstacle or neighbour, step); :attr:`MPCProblem.miqp` writes
them as a big-M MIQP over ``[dU; binaries]`` for :class:`~mjformation.miqp.BranchAndBound`.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from mjformation.miqp import MIQP, Disjunction, DisjunctiveQP
from mjformation.mpc.constraints import ExclusionGroups, Rows, face_slack
from mjformation.mpc.kernels import disjunctive_parts
from mjformation.mpc.model import PredictionModel

Array = NDArray[np.float64]

VALID_TOL = 1e-9
"""Row violation (m, or m/s^2 for thrust rows) up to which a given ``dU`` counts as feasible."""

_NO_SLACK = np.zeros((0, 6))
"""The face slacks of a problem without groups."""
_NO_SLACK.flags.writeable = False


@dataclass(frozen=True)
class MPCProblem:
    """One period's optimization problem; the MIQP itself is assembled on first access, so
    periods settled by the unconstrained minimizer never build it.

    Attributes:
        model: the prediction model.
        hessian: (3M, 3M) ``H`` with cost (65) ``= dU' H dU + 2 lin' dU + cost_constant``.
        lin: (3M,) linear term of the cost (m).
        cost_constant: ``(F - Rd)' Q (F - Rd)`` (m^2).
        xi: (9,) incremental state ``[x(k) - x(k-1); y(k)]``.
        free: (3N,) free response ``F = Phi xi`` (m).
        rows: every plain row on ``dU``: thrust polytope, arena, and per the problem's kind
            terminal rest and speed (a commit) or the tube round the committed plan.
        groups: exclusion boxes, one "at least one face" group each.
        unconstrained: (3M,) minimizer of (65) without constraints.
        unconstrained_violation: the plain rows' largest violation at ``unconstrained``
            (:meth:`~mjformation.mpc.constraints.Rows.violation`, computed with it).
        shifted: (3M,) previous plan shifted by one step, or None after reset/braking.
        shifted_slack: (g, 6) slack of every face at ``shifted`` (:meth:`slack`), or None
            without it (computed once: the face guess and the incumbent test both read it).
        face_guess: (g,) face (0..5) expected to hold per group: the previous period's face at
            the same absolute step, else the face the shifted plan satisfies best, else -1.
        faces: the groups' face rows at this period's free response, ``(a (g, 6, 3M), lo
            (g, 6))`` (:meth:`~mjformation.mpc.constraints.ExclusionGroups.face_rows`).
    """

    model: PredictionModel
    hessian: Array
    lin: Array
    cost_constant: float
    xi: Array
    free: Array
    rows: Rows
    groups: ExclusionGroups
    unconstrained: Array
    unconstrained_violation: float
    shifted: Array | None
    shifted_slack: Array | None
    face_guess: NDArray[np.int64]
    faces: tuple[Array, Array]

    @functools.cached_property
    def _layout(self) -> tuple[MIQP, NDArray[np.int64], Array | None]:
        return _assemble(self)

    @property
    def miqp(self) -> MIQP:
        """The MIQP over ``x = [dU (3M,); one binary per active face of each group with two
        or more active faces]``; groups with one active face are plain rows."""
        return self._layout[0]

    @property
    def face_hint(self) -> NDArray[np.int64]:
        """(D,) per disjunction of :attr:`miqp`, the position of the guessed face among its
        rows (-1 = unknown; read-only)."""
        return self._layout[1]

    @property
    def incumbent(self) -> Array | None:
        """The shifted plan as a full ``x`` when it satisfies every row, else None."""
        return self._layout[2]

    @functools.cached_property
    def disjunctive(self) -> tuple[DisjunctiveQP, NDArray[np.int64], Array | None]:
        """The same problem as :attr:`miqp` in the solver's disjunctive form, with no
        binaries written: ``(qp over dU, face hint per group, shifted plan or None)``. Its
        groups, faces, hint and relaxed rows are :attr:`miqp`'s disjunctions one for one."""
        return _assemble_disjunctive(self)

    def slack(self, dU: Array) -> Array:
        """(g, 6) slack of every face at ``dU`` (m); ``-inf`` for inactive faces."""
        return group_slack(self.groups, self.faces, dU)

    def cost(self, dU: Array) -> float:
        """Cost (65) of the increments ``dU`` (m^2)."""
        return float(dU @ self.hessian @ dU + 2.0 * self.lin @ dU + self.cost_constant)


class _Split(NamedTuple):
    """A problem's plain rows and disjunctions (:func:`~mjformation.mpc.kernels.
    disjunctive_parts`): per disjunction face its row, bounds, big-M, disjunction, group and
    face index; per disjunction the hinted face's position."""

    A: Array
    l: Array
    u: Array
    F: Array
    face_l: Array
    face_m: Array
    disjunction: NDArray[np.int64]
    group: NDArray[np.int64]
    face: NDArray[np.int64]
    hint: NDArray[np.int64]


def _split(prob: MPCProblem) -> _Split:
    groups, rows = prob.groups, prob.rows
    return _Split(
        *disjunctive_parts(
            rows.A, rows.l, rows.u, groups.active, *prob.faces, groups.big_m, prob.face_guess
        )
    )


def group_slack(groups: ExclusionGroups, faces: tuple[Array, Array], dU: Array) -> Array:
    """(g, 6) slack of the ``groups``' face rows ``faces`` at ``dU`` (m), ``-inf`` for
    inactive faces (:func:`~mjformation.mpc.constraints.face_slack`; constant without
    groups)."""
    if groups.count == 0:
        return _NO_SLACK
    return face_slack(groups.active, *faces, dU)


def _assemble(prob: MPCProblem) -> tuple[MIQP, NDArray[np.int64], Array | None]:
    """Rows ``[plain rows; single faces; disjunction faces; cardinality]`` over
    ``x = [dU; binaries]``, the face hints and the shifted plan as incumbent."""
    s = _split(prob)
    nc = prob.lin.size
    nb, nd = s.disjunction.size, s.hint.size  # binaries: one per disjunction face
    first_face = s.A.shape[0]
    face_row = first_face + np.arange(nb)
    local_col = np.arange(nb)
    bin_part = sp.csc_matrix(
        (
            np.concatenate([s.face_m, np.ones(nb)]),
            (np.concatenate([face_row, first_face + nb + s.disjunction]), np.tile(local_col, 2)),
        ),
        shape=(first_face + nb + nd, nb),
    )
    A_cont = np.vstack([s.A, s.F, np.zeros((nd, nc))])
    A = sp.hstack([sp.csc_matrix(A_cont), bin_part], format="csc")
    lower = np.concatenate([s.l, s.face_l, np.full(nd, -np.inf)])
    faces_per = np.bincount(s.disjunction, minlength=nd)
    upper = np.concatenate([s.u, np.full(nb, np.inf), faces_per - 1.0])
    P = sp.block_diag([2.0 * prob.hessian, sp.csc_matrix((nb, nb))])
    q = np.concatenate([2.0 * prob.lin, np.zeros(nb)])
    bounds = np.searchsorted(s.disjunction, np.arange(nd + 1))  # binaries of disjunction k
    disjunctions = tuple(
        Disjunction(
            binaries=nc + local_col[bounds[k] : bounds[k + 1]],
            rows=face_row[bounds[k] : bounds[k + 1]],
        )
        for k in range(nd)
    )
    miqp = MIQP(P, q, A, lower, upper, binary=nc + local_col, disjunctions=disjunctions)
    incumbent = None
    if _shifted_meets(prob):
        assert prob.shifted is not None and prob.shifted_slack is not None
        binaries = np.ones(nb)
        binaries[s.face == np.argmax(prob.shifted_slack, axis=1)[s.group]] = 0.0
        incumbent = np.concatenate([prob.shifted, binaries])
    return miqp, read_only(s.hint), incumbent


def _assemble_disjunctive(
    prob: MPCProblem,
) -> tuple[DisjunctiveQP, NDArray[np.int64], Array | None]:
    """Plain rows ``[rows; single faces]``, one group per exclusion box with two or more
    active faces (its big-M relaxed rows kept as the faces' relaxed bounds), the face hints
    and the shifted plan when it meets every row."""
    s = _split(prob)
    qp = DisjunctiveQP.trusted(
        2.0 * prob.hessian,
        2.0 * prob.lin,
        s.A,
        s.l,
        s.u,
        s.F,
        s.face_l,
        np.full(s.disjunction.size, np.inf),
        s.disjunction,
        s.face_l - s.face_m,
        np.full(s.disjunction.size, np.inf),
    )
    incumbent = None
    if _shifted_meets(prob):
        incumbent = prob.shifted
    return qp, read_only(s.hint), incumbent


def read_only(values: NDArray[Any]) -> NDArray[Any]:
    """``values`` (an array of the caller's own) made read-only, returned: for arrays that are
    shared (a problem's hints, an assembler's per-state values)."""
    values.flags.writeable = False
    return values


def _shifted_meets(prob: MPCProblem) -> bool:
    """Whether the shifted plan exists and meets every row: the plain ones and, per group, a
    face (:func:`meets`)."""
    if prob.shifted is None or prob.shifted_slack is None:
        return False
    return meets(prob.rows, prob.shifted_slack, prob.shifted)


def meets(rows: Rows, slack: Array, dU: Array) -> bool:
    """Whether ``dU`` meets the plain ``rows`` and, per group, the face with ``slack``
    (g, 6) >= 0, all to :data:`VALID_TOL`."""
    return rows.violation(dU) <= VALID_TOL and _faces_hold(slack)


def unconstrained_meets(prob: MPCProblem) -> bool:
    """:func:`meets` at the unconstrained minimizer (its rows' violation known already)."""
    return prob.unconstrained_violation <= VALID_TOL and _faces_hold(prob.slack(prob.unconstrained))


def _faces_hold(slack: Array) -> bool:
    """Whether every group's best face has ``slack`` (g, 6) >= 0 (to :data:`VALID_TOL`)."""
    return slack.size == 0 or bool(np.all(slack.max(axis=1, initial=-np.inf) >= -VALID_TOL))
