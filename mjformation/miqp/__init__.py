"""Mixed-integer QPs and our branch-and-bound over OSQP.

from mjformation.miqp import MIQP, BranchAndBound, Status
prob = MIQP(P, q, A, l, u, binary=idx)
res = BranchAndBound(time_limit=None, gap_tol=1e-6).solve(prob)
"""

from mjformation.miqp.bnb import BranchAndBound
from mjformation.miqp.problem import MIQP, Disjunction
from mjformation.miqp.result import MIQPResult, Status

__all__ = ["MIQP", "BranchAndBound", "Disjunction", "MIQPResult", "Status"]
