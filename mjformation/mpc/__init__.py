"""The per-vehicle MPC of the paper (Section 3): model, constraints, controller.

from mjformation.mpc import MPCConfig, MPCController
mpc = MPCController(MPCConfig(), obstacles, index=0)
mpc.reset(position, velocity)
out = mpc.step(t, position, velocity, reference, neighbours)   # out.u, out.predicted
"""

from mjformation.mpc.commitment import CommitSchedule, CommittedPlan
from mjformation.mpc.config import MPCConfig, MPCConfigError
from mjformation.mpc.controller import MPCController
from mjformation.mpc.messages import NeighbourPlan
from mjformation.mpc.model import PredictionModel
from mjformation.mpc.problem import MPCProblem
from mjformation.mpc.stats import CommitOutcome, MPCStep, PlanSource, SolveStats

__all__ = [
    "CommitOutcome",
    "CommitSchedule",
    "CommittedPlan",
    "MPCConfig",
    "MPCConfigError",
    "MPCController",
    "MPCProblem",
    "MPCStep",
    "NeighbourPlan",
    "PlanSource",
    "PredictionModel",
    "SolveStats",
]
