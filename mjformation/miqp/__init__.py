"""Mixed-integer QPs and disjunctive QPs, and our exact branch-and-bound for both.

from mjformation.miqp import MIQP, BranchAndBound, DisjunctiveQP, Status
res = BranchAndBound().solve(MIQP(P, q, A, l, u, binary=idx))       # big-M MIQP
res = BranchAndBound().solve(DisjunctiveQP(P, q, A, l, u, F, fl, fu, group))  # faces

Node relaxations run on DAQP (dense dual active set) by default, on OSQP for large searched QPs
or when asked (``node_solver``); a MIQP branched on single binaries with a definite cost is
searched whole in compiled code over our own dual active-set solver (Goldfarb-Idnani); see
:mod:`mjformation.miqp.bnb`.
"""

from mjformation.miqp.bnb import BranchAndBound
from mjformation.miqp.disjunctive import DisjunctiveQP
from mjformation.miqp.problem import MIQP, Disjunction
from mjformation.miqp.result import MIQPResult, Status

__all__ = ["MIQP", "BranchAndBound", "Disjunction", "DisjunctiveQP", "MIQPResult", "Status"]
