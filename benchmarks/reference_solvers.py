"""Reference MIQP solvers for the benchmarks: BnB-DAQP, Gurobi, SCIP and CPLEX on the same MIQP.

Each runs single-threaded with the same relative gap as ours and reports its own solve time
(model building excluded; BnB-DAQP: wall time of the ``daqp.solve`` call, which includes its
set-up, as ours includes condensing). Integrality tolerances are 1e-9: with a big-M of 100 a
default 1e-5 lets a "binary" of 1e-7 relax a face by 1e-5, and Gurobi then reports optima of
the four-vehicle swap that no exactly feasible point attains (3.6 below the true optimum on
one instance). Size limits of the free licences are checked before building:
Gurobi's restricted licence takes at most 200 variables with a quadratic objective, CPLEX
Community Edition at most 1000 variables and 1000 rows. SCIP has no size limit; it takes the
quadratic objective as an epigraph constraint ``t >= 1/2 |F x|^2 + q'x`` with ``P = F'F``
(the sum-of-squares form lets SCIP recognise convexity; the raw ``x'Px`` form does not, and
SCIP then never closes the gap).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from mjformation.miqp import MIQP, MIQPResult, Status

GUROBI_MAX_VARS = 200
CPLEX_MAX_VARS = 1000
CPLEX_MAX_ROWS = 1000


@dataclass(frozen=True)
class Reference:
    """One reference solve.

    Attributes:
        solver: solver name.
        objective: best objective found (nan when none).
        time: the solver's own solve time (s).
        optimal: whether it proved optimality within the gap.
        skipped: reason the instance was not run (size limit), else None.
        infeasible: whether it proved the MIQP infeasible ("infeasible or unbounded" counts:
            our MIQPs are bounded below).
    """

    solver: str
    objective: float
    time: float
    optimal: bool
    skipped: str | None = None
    infeasible: bool = False


def solve_bnb_daqp(prob: MIQP, gap: float, time_limit: float) -> Reference:
    """DAQP's own branch-and-bound (Arnström et al. 2022): binaries as "binary" rows
    ``0 <= x_j <= 1`` (sense 16). A cost-free binary gets ``eps/2 (x_j^2 - x_j)`` (exact at
    0/1, see :mod:`mjformation.miqp.binary_space`) because DAQP needs a definite Hessian."""
    import daqp

    P = prob.P.toarray()
    q = prob.q.copy()
    free = prob.binary[np.all(P[prob.binary] == 0.0, axis=1)]
    eps = 1e-3 * max(1.0, float(np.max(np.abs(P))))
    P[free, free] += eps
    q[free] -= 0.5 * eps
    rows = np.flatnonzero(np.isfinite(prob.l) | np.isfinite(prob.u))
    e_b = np.zeros((prob.binary.size, prob.n))
    e_b[np.arange(prob.binary.size), prob.binary] = 1.0
    A = np.vstack([prob.A.toarray()[rows], e_b])
    upper = np.concatenate([np.minimum(prob.u[rows], 1e30), np.ones(prob.binary.size)])
    lower = np.concatenate([np.maximum(prob.l[rows], -1e30), np.zeros(prob.binary.size)])
    sense = np.concatenate([np.zeros(rows.size), np.full(prob.binary.size, 16)]).astype(np.int32)
    start = time.perf_counter()
    x, _, flag, _ = daqp.solve(
        P, q, A, upper, lower, sense, rel_subopt=gap, time_limit=time_limit, iter_limit=10**9
    )
    elapsed = time.perf_counter() - start
    if flag in (1, 2):
        x = np.asarray(x, dtype=float)
        return Reference("bnb-daqp", prob.objective(x), elapsed, True)
    return Reference("bnb-daqp", np.nan, elapsed, False, infeasible=flag == -1)


def ours(name: str, res: MIQPResult) -> Reference:
    """One of our solver variants as a reference column (ratio: default / variant)."""
    optimal = res.status is Status.OPTIMAL
    return Reference(
        name,
        res.objective if res.x is not None else np.nan,
        res.solve_time,
        optimal,
        infeasible=res.status is Status.INFEASIBLE,
    )


def _rows(prob: MIQP) -> tuple[np.ndarray, np.ndarray]:
    """Indices of rows with a finite lower and a finite upper bound."""
    return np.flatnonzero(np.isfinite(prob.l)), np.flatnonzero(np.isfinite(prob.u))


def solve_gurobi(
    prob: MIQP, gap: float, time_limit: float, params: dict[str, float] | None = None
) -> Reference:
    """Gurobi, Threads = 1; ``params`` override settings (e.g. tighter tolerances for an
    oracle)."""
    if prob.n > GUROBI_MAX_VARS:
        return Reference("gurobi", np.nan, np.nan, False, f"n = {prob.n} > {GUROBI_MAX_VARS}")
    import gurobipy as gp

    with gp.Env(params={"OutputFlag": 0, "Threads": 1}) as env, gp.Model(env=env) as model:
        vtype = np.full(prob.n, gp.GRB.CONTINUOUS)
        vtype[prob.binary] = gp.GRB.BINARY
        x = model.addMVar((prob.n,), lb=-gp.GRB.INFINITY, vtype=vtype)
        model.setObjective(0.5 * (x @ prob.P @ x) + prob.q @ x)
        lo, hi = _rows(prob)
        a = prob.A.tocsr()
        model.addConstr(a[lo] @ x >= prob.l[lo])
        model.addConstr(a[hi] @ x <= prob.u[hi])
        model.Params.MIPGap = gap
        model.Params.IntFeasTol = 1e-9
        model.Params.TimeLimit = time_limit
        for name, value in (params or {}).items():
            model.setParam(name, value)
        model.optimize()
        objective = model.ObjVal if model.SolCount else np.nan
        return Reference(
            "gurobi",
            float(objective),
            float(model.Runtime),
            model.Status == gp.GRB.OPTIMAL,
            infeasible=model.Status in (gp.GRB.INFEASIBLE, gp.GRB.INF_OR_UNBD),
        )


def solve_scip(
    prob: MIQP, gap: float, time_limit: float, params: dict[str, float] | None = None
) -> Reference:
    """SCIP with the objective as an epigraph constraint; ``params`` override settings."""
    import pyscipopt as ps

    model = ps.Model()
    model.hideOutput()
    model.setParam("limits/gap", gap)
    model.setParam("limits/time", time_limit)
    model.setParam("numerics/feastol", 1e-9)  # the epigraph row sets the objective accuracy
    for key, value in (params or {}).items():
        model.setParam(key, value)
    binary = set(prob.binary.tolist())
    x = [
        model.addVar(vtype="B") if j in binary else model.addVar(lb=None, ub=None)
        for j in range(prob.n)
    ]
    a = prob.A.tocsr()
    for r in range(prob.m):
        cols, vals = a.indices[a.indptr[r] : a.indptr[r + 1]], a.data[a.indptr[r] : a.indptr[r + 1]]
        expr = ps.quicksum(v * x[j] for j, v in zip(cols, vals, strict=True))
        lo, hi = prob.l[r], prob.u[r]
        if lo == hi:
            model.addCons(expr == lo)
        elif np.isfinite(lo) and np.isfinite(hi):
            model.addCons(lo <= (expr <= hi))
        elif np.isfinite(lo):
            model.addCons(expr >= lo)
        elif np.isfinite(hi):
            model.addCons(expr <= hi)
    w, v = np.linalg.eigh(prob.P.toarray())
    keep = w > 1e-12 * max(1.0, float(np.max(np.abs(w))))
    factor = np.sqrt(w[keep])[:, None] * v[:, keep].T  # P = factor' factor
    z = [model.addVar(lb=None, ub=None) for _ in range(factor.shape[0])]
    for zi, row in zip(z, factor, strict=True):
        model.addCons(zi == ps.quicksum(float(c) * x[j] for j, c in enumerate(row) if c != 0.0))
    t = model.addVar(lb=None, ub=None)
    lin = ps.quicksum(float(c) * x[j] for j, c in enumerate(prob.q) if c != 0.0)
    model.addCons(0.5 * ps.quicksum(zi * zi for zi in z) + lin <= t)
    model.setObjective(t, "minimize")
    start = time.perf_counter()
    model.optimize()
    elapsed = time.perf_counter() - start
    objective = model.getObjVal() if model.getNSols() else np.nan
    optimal = model.getStatus() in ("optimal", "gaplimit")
    infeasible = model.getStatus() == "infeasible"
    return Reference("scip", float(objective), elapsed, optimal, infeasible=infeasible)


def solve_cplex(prob: MIQP, gap: float, time_limit: float) -> Reference:
    """CPLEX (Community Edition limits), Threads = 1."""
    if prob.n > CPLEX_MAX_VARS or prob.m > CPLEX_MAX_ROWS:
        return Reference(
            "cplex", np.nan, np.nan, False, f"n = {prob.n}, m = {prob.m} beyond 1000 x 1000"
        )
    import cplex

    c = cplex.Cplex()
    for stream in (c.set_log_stream, c.set_results_stream, c.set_warning_stream):
        stream(None)
    c.set_error_stream(None)
    c.parameters.threads.set(1)
    c.parameters.mip.tolerances.mipgap.set(gap)
    c.parameters.mip.tolerances.integrality.set(1e-9)
    c.parameters.timelimit.set(time_limit)
    types = ["C"] * prob.n
    for j in prob.binary:
        types[j] = "B"
    c.variables.add(
        obj=prob.q.tolist(),
        lb=[-cplex.infinity if t == "C" else 0.0 for t in types],
        ub=[cplex.infinity if t == "C" else 1.0 for t in types],
        types="".join(types),
    )
    p = prob.P.tocoo()
    c.objective.set_quadratic_coefficients(
        [(int(i), int(j), float(v)) for i, j, v in zip(p.row, p.col, p.data, strict=True) if i <= j]
    )
    a = prob.A.tocsr()
    lin, senses, rhs, ranges = [], [], [], []
    for r in range(prob.m):
        lo, hi = prob.l[r], prob.u[r]
        if not (np.isfinite(lo) or np.isfinite(hi)):
            continue
        start, end = a.indptr[r], a.indptr[r + 1]
        lin.append(cplex.SparsePair(a.indices[start:end].tolist(), a.data[start:end].tolist()))
        if np.isfinite(lo) and np.isfinite(hi):
            senses.append("E" if lo == hi else "R")
            rhs.append(float(lo))
            ranges.append(float(hi - lo))
        elif np.isfinite(lo):
            senses.append("G")
            rhs.append(float(lo))
            ranges.append(0.0)
        else:
            senses.append("L")
            rhs.append(float(hi))
            ranges.append(0.0)
    c.linear_constraints.add(lin_expr=lin, senses="".join(senses), rhs=rhs, range_values=ranges)
    start = c.get_time()
    c.solve()
    elapsed = c.get_time() - start
    sol = c.solution
    has = sol.is_primal_feasible()
    optimal = sol.get_status() in (101, 102)  # MIP_optimal, MIP_optimal_tolerance
    infeasible = sol.get_status() in (103, 119)  # MIP_infeasible, MIP_infeasible_or_unbounded
    objective = float(sol.get_objective_value()) if has else np.nan
    return Reference("cplex", objective, elapsed, optimal, infeasible=infeasible)
