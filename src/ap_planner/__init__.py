"""ap_planner: predictive-information planner with min-snap trajectories, and two baselines.

The core modules (everything but ``node`` and ``__main__``) never import rclpy.
"""

from .config import PlannerConfig
from .errors import PlannerError
from .information import Termination, ViewEntropies, score_candidates
from .minsnap import FlatState, Trajectory, solve_min_snap
from .planner import Candidate, CandidateSet, IterationRecord, PIPlanner, TrajectoryBuilder

__all__ = [
    "Candidate",
    "CandidateSet",
    "FlatState",
    "IterationRecord",
    "PIPlanner",
    "PlannerConfig",
    "PlannerError",
    "Termination",
    "Trajectory",
    "TrajectoryBuilder",
    "ViewEntropies",
    "score_candidates",
    "solve_min_snap",
]
