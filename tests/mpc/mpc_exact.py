"""Exact reference solvers for small MIQPs: Gurobi (size-limited licence) and SCIP."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from mjformation.miqp import MIQP


def solve_gurobi(prob: MIQP) -> tuple[str, float, np.ndarray | None]:
    """Solve ``prob`` to proven optimality (gap 0) with Gurobi, one thread.

    Returns ``(status, objective, x)``: status "optimal" or "infeasible".
    """
    import gurobipy as gp

    env = gp.Env(params={"OutputFlag": 0})
    model = gp.Model(env=env)
    model.Params.Threads = 1
    model.Params.MIPGap = 0.0
    model.Params.MIPGapAbs = 0.0
    model.Params.FeasibilityTol = 1e-9
    model.Params.IntFeasTol = 1e-9
    model.Params.OptimalityTol = 1e-9
    vtype = np.full(prob.n, "C")
    vtype[prob.binary] = "B"
    lb = np.full(prob.n, -np.inf)
    lb[prob.binary] = 0.0
    x = model.addMVar(prob.n, lb=lb, ub=np.inf, vtype=vtype)
    A = sp.csr_matrix(prob.A)
    finite_u = np.isfinite(prob.u)
    finite_l = np.isfinite(prob.l)
    if finite_u.any():
        model.addConstr(A[finite_u] @ x <= prob.u[finite_u])
    if finite_l.any():
        model.addConstr(A[finite_l] @ x >= prob.l[finite_l])
    model.setObjective(0.5 * x @ sp.csr_matrix(prob.P) @ x + prob.q @ x, gp.GRB.MINIMIZE)
    model.optimize()
    if model.Status == gp.GRB.INFEASIBLE:
        return "infeasible", np.inf, None
    if model.Status != gp.GRB.OPTIMAL:
        raise RuntimeError(f"Gurobi stopped with status {model.Status}")
    return "optimal", float(model.ObjVal), np.asarray(x.X)


SCIP_GAP = 1e-7
"""Relative optimality gap SCIP must prove."""


def solve_scip(prob: MIQP) -> tuple[str, float, np.ndarray | None]:
    """Solve ``prob`` with SCIP (epigraph variable for the quadratic) to a proven relative
    gap of :data:`SCIP_GAP`: its spatial branch-and-bound on the epigraph closes the last
    digits of these MIQPs (terminal equality rows) only after minutes. The returned objective
    is then within ``SCIP_GAP`` of the optimum, 10x tighter than the tests' 1e-6."""
    import pyscipopt

    model = pyscipopt.Model()
    model.hideOutput()
    model.setParam("limits/gap", SCIP_GAP)
    model.setParam("limits/absgap", 0.0)
    model.setParam("numerics/feastol", 1e-9)
    is_bin = np.zeros(prob.n, dtype=bool)
    is_bin[prob.binary] = True
    x = [
        model.addVar(vtype="B") if is_bin[i] else model.addVar(lb=None, ub=None)
        for i in range(prob.n)
    ]
    A = sp.csr_matrix(prob.A)
    for r in range(prob.m):
        start, end = A.indptr[r], A.indptr[r + 1]
        expr = pyscipopt.quicksum(A.data[k] * x[A.indices[k]] for k in range(start, end))
        if np.isfinite(prob.u[r]):
            model.addCons(expr <= prob.u[r])
        if np.isfinite(prob.l[r]):
            model.addCons(expr >= prob.l[r])
    P = sp.coo_matrix(prob.P)
    epi = model.addVar(lb=None, ub=None)
    quad = pyscipopt.quicksum(
        0.5 * v * x[i] * x[j] for i, j, v in zip(P.row, P.col, P.data, strict=True)
    )
    lin = pyscipopt.quicksum(prob.q[i] * x[i] for i in range(prob.n) if prob.q[i] != 0.0)
    model.addCons(quad + lin <= epi)
    model.setObjective(epi, "minimize")
    model.optimize()
    status = model.getStatus()
    if status == "infeasible":
        return "infeasible", np.inf, None
    if status not in ("optimal", "gaplimit"):
        raise RuntimeError(f"SCIP stopped with status {status}")
    sol = model.getBestSol()
    xs = np.array([model.getSolVal(sol, v) for v in x])
    return "optimal", prob.objective(xs), xs
