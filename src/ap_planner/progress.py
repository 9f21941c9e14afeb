"""Nothing loops without progress: failed-goal memory and the no-progress watchdog.

Every planner (predictive information and both baselines) owns one :class:`ProgressGuard`:

* **Failed goals are not proposed again for a while.** A goal whose candidate could not be
  built (no path, min-snap failure, the curve leaves known free space) or whose trajectory the
  simulator aborted (collision) is remembered for ``failed_goal_memory`` iterations; goals
  within ``failed_goal_radius`` of it are left out of the sampling.
* **No progress is noticed.** An iteration makes progress when the body moved at least
  ``progress_distance`` since the previous planning time, or the map knows at least
  ``progress_cells`` more cells than at the last planning time that made progress (the
  known cells of both maps only grow, so slow mapping still counts). After
  ``stuck_iterations`` iterations in a row without progress the planner is *stalled*: it says
  so (the record's warning, the node's log and /diagnostics) and tries every remaining goal
  instead of a sample of them. If
  none can be built, or the stall goes on for another ``stuck_iterations`` iterations, the
  exploration ends with ``stop_reason = "stuck"`` instead of spinning until a budget runs out.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from .errors import PlannerError

__all__ = ["GoalMemory", "ProgressConfig", "ProgressGuard", "STOP_REASONS"]

STOP_REASONS = ("rule", "max_iterations", "stuck")
"""Why a planner stops proposing trajectories: its termination rule fired (pi: low
predictive information; frontier: no reachable frontier), its iteration limit, or no
progress is possible."""


@dataclass(frozen=True)
class ProgressConfig:
    """Failed-goal memory and the no-progress watchdog."""

    failed_goal_radius: float = 0.4
    """Goals within this distance of a recently failed goal are not proposed, m."""
    failed_goal_memory: int = 8
    """Iterations a failed goal is remembered (0: never remembered)."""
    stuck_iterations: int = 4
    """Iterations in a row without progress after which the planner is stalled: it reports
    it and tries every remaining goal; twice as many end the exploration as ``stuck``."""
    progress_distance: float = 0.15
    """Movement of the body between planning times that counts as progress, m."""
    progress_cells: int = 4
    """Newly known map cells (since the last progress) that count as progress."""

    def __post_init__(self) -> None:
        for name in ("failed_goal_radius", "progress_distance"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and np.isfinite(value) and value >= 0):
                raise PlannerError(f"ProgressConfig.{name} must be a number >= 0, got {value!r}")
        for name, low in (("failed_goal_memory", 0), ("stuck_iterations", 1),
                          ("progress_cells", 0)):
            value = getattr(self, name)
            if int(value) != value or value < low:
                raise PlannerError(f"ProgressConfig.{name} must be an int >= {low}, got {value!r}")


@dataclass
class GoalMemory:
    """Goals that failed recently, each with the iteration it failed in and why."""

    radius: float
    """Exclusion radius around a failed goal, m."""
    memory: int
    """Iterations a failure is remembered."""
    goals: list[tuple[np.ndarray, int, str]] = field(default_factory=list)
    """(xy (2,), iteration, reason) of each remembered failure."""

    def fail(self, goal: npt.ArrayLike, iteration: int, reason: str) -> None:
        """Remember that ``goal`` (xy or xyz, m) failed in ``iteration``."""
        if self.memory > 0:
            xy = np.asarray(goal, dtype=np.float64).reshape(-1)[:2].copy()
            self.goals.append((xy, int(iteration), str(reason)))

    def forget_old(self, iteration: int) -> None:
        """Drop the failures older than ``memory`` iterations."""
        self.goals = [g for g in self.goals if iteration - g[1] < self.memory]

    def blocked(self, xy: npt.ArrayLike) -> npt.NDArray[np.bool_]:
        """(G,) whether each of (G, 2) positions (m) lies near a remembered failure."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        if not self.goals or len(xy) == 0:
            return np.zeros(len(xy), dtype=bool)
        past = np.stack([g[0] for g in self.goals])
        d2 = ((xy[:, None, :] - past[None, :, :]) ** 2).sum(-1)
        return (d2 <= self.radius**2).any(axis=1)


class ProgressGuard:
    """Failed-goal memory plus the no-progress watchdog of one planner (module docstring)."""

    def __init__(self, config: ProgressConfig | None = None) -> None:
        """Fresh guard: nothing failed, no planning time seen yet."""
        self.config = config or ProgressConfig()
        self.memory = GoalMemory(self.config.failed_goal_radius, self.config.failed_goal_memory)
        self.idle = 0
        """Planning times in a row without progress (the current one included)."""
        self._last_start: np.ndarray | None = None
        self._known_ref = -1
        """Known cells at the last planning time that made progress (-1: none yet)."""
        self.last_goal: np.ndarray | None = None
        """Goal of the trajectory last handed out (for :meth:`trajectory_failed`)."""

    def begin(self, iteration: int, start: npt.ArrayLike, known_cells: int) -> None:
        """Account one planning time: the body at ``start`` (m), ``known_cells`` mapped.

        Args:
            iteration: the number of the iteration being planned (from 1).
            start: (2,) or (3,) body position, m.
            known_cells: cells of the planner's map that are not unknown.
        """
        start = np.asarray(start, dtype=np.float64).reshape(-1)
        moved = (
            self._last_start is None
            or float(np.linalg.norm(start - self._last_start)) >= self.config.progress_distance
        )
        mapped = (
            self._known_ref < 0
            or int(known_cells) >= self._known_ref + max(1, self.config.progress_cells)
        )
        if moved or mapped:
            self.idle = 0
            self._known_ref = max(self._known_ref, int(known_cells))
        else:
            self.idle += 1
        self._last_start = start.copy()
        self.memory.forget_old(iteration)

    @property
    def stalled(self) -> bool:
        """No progress for ``stuck_iterations`` planning times: try every remaining goal."""
        return self.idle >= self.config.stuck_iterations

    @property
    def hopeless(self) -> bool:
        """No progress for twice ``stuck_iterations``, although every goal was tried."""
        return self.idle >= 2 * self.config.stuck_iterations

    def stall_message(self) -> str:
        """Human-readable state for warnings ('' while there is progress)."""
        if not self.stalled:
            return ""
        return (
            f"no progress for {self.idle} iterations (moved < "
            f"{self.config.progress_distance:g} m, < {self.config.progress_cells} new cells); "
            f"trying every remaining goal"
        )

    def blocked(self, xy: npt.ArrayLike) -> npt.NDArray[np.bool_]:
        """(G,) whether each of (G, 2) goal positions (m) failed recently."""
        return self.memory.blocked(xy)

    def goal_failed(self, goal: npt.ArrayLike, iteration: int, reason: str) -> None:
        """A candidate to ``goal`` could not be built in ``iteration``."""
        self.memory.fail(goal, iteration, reason)

    def handed_out(self, goal: npt.ArrayLike | None) -> None:
        """The trajectory to ``goal`` (None: a spin in place) was handed to the vehicle."""
        self.last_goal = None if goal is None else np.asarray(goal, dtype=np.float64).copy()

    def trajectory_failed(self, iteration: int, reason: str) -> None:
        """The vehicle aborted the trajectory last handed out (e.g. a collision)."""
        if self.last_goal is not None:
            self.memory.fail(self.last_goal, iteration, reason)
            self.last_goal = None
