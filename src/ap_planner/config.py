"""Frozen configuration dataclasses of the planner: one per core piece, nested in the node's.

Every field has a docstring under it and is declared once, with its one default.
:class:`PlannerConfig` holds the node's own fields and one nested config per piece
(``cfg.timing``, ``cfg.information``, ...); ``ap_msgs_py.runtime.declare_config`` declares
them as ROS parameters, the nested ones under dotted names (``timing.cruise_speed``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, is_dataclass
from typing import Any

from .errors import PlannerError
from .progress import ProgressConfig

__all__ = [
    "BaselineConfig",
    "GridConfig",
    "InformationConfig",
    "MinSnapConfig",
    "PlannerConfig",
    "QuadrotorParams",
    "SamplingConfig",
    "TimingConfig",
    "YawConfig",
    "flatten_parameters",
    "renamed_parameters",
]

PLANNERS = ("pi", "frontier", "frequency")
GOAL_SAMPLING = ("uniform", "mixed")


def _positive(owner: str, **values: float) -> None:
    for name, value in values.items():
        if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
            raise PlannerError(f"{owner}.{name} must be a finite number > 0, got {value!r}")


def _non_negative(owner: str, **values: float) -> None:
    for name, value in values.items():
        if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
            raise PlannerError(f"{owner}.{name} must be a finite number >= 0, got {value!r}")


@dataclass(frozen=True)
class GridConfig:
    """How the occupancy slice becomes a traversability mask."""

    dilation_radius: float = 0.0
    """Obstacle inflation radius in metres; 0 means ``dilation_cells`` cells instead."""
    dilation_cells: int = 1
    """Obstacle inflation in cells, used when ``dilation_radius`` is 0 (default: one cell)."""
    allow_corner_cutting: bool = False
    """Allow a diagonal step between two blocked orthogonal neighbours (default: no)."""
    margin_cells: int = 1
    """Cells (8-neighbourhood rings) of margin around every cell that is not known free:
    goals and paths keep that far from unknown space, whose unseen surfaces may reach into
    the free cells at its edge (0: none)."""

    def __post_init__(self) -> None:
        _non_negative("GridConfig", dilation_radius=self.dilation_radius)
        if int(self.margin_cells) != self.margin_cells or self.margin_cells < 0:
            raise PlannerError(
                f"GridConfig.margin_cells must be an integer >= 0, got {self.margin_cells!r}"
            )
        if int(self.dilation_cells) != self.dilation_cells or self.dilation_cells < 0:
            raise PlannerError(
                f"GridConfig.dilation_cells must be an integer >= 0, got {self.dilation_cells!r}"
            )

    def radius_cells(self, resolution: float) -> float:
        """Inflation radius in cells for a grid of ``resolution`` metres."""
        if self.dilation_radius > 0:
            return self.dilation_radius / resolution
        return float(self.dilation_cells)


@dataclass(frozen=True)
class TimingConfig:
    """Trapezoidal speed profile along the path, and the limits the trajectory must keep."""

    cruise_speed: float = 0.5
    """Cruise speed, m/s."""
    acceleration: float = 1.0
    """Speed-up ramp, m/s^2."""
    deceleration: float = 1.0
    """Slow-down ramp (a positive number), m/s^2."""
    yaw_rate: float = 1.0
    """Yaw rate limit, rad/s: the cruise rate of the goal spin's profile, and (with
    ``respect_limits``) a limit along the whole trajectory."""
    yaw_acceleration: float = 1.0
    """Yaw acceleration limit, rad/s^2 (the spin profile's ramp)."""
    min_segment_time: float = 0.05
    """Shortest allowed segment duration, s (very short segments ruin the conditioning)."""
    max_segment_length: float = 1.0
    """Path segments longer than this are split into equal pieces before the min-snap solve,
    m (0: never). The yaw turns along the path with the same segment times, and one long
    segment between the start and a far goal in line of sight made its polynomial swing:
    a straight 10 m path peaked at 7 rad/s of yaw rate, so the limits stretched it to over
    ten minutes; split, it takes 36 s."""
    respect_limits: bool = True
    """Stretch the min-snap solution uniformly in time until its peak speed, acceleration,
    yaw rate and yaw acceleration are within the limits above (uniform time scaling keeps it
    min-snap optimal for the scaled times)."""

    def __post_init__(self) -> None:
        _positive(
            "TimingConfig",
            cruise_speed=self.cruise_speed,
            acceleration=self.acceleration,
            deceleration=self.deceleration,
            yaw_rate=self.yaw_rate,
            yaw_acceleration=self.yaw_acceleration,
            min_segment_time=self.min_segment_time,
        )
        _non_negative("TimingConfig", max_segment_length=self.max_segment_length)


@dataclass(frozen=True)
class MinSnapConfig:
    """How the minimum-snap QP is solved and when its answer is accepted.

    The QP has equality constraints only, so its KKT system ``[[P, A^T], [A, 0]]`` gives the
    answer exactly; a sparse LU of it (``method="kkt"``, the default) is exact up to
    round-off and 2-4x faster than OSQP from 20 waypoints on (20x at 225 waypoints, where
    OSQP's answer also missed the old acceptance test; timings in
    ``ap_planner.minsnap.solve_kkt``). OSQP (``method="osqp"``) stays available, and is the
    fallback when the first method fails or misses a tolerance (``fallback``).

    An answer is accepted when every constraint holds in physical units: waypoints within
    ``position_tol`` (m) and ``yaw_tol`` (rad), derivative continuity and rest at both ends
    within ``derivative_tol`` (m/s^r or rad/s^r for the r-th derivative).
    """

    method: str = "kkt"
    """First solver: ``"kkt"`` (sparse LU of the KKT system with iterative refinement) or
    ``"osqp"`` (ADMM with polishing, the attempts of ``eps``)."""
    fallback: bool = True
    """When the first method fails or misses a tolerance, try the other one."""
    position_tol: float = 1e-3
    """Largest accepted miss of a position waypoint, m (1 mm: far below the planning grid's
    cells and the body's collision margin, far above what either solver leaves)."""
    yaw_tol: float = 1e-3
    """Largest accepted miss of a yaw waypoint, rad (1 mrad, 0.06 degrees: invisible in a
    camera view)."""
    derivative_tol: float = 1e-3
    """Largest accepted jump of the r-th time derivative at an interior waypoint, or of its
    value at the rest ends, in m/s^r (yaw: rad/s^r). Through differential flatness a
    jump of 1e-3 m/s^2 is a thrust step of 1e-4 g, and 1e-3 m/s^3 (m/s^4) a body-rate
    (angular-acceleration) step of about 1e-4 rad/s (rad/s^2): nothing a controller sees."""
    kkt_regularization: float = 1e-12
    """``delta`` of the factorised matrix ``[[P + delta I, A^T], [A, -delta I]]`` (P and A are
    scaled to entries of order one): keeps the LU from breaking down on a (numerically)
    singular pivot; iterative refinement against the unregularised system removes its
    effect on the answer. 0 factorises the exact system."""
    kkt_refine_iter: int = 5
    """Most iterative-refinement steps after the KKT solve; it stops once a step no longer
    halves the KKT residual (round-off is reached after 1-2 steps)."""
    eps: tuple[float, ...] = (1e-4, 1e-3, 1e-6)
    """OSQP ``eps_abs`` = ``eps_rel`` of successive attempts. Every attempt is polished (an
    exact KKT solve on the active set, which for this equality-constrained QP is exact when
    it succeeds); the first ``solved`` attempt within the tolerances is kept. Moderate
    tolerances let ADMM stop early enough for polishing to take over."""
    max_iter: int = 4000
    """OSQP iteration limit per attempt."""
    polish: bool = True
    """Run OSQP's solution polishing (an exact KKT solve on the active set)."""
    polish_refine_iter: int = 100
    """Iterative-refinement steps of the polishing solve (OSQP's default 3 leaves residuals
    around 1e-5 on badly conditioned problems; refinement stops early once converged)."""
    constraint_tol: float | None = None
    """Deprecated and ignored (a DeprecationWarning says so). It was the largest accepted
    residual of the row-equilibrated constraints (1e-8): a bound without physical meaning
    (derivative rows are divided by factors up to ~1e8) that rejected answers accurate to
    micrometres. Use ``position_tol``, ``yaw_tol`` and ``derivative_tol``."""

    def __post_init__(self) -> None:
        _positive(
            "MinSnapConfig",
            position_tol=self.position_tol,
            yaw_tol=self.yaw_tol,
            derivative_tol=self.derivative_tol,
        )
        _non_negative("MinSnapConfig", kkt_regularization=self.kkt_regularization)
        if self.method not in ("kkt", "osqp"):
            raise PlannerError(
                f"MinSnapConfig.method must be 'kkt' or 'osqp', got {self.method!r}"
            )
        if self.constraint_tol is not None:
            import warnings

            _positive("MinSnapConfig", constraint_tol=self.constraint_tol)
            warnings.warn(
                "MinSnapConfig.constraint_tol is ignored; the min-snap answer is accepted by "
                "position_tol (m), yaw_tol (rad) and derivative_tol (per s^r)",
                DeprecationWarning,
                stacklevel=3,
            )
        if not self.eps or not all(isinstance(e, int | float) and e > 0 for e in self.eps):
            raise PlannerError(f"MinSnapConfig.eps must be positive numbers, got {self.eps!r}")
        for name in ("polish_refine_iter", "kkt_refine_iter"):
            value = getattr(self, name)
            if int(value) != value or value < 0:
                raise PlannerError(f"MinSnapConfig.{name} must be an int >= 0, got {value!r}")
        if int(self.max_iter) != self.max_iter or self.max_iter < 1:
            raise PlannerError(f"MinSnapConfig.max_iter must be an int >= 1, got {self.max_iter}")


@dataclass(frozen=True)
class YawConfig:
    """The ballerina yaw profile."""

    turns_along_path: float = 1.0
    """Full turns (2 pi each) the yaw makes along the path."""
    turns_at_goal: float = 1.0
    """Full turns of the spin in place at the goal (0: no spin)."""
    direction: int = 1
    """+1 counter-clockwise (positive yaw), -1 clockwise."""
    spin_segments: int = 4
    """Yaw-only segments the goal spin is split into."""

    def __post_init__(self) -> None:
        _non_negative(
            "YawConfig", turns_along_path=self.turns_along_path, turns_at_goal=self.turns_at_goal
        )
        if self.direction not in (1, -1):
            raise PlannerError(f"YawConfig.direction must be +1 or -1, got {self.direction!r}")
        if int(self.spin_segments) != self.spin_segments or self.spin_segments < 1:
            raise PlannerError(
                f"YawConfig.spin_segments must be an int >= 1, got {self.spin_segments!r}"
            )


@dataclass(frozen=True)
class QuadrotorParams:
    """Rigid-body parameters for differential flatness (defaults: rotorpy's Crazyflie 2.0)."""

    mass: float = 0.03
    """Mass, kg."""
    ixx: float = 1.43e-5
    """Inertia about body x, kg m^2."""
    iyy: float = 1.43e-5
    """Inertia about body y, kg m^2."""
    izz: float = 2.89e-5
    """Inertia about body z, kg m^2."""
    gravity: float = 9.81
    """Gravitational acceleration, m/s^2."""
    max_thrust: float = 0.575
    """Largest collective thrust, N (rotorpy Crazyflie: 4 k_eta omega_max^2 =
    4 * 2.3e-8 * 2500^2)."""
    min_thrust: float = 0.0
    """Smallest collective thrust, N."""

    def __post_init__(self) -> None:
        _positive(
            "QuadrotorParams",
            mass=self.mass,
            ixx=self.ixx,
            iyy=self.iyy,
            izz=self.izz,
            gravity=self.gravity,
            max_thrust=self.max_thrust,
        )
        _non_negative("QuadrotorParams", min_thrust=self.min_thrust)
        if self.max_thrust <= self.mass * self.gravity:
            raise PlannerError(
                f"QuadrotorParams.max_thrust {self.max_thrust} N cannot hover a "
                f"{self.mass} kg body (needs > {self.mass * self.gravity:.4f} N)"
            )


@dataclass(frozen=True)
class InformationConfig:
    """How per-view entropies become one score per candidate, and when to stop."""

    w_rgb: float = 1.0
    """Weight of the colour predictive information."""
    w_depth: float = 1.0
    """Weight of the depth predictive information."""
    w_semantic: float = 3.0
    """Weight of the semantic predictive information."""
    w_occupancy: float = 2.0
    """Weight of the occupancy (ray termination) predictive information."""
    aggregate: str = "mean"
    """Per-trajectory aggregation over its views: ``mean`` (default), ``sum``, or ``excess``
    (mean of each view's weighted information in excess of the median of the already-flown
    reference views, clipped at 0; ``score_candidates``)."""
    threshold: float = 0.15
    """Termination threshold on the best candidate's score, nats."""
    patience: int = 5
    """Iterations below ``threshold`` that end the exploration: in a row, or within the last
    ``window`` iterations."""
    window: int = 0
    """Iterations the termination rule looks back over (0: ``patience``, the low iterations
    in a row; >= ``patience``): with a longer window one high iteration among low ones does
    not start the count again."""
    reference_views: int = 8
    """Already-flown views scored with every iteration's candidates (0: none, the raw best as
    the paper). With some,
    the termination rule tests the best candidate's *excess* information over theirs: the
    ensemble's disagreement on views it has already observed (model mismatch between the
    members) is a floor that no flight can reduce, and the rule should not wait for it."""
    threshold_relative: float = 0.0
    """An iteration also counts as low when its score is below this share of the run's
    highest score so far (0: the absolute ``threshold`` alone)."""
    distance_discount: float = 0.0
    """Next-best-view cost, 1/m: a candidate is chosen by ``information * exp(-distance_discount
    * path length)``, so a far goal must be worth its metres (0: information alone, as the
    paper). Termination tests the undiscounted information. A multiplicative discount also
    shrinks the ensemble's floor of disagreement on seen space (0.7-1.4 nats per view, not
    information about the scene), so it favours near goals by more than their information
    warrants; ``distance_cost`` does not."""
    distance_cost: float = 0.02
    """Next-best-view cost, nats per metre of path: a candidate is chosen by ``information -
    distance_cost * path length`` (after ``distance_discount``). The argmax of a difference
    is unchanged by a constant floor of disagreement, so only the information a candidate
    adds is traded against its metres (0: information alone, as the paper)."""
    choice: str = "cost"
    """How the information is traded against the flight: ``cost`` (``distance_discount`` and
    ``distance_cost`` above) or ``rate``: the information gained per second of flight,
    ``(information - floor) / duration``, where the floor is the median weighted information
    of the already-flown reference views (the members' disagreement on seen space) and the
    duration is the candidate trajectory's, its goal spin included (with ``sum`` the floor of
    all M views; ``excess`` has taken it off already). A round whose candidates
    all score at or below the floor (or that scored no reference view yet, floor 0) is chosen
    as by ``cost``. Needs ``reference_views`` > 0."""

    def __post_init__(self) -> None:
        if int(self.reference_views) != self.reference_views or self.reference_views < 0:
            raise PlannerError(
                f"InformationConfig.reference_views must be >= 0, got {self.reference_views!r}"
            )
        _non_negative(
            "InformationConfig",
            w_rgb=self.w_rgb,
            w_depth=self.w_depth,
            w_semantic=self.w_semantic,
            w_occupancy=self.w_occupancy,
            threshold=self.threshold,
            distance_discount=self.distance_discount,
            distance_cost=self.distance_cost,
        )
        if not 0.0 <= self.threshold_relative < 1.0:
            raise PlannerError(
                f"InformationConfig.threshold_relative must lie in [0, 1), got "
                f"{self.threshold_relative!r}"
            )
        if self.choice not in ("cost", "rate"):
            raise PlannerError(
                f"InformationConfig.choice must be 'cost' or 'rate', got {self.choice!r}"
            )
        if self.choice == "rate" and self.reference_views == 0:
            raise PlannerError(
                "InformationConfig.choice 'rate' needs reference_views > 0: its floor is the "
                "median information of the already-flown reference views"
            )
        if self.aggregate not in ("mean", "sum", "excess"):
            raise PlannerError(
                f"InformationConfig.aggregate must be 'mean', 'sum' or 'excess', got "
                f"{self.aggregate!r}"
            )
        if int(self.patience) != self.patience or self.patience < 1:
            raise PlannerError(f"InformationConfig.patience must be >= 1, got {self.patience!r}")
        if int(self.window) != self.window or (self.window != 0 and self.window < self.patience):
            raise PlannerError(
                f"InformationConfig.window must be 0 or an int >= patience ({self.patience}), "
                f"got {self.window!r}"
            )

    @property
    def weights(self) -> tuple[float, float, float, float]:
        """Weights in modality order (rgb, depth, semantic, occupancy)."""
        return (self.w_rgb, self.w_depth, self.w_semantic, self.w_occupancy)


@dataclass(frozen=True)
class SamplingConfig:
    """Candidate goals and the views sampled along each candidate."""

    n_candidates: int = 20
    """Number of candidate goals (and trajectories) per iteration."""
    n_views: int = 20
    """Views sampled along each trajectory, the goal spin included."""
    spin_views: int = 0
    """Of the ``n_views``, this many at the goal spin at equal yaw steps (4 with a 90 degree
    camera see all around the goal), the rest at equal time steps along the path
    (``ap_planner.planner.sample_views``). 0: all at equal time steps over the whole
    trajectory, as the paper samples them; then a long path's spin gets one or two views at
    whatever yaw they fall on, and what it would see at its goal is scored in part only."""
    min_goal_distance: float = 0.0
    """Goals closer than this to the start (straight line, m) are not sampled."""
    goal_sampling: str = "mixed"
    """``uniform``: goals uniformly over the reachable known free cells (the paper).
    ``mixed``: ``boundary_fraction`` of the goals among the reachable cells within
    ``boundary_distance`` of unknown space, the rest uniform, both away from earlier goals
    (``revisit_radius``); the choice among them is still made by predictive information."""
    boundary_fraction: float = 0.5
    """Share of the goals drawn near unknown space (``mixed``)."""
    boundary_distance: float = 0.6
    """A reachable cell this close to an unknown cell is near unknown space, m (``mixed``)."""
    boundary_spread: bool = False
    """Spread the goals near unknown space apart (farthest-point order) instead of drawing
    them at random, so each separate stretch of the boundary (a doorway, a corridor's end)
    gets a candidate before a long stretch gets several (``mixed``). Off by default: over
    the benchmark's six runs it found more objects in the end but not sooner
    (docs/benchmarks.md, session 10)."""
    revisit_radius: float = 1.0
    """Goals this close to an earlier chosen goal are drawn only when no other is left, m
    (``mixed``)."""

    def __post_init__(self) -> None:
        if self.goal_sampling not in GOAL_SAMPLING:
            raise PlannerError(
                f"SamplingConfig.goal_sampling must be one of {GOAL_SAMPLING}, "
                f"got {self.goal_sampling!r}"
            )
        if not 0.0 <= self.boundary_fraction <= 1.0:
            raise PlannerError(
                f"SamplingConfig.boundary_fraction must lie in [0, 1], got "
                f"{self.boundary_fraction!r}"
            )
        _non_negative(
            "SamplingConfig", boundary_distance=self.boundary_distance,
            revisit_radius=self.revisit_radius,
        )
        for name in ("n_candidates", "n_views"):
            value = getattr(self, name)
            if int(value) != value or value < 1:
                raise PlannerError(f"SamplingConfig.{name} must be an int >= 1, got {value!r}")
        if (
            int(self.spin_views) != self.spin_views
            or not 0 <= self.spin_views <= self.n_views
        ):
            raise PlannerError(
                f"SamplingConfig.spin_views must be an int in [0, n_views={self.n_views}], got "
                f"{self.spin_views!r}"
            )
        _non_negative("SamplingConfig", min_goal_distance=self.min_goal_distance)


@dataclass(frozen=True)
class BaselineConfig:
    """The frontier and frequency baselines."""

    band: float = 0.25
    """Half height of the band around flight height whose depth pixels are ray cast, m."""
    max_range: float = 4.0
    """Depth beyond this (or +inf) marks free space only up to this range, m."""
    min_frontier_cells: int = 2
    """Smallest frontier cluster kept, cells."""
    visited_radius: float = 0.5
    """A frontier goal within this distance of an earlier goal counts as visited, m."""
    beta: float = 1.0
    """Inverse temperature of the frequency baseline's goal distribution."""
    occupied_ratio: float = 0.2
    """A cell is occupied when hits >= max(1, ratio * (hits + passes))."""

    def __post_init__(self) -> None:
        _positive("BaselineConfig", band=self.band, max_range=self.max_range)
        _non_negative(
            "BaselineConfig",
            visited_radius=self.visited_radius,
            beta=self.beta,
            occupied_ratio=self.occupied_ratio,
        )
        if int(self.min_frontier_cells) != self.min_frontier_cells or self.min_frontier_cells < 1:
            raise PlannerError(
                f"BaselineConfig.min_frontier_cells must be an int >= 1, "
                f"got {self.min_frontier_cells!r}"
            )


@dataclass(frozen=True)
class PlannerConfig:
    """Parameters of the ``ap_planner`` node: its own fields and one nested config per piece.

    ``ap_msgs_py.runtime.declare_config`` declares the node's own fields as ROS parameters of
    their name (``planner``, ``seed``, ``flight_height``) and every field of a nested config
    under a dotted name (``timing.cruise_speed``, ``information.threshold``); each field is
    declared here once, with its one default.
    """

    planner: str = "pi"
    """Strategy: ``pi`` (predictive information), ``frontier`` or ``frequency``."""
    seed: int = 0
    """Seed of the planner's random generator."""
    flight_height: float = 1.5
    """Flight height, m: z of every waypoint but the start, and the height of the baselines'
    map slice (the launcher sets it from the profile's ``common.flight_height``)."""
    max_iterations: int = 0
    """Stop after this many iterations (0 = no limit)."""
    views_per_request: int = 400
    """Views per render request (at most the mapper's max_views): every candidate and reference
    view of a round goes in as few requests as fit, each scored on one model snapshot."""
    wait_train_steps: int = 0
    """Mapper train steps since its last frame before planning (0 = don't wait)."""
    initial_train_steps: int = 0
    """Train steps to wait for before the first iteration instead (0 = wait_train_steps)."""
    wait_counts_flight: bool = False
    """Count the steps trained during the flight towards ``wait_train_steps``: the wait is for
    that many steps since the trajectory was sent (and one mapper report after its end), not
    since the last frame. The same training per iteration with less waiting where the mapper
    trains while frames arrive (the paper profile: 2000 steps per iteration)."""
    wait_stall_s: float = 60.0
    """While the planner waits to plan (for the odometry, the occupancy slice or the mapper's
    training), seconds without progress in what it waits for (a first message, a new mapper
    step count) before it warns in the log and on /diagnostics; repeated every as many
    seconds."""
    wait_stall_limit: int = 5
    """Warnings of :attr:`wait_stall_s` in a row after which the exploration ends with stop
    reason ``stalled`` (0 = warn for ever). The default ends it after 5 minutes in which,
    e.g., a mapper that received no frame never trained."""
    respin_after_s: float = 10.0
    """Seconds the planner waits on a mapper that reports no frame at all (frames lost
    before DDS matched its readers, e.g. behind a proxy or on a loaded machine) before it
    flies the spin in place again (0 = never)."""
    max_respins: int = 3
    """Spins in place flown again for a mapper without frames; then only the stall watchdog
    (:attr:`wait_stall_s`) acts."""
    render_timeout_s: float = 10.0
    """Time to wait for a render reply, s."""
    render_retries: int = 2
    """Re-sends of a render request that timed out, before falling back."""
    status_timeout_s: float = 30.0
    """Seconds beyond a trajectory's duration to wait for its terminal status; then it counts
    as aborted (the vehicle may be gone) and the planner plans again from the odometry."""
    sample_rate: float = 50.0
    """Rate at which the published trajectory is sampled, Hz."""
    tick_period_s: float = 0.1
    """Period of the node's state-machine timer, s."""
    sampling: SamplingConfig = field(default_factory=SamplingConfig)
    """Candidate goals and views (``sampling.n_candidates``, ...)."""
    information: InformationConfig = field(default_factory=InformationConfig)
    """Scoring and termination of pi (``information.threshold``, ...)."""
    timing: TimingConfig = field(default_factory=TimingConfig)
    """Speed profile and limits of every trajectory (``timing.cruise_speed``, ...)."""
    yaw: YawConfig = field(default_factory=YawConfig)
    """The ballerina yaw (``yaw.turns_along_path``, ...)."""
    grid: GridConfig = field(default_factory=GridConfig)
    """Traversability of the occupancy slice (``grid.dilation_radius``, ...)."""
    minsnap: MinSnapConfig = field(default_factory=MinSnapConfig)
    """The minimum-snap solve (``minsnap.method``, ...)."""
    progress: ProgressConfig = field(default_factory=ProgressConfig)
    """Failed-goal memory and no-progress watchdog (``progress.stuck_iterations``, ...)."""
    baseline: BaselineConfig = field(default_factory=BaselineConfig)
    """The frontier and frequency baselines (``baseline.beta``, ...)."""

    def __post_init__(self) -> None:
        if self.planner not in PLANNERS:
            raise PlannerError(f"planner must be one of {PLANNERS}, got {self.planner!r}")
        _positive(
            "PlannerConfig",
            render_timeout_s=self.render_timeout_s,
            status_timeout_s=self.status_timeout_s,
            wait_stall_s=self.wait_stall_s,
            sample_rate=self.sample_rate,
            tick_period_s=self.tick_period_s,
        )
        if not (isinstance(self.flight_height, int | float) and math.isfinite(self.flight_height)):
            raise PlannerError(
                f"PlannerConfig.flight_height must be finite, got {self.flight_height!r}"
            )
        counts = ("wait_train_steps", "initial_train_steps", "render_retries", "max_iterations",
                  "wait_stall_limit", "max_respins")
        if not (isinstance(self.respin_after_s, int | float) and self.respin_after_s >= 0):
            raise PlannerError(
                f"PlannerConfig.respin_after_s must be >= 0, got {self.respin_after_s!r}"
            )
        if int(self.views_per_request) != self.views_per_request or self.views_per_request < 1:
            raise PlannerError(
                f"PlannerConfig.views_per_request must be an int >= 1, got "
                f"{self.views_per_request!r}"
            )
        for name in counts:
            value = getattr(self, name)
            if int(value) != value or value < 0:
                raise PlannerError(f"PlannerConfig.{name} must be an int >= 0, got {value!r}")
        for f in fields(self):
            kind = _nested_type(f)
            if kind is not None and not isinstance(getattr(self, f.name), kind):
                raise PlannerError(
                    f"PlannerConfig.{f.name} must be a {kind.__name__}, got "
                    f"{getattr(self, f.name)!r}"
                )

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> PlannerConfig:
        """Build from nested or dotted names, as a profile's ``planner`` section holds them.

        ``{"seed": 1, "timing": {"cruise_speed": 1}}`` or ``{"timing.cruise_speed": 1}``.

        Raises:
            PlannerError: an unknown name (an old flat one says where it went), or a bad value.
        """
        flat = flatten_parameters(values)
        subs = {f.name: f for f in fields(cls)}
        nested: dict[str, dict[str, Any]] = {}
        top: dict[str, Any] = {}
        moved = renamed_parameters(cls)
        for name, value in flat.items():
            head, _, rest = name.partition(".")
            kind = _nested_type(subs[head]) if head in subs else None
            if head not in subs or (kind is None) != (rest == ""):
                hint = f"; it is now '{moved[name]}'" if name in moved else ""
                raise PlannerError(f"unknown {cls.__name__} parameter '{name}'{hint}")
            if kind is None:
                top[name] = value
            else:
                if rest not in {f.name for f in fields(kind)}:
                    raise PlannerError(f"unknown {cls.__name__} parameter '{name}'")
                nested.setdefault(head, {})[rest] = value
        for head, kwargs in nested.items():
            top[head] = _nested_type(subs[head])(**kwargs)
        return cls(**top)


def _nested_type(f: Any) -> type | None:
    """The dataclass type of a nested config field, else None."""
    kind = f.type if isinstance(f.type, type) else globals().get(str(f.type))
    return kind if isinstance(kind, type) and is_dataclass(kind) else None


def flatten_parameters(values: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested names to dotted ones, the form of ROS parameters.

    ``{"timing": {"cruise_speed": 1}}`` -> ``{"timing.cruise_speed": 1}``; dotted names pass.
    """
    out: dict[str, Any] = {}
    for key, value in values.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten_parameters(value, name + "."))
        else:
            out[name] = value
    return out


def renamed_parameters(cls: type | None = None) -> dict[str, str]:
    """Old flat parameter name -> its dotted name, for every field of a nested config.

    ``cruise_speed`` -> ``timing.cruise_speed``; ``cls`` defaults to :class:`PlannerConfig`.
    """
    cls = cls or PlannerConfig
    out: dict[str, str] = {}
    for f in fields(cls):
        kind = _nested_type(f)
        if kind is not None:
            for sub in fields(kind):
                out.setdefault(sub.name, f"{f.name}.{sub.name}")
    return out
