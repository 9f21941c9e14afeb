"""The one error type of the planner package."""

from __future__ import annotations

__all__ = ["PlannerError"]


class PlannerError(ValueError):
    """The planner cannot do what was asked (bad input, infeasible or inaccurate solve)."""
