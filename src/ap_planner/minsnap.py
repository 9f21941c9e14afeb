"""Minimum-snap piecewise polynomials for the flat outputs (x, y, z, yaw), solved with OSQP.

Each segment ``i`` of each output is a 7th-order polynomial in the normalised time
``s = (t - t_i) / T_i`` in [0, 1], ``p_i(s) = sum_k a_ik s^k``. Working in ``s`` keeps every
coefficient of order one whatever the segment durations are; the physical derivatives are
``d^r p / dt^r = T_i^-r d^r p / ds^r`` and the snap cost of a segment is
``int_0^T (d^4 p/dt^4)^2 dt = T^-7 int_0^1 (d^4 p/ds^4)^2 ds``.

One sparse QP holds the four outputs side by side (block-diagonal cost and constraints):

* every segment starts and ends at its waypoints;
* derivatives 1-4 (position) and 1-2 (yaw) are continuous at interior waypoints;
* derivatives 1-3 (velocity, acceleration, jerk; for yaw its rate, acceleration, jerk) are
  zero at both ends, so the body starts and stops at rest with zero body rates. These are
  all the end conditions a single 7th-order segment can meet together with its two
  positions (8 coefficients), so trajectories of any number of segments use the same rule.

The yaw may have more segments than the position (the goal spin): after the last position
segment the position holds still at the goal while the yaw keeps turning.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import numpy.typing as npt
import osqp
import scipy.sparse as sp

from .config import MinSnapConfig
from .errors import PlannerError

__all__ = [
    "DEGREE",
    "FlatState",
    "PiecewisePolynomial",
    "QPProblem",
    "Trajectory",
    "build_qp",
    "derivative_row",
    "snap_cost_matrix",
    "solve_min_snap",
]

DEGREE = 7
N_COEF = DEGREE + 1
POSITION_CONTINUITY = (1, 2, 3, 4)
YAW_CONTINUITY = (1, 2)
END_DERIVATIVES = (1, 2, 3)
COST_ORDER = 4

_K = np.arange(N_COEF)


def _falling(k: npt.NDArray[np.int64], r: int) -> npt.NDArray[np.float64]:
    """Falling factorial k (k-1) ... (k-r+1), zero where k < r."""
    out = np.ones(k.shape, dtype=np.float64)
    for m in range(r):
        out *= k - m
    return np.where(k >= r, out, 0.0)


def derivative_row(s: float, r: int) -> npt.NDArray[np.float64]:
    """(8,) row ``v`` with ``v @ a = d^r p / ds^r`` at normalised time ``s``."""
    pw = np.where(_K >= r, _K - r, 0)
    return _falling(_K, r) * np.power(float(s), pw)


def snap_cost_matrix(r: int = COST_ORDER) -> npt.NDArray[np.float64]:
    """(8, 8) ``H`` with ``a @ H @ a = int_0^1 (d^r p / ds^r)^2 ds``."""
    c = _falling(_K, r)
    e = _K[:, None] + _K[None, :] - 2 * r + 1
    with np.errstate(divide="ignore", invalid="ignore"):
        h = np.where(e > 0, np.outer(c, c) / np.where(e > 0, e, 1), 0.0)
    return h


_H = snap_cost_matrix()
_D0 = {r: derivative_row(0.0, r) for r in range(N_COEF)}
_D1 = {r: derivative_row(1.0, r) for r in range(N_COEF)}


@dataclass(frozen=True)
class PiecewisePolynomial:
    """Segments of 7th-order polynomials in normalised time, for D outputs at once."""

    coeffs: npt.NDArray[np.float64]
    """(S, 8, D) coefficients of ``s^0 .. s^7`` per segment and output."""
    durations: npt.NDArray[np.float64]
    """(S,) segment durations, s."""

    @property
    def breaks(self) -> npt.NDArray[np.float64]:
        """(S + 1,) segment start times and the end time, s."""
        return np.concatenate([[0.0], np.cumsum(self.durations)])

    @property
    def duration(self) -> float:
        """Total time, s."""
        return float(self.durations.sum())

    def evaluate(self, t: npt.ArrayLike, r: int = 0) -> npt.NDArray[np.float64]:
        """(N, D) r-th time derivative at times ``t`` (s).

        Before 0 the start value and after the end the end value are held (derivatives 0).
        """
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        breaks = self.breaks
        n_seg = len(self.durations)
        seg = np.clip(np.searchsorted(breaks, t, side="right") - 1, 0, n_seg - 1)
        tau = np.clip(t, 0.0, breaks[-1]) - breaks[seg]
        s = np.clip(tau / self.durations[seg], 0.0, 1.0)
        pw = np.where(_K >= r, _K - r, 0)
        basis = _falling(_K, r)[None, :] * np.power(s[:, None], pw[None, :])  # (N, 8)
        vals = np.einsum("nk,nkd->nd", basis, self.coeffs[seg])
        vals = vals / self.durations[seg][:, None] ** r
        if r > 0:
            outside = (t < 0.0) | (t > breaks[-1])
            vals[outside] = 0.0
        return vals

    def scaled(self, factor: float) -> PiecewisePolynomial:
        """The same path traversed ``factor`` times slower (durations times ``factor``)."""
        return PiecewisePolynomial(self.coeffs, self.durations * float(factor))


class FlatState(NamedTuple):
    """Flat outputs and their derivatives at N times (world frame, z up)."""

    t: npt.NDArray[np.float64]
    """(N,) time from the trajectory start, s."""
    position: npt.NDArray[np.float64]
    """(N, 3) m."""
    velocity: npt.NDArray[np.float64]
    """(N, 3) m/s."""
    acceleration: npt.NDArray[np.float64]
    """(N, 3) m/s^2."""
    jerk: npt.NDArray[np.float64]
    """(N, 3) m/s^3."""
    snap: npt.NDArray[np.float64]
    """(N, 3) m/s^4."""
    yaw: npt.NDArray[np.float64]
    """(N,) rad, unwrapped."""
    yaw_rate: npt.NDArray[np.float64]
    """(N,) rad/s."""
    yaw_acceleration: npt.NDArray[np.float64]
    """(N,) rad/s^2."""


@dataclass(frozen=True)
class Trajectory:
    """A min-snap trajectory: position pieces, then yaw pieces (which may run longer)."""

    position: PiecewisePolynomial | None
    """Pieces of (x, y, z); None when the body stays at ``hold_position`` (spin in place)."""
    yaw: PiecewisePolynomial
    """Pieces of yaw (D = 1)."""
    hold_position: npt.NDArray[np.float64]
    """(3,) where the body is when ``position`` has ended (or throughout if None), m."""
    cost: float = float("nan")
    """Integral of squared snap (position) plus squared 4th derivative of yaw."""

    @property
    def duration(self) -> float:
        """Total time (yaw spin included), s."""
        pos = self.position.duration if self.position is not None else 0.0
        return max(pos, self.yaw.duration)

    @property
    def path_duration(self) -> float:
        """Time until the position stops (the goal spin starts), s."""
        return self.position.duration if self.position is not None else 0.0

    def scaled(self, factor: float) -> Trajectory:
        """Uniformly slower by ``factor`` (>= 1 slows down); still min-snap for the new times."""
        if not factor > 0:
            raise PlannerError(f"time scale factor must be > 0, got {factor}")
        pos = self.position.scaled(factor) if self.position is not None else None
        return Trajectory(pos, self.yaw.scaled(factor), self.hold_position, self.cost / factor**7)

    def sample(self, t: npt.ArrayLike) -> FlatState:
        """Flat state at times ``t`` (s); held at rest outside [0, duration]."""
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        n = len(t)
        if self.position is not None:
            pos = [self.position.evaluate(t, r) for r in range(5)]
        else:
            pos = [np.broadcast_to(self.hold_position, (n, 3)).copy()]
            pos += [np.zeros((n, 3)) for _ in range(4)]
        yaw = [self.yaw.evaluate(t, r)[:, 0] for r in range(3)]
        return FlatState(t, *pos, *yaw)

    def times(self, rate_hz: float) -> npt.NDArray[np.float64]:
        """(N,) sample times at ``rate_hz`` from 0, ending exactly at the duration, s."""
        if not rate_hz > 0:
            raise PlannerError(f"sample rate must be > 0 Hz, got {rate_hz}")
        n = max(2, int(math.ceil(self.duration * rate_hz)) + 1)
        return np.linspace(0.0, self.duration, n)

    def to_sampled_states(self, rate_hz: float):
        """``ap_msgs_py.trajectory.SampledStates`` at ``rate_hz`` (end point included)."""
        from ap_msgs_py.trajectory import SampledStates

        st = self.sample(self.times(rate_hz))
        return SampledStates(
            t=st.t,
            position=st.position,
            velocity=st.velocity,
            acceleration=st.acceleration,
            yaw=st.yaw,
            yaw_rate=st.yaw_rate,
        )


class QPProblem(NamedTuple):
    """The assembled QP ``min 1/2 x P x  s.t.  A x = b`` and how to read its solution."""

    P: sp.csc_matrix
    """(n, n) cost (symmetric), scaled per output block."""
    A: sp.csc_matrix
    """(m, n) equality constraints, each row divided by its largest physical coefficient."""
    b: npt.NDArray[np.float64]
    """(m,) right-hand side (divided likewise)."""
    blocks: tuple[tuple[int, int], ...]
    """(offset, n_segments) of each output's coefficients in x."""
    cost_scales: tuple[float, ...]
    """Factor each output's true cost was multiplied by in P."""
    row_norm: npt.NDArray[np.float64]
    """(m,) largest physical coefficient of each row (A_physical = diag(row_norm) A)."""


def _output_block(
    values: npt.NDArray[np.float64],
    durations: npt.NDArray[np.float64],
    continuity: tuple[int, ...],
):
    """Cost and constraints of one output: (H block, rows, cols, data, b, n_rows)."""
    n_seg = len(durations)
    rows: list[npt.NDArray[np.int64]] = []
    cols: list[npt.NDArray[np.int64]] = []
    data: list[npt.NDArray[np.float64]] = []
    rhs: list[npt.NDArray[np.float64]] = []
    row = 0
    seg = np.arange(n_seg)

    def add(seg_idx: npt.NDArray[np.int64], vec: npt.NDArray[np.float64], scale, r0: int):
        # one row per entry of seg_idx, 8 entries each
        k = len(seg_idx)
        rows.append(np.repeat(np.arange(r0, r0 + k), N_COEF))
        cols.append((seg_idx[:, None] * N_COEF + _K[None, :]).ravel())
        data.append((np.asarray(scale, dtype=np.float64)[:, None] * vec[None, :]).ravel())

    # Waypoints: start and end of each segment.
    add(seg, _D0[0], np.ones(n_seg), row)
    rhs.append(values[:-1])
    row += n_seg
    add(seg, _D1[0], np.ones(n_seg), row)
    rhs.append(values[1:])
    row += n_seg
    # Continuity at interior waypoints, physical derivatives.
    if n_seg > 1:
        left = seg[:-1]
        right = seg[1:]
        for r in continuity:
            add(left, _D1[r], durations[left] ** -float(r), row)
            add(right, _D0[r], -(durations[right] ** -float(r)), row)
            rhs.append(np.zeros(n_seg - 1))
            row += n_seg - 1
    # Rest at both ends.
    for r in END_DERIVATIVES:
        add(np.array([0]), _D0[r], np.array([durations[0] ** -float(r)]), row)
        add(np.array([n_seg - 1]), _D1[r], np.array([durations[-1] ** -float(r)]), row + 1)
        rhs.append(np.zeros(2))
        row += 2
    weights = durations ** (1.0 - 2.0 * COST_ORDER)
    return (
        weights,
        np.concatenate(rows),
        np.concatenate(cols),
        np.concatenate(data),
        np.concatenate(rhs),
        row,
    )


def build_qp(
    position_waypoints: npt.ArrayLike | None,
    position_times: npt.ArrayLike | None,
    yaw_waypoints: npt.ArrayLike,
    yaw_times: npt.ArrayLike,
) -> QPProblem:
    """Assemble the joint QP of x, y, z (over the position segments) and yaw.

    Args:
        position_waypoints: (K, 3) m, or None for no position motion.
        position_times: (K - 1,) s.
        yaw_waypoints: (L,) rad, unwrapped.
        yaw_times: (L - 1,) s.

    Raises:
        PlannerError: inconsistent shapes or non-positive durations.
    """
    outputs: list[tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], tuple[int, ...]]] = []
    if position_waypoints is not None:
        wp = np.asarray(position_waypoints, dtype=np.float64)
        tp = np.asarray(position_times, dtype=np.float64).reshape(-1)
        if wp.ndim != 2 or wp.shape[1] != 3 or len(wp) < 2 or len(tp) != len(wp) - 1:
            raise PlannerError(
                f"position waypoints must be (K >= 2, 3) with K - 1 times, got {wp.shape} "
                f"and {tp.shape}"
            )
        for d in range(3):
            outputs.append((wp[:, d], tp, POSITION_CONTINUITY))
    yw = np.asarray(yaw_waypoints, dtype=np.float64).reshape(-1)
    ty = np.asarray(yaw_times, dtype=np.float64).reshape(-1)
    if len(yw) < 2 or len(ty) != len(yw) - 1:
        raise PlannerError(
            f"yaw waypoints must be (L >= 2,) with L - 1 times, got {yw.shape} and {ty.shape}"
        )
    outputs.append((yw, ty, YAW_CONTINUITY))
    for values, times, _ in outputs:
        if not (np.all(np.isfinite(values)) and np.all(np.isfinite(times))):
            raise PlannerError("waypoints and segment times must be finite")
        if np.any(times <= 0):
            raise PlannerError(f"segment times must be > 0 s, got min {times.min()}")
    p_rows, p_cols, p_data, a_rows, a_cols, a_data, b_parts = [], [], [], [], [], [], []
    blocks, scales = [], []
    col_off = 0
    row_off = 0
    hr, hc = np.nonzero(_H)
    hv = _H[hr, hc]
    for values, times, continuity in outputs:
        weights, r, c, d, b, n_rows = _output_block(values, times, continuity)
        scale = 1.0 / float(weights.max())
        base = col_off + N_COEF * np.arange(len(times))[:, None]
        p_rows.append((base + hr[None, :]).ravel())
        p_cols.append((base + hc[None, :]).ravel())
        p_data.append(((weights * scale)[:, None] * hv[None, :]).ravel())
        a_rows.append(r + row_off)
        a_cols.append(c + col_off)
        a_data.append(d)
        b_parts.append(b)
        blocks.append((col_off, len(times)))
        scales.append(scale)
        col_off += len(times) * N_COEF
        row_off += n_rows
    P = sp.csc_matrix(
        (np.concatenate(p_data), (np.concatenate(p_rows), np.concatenate(p_cols))),
        shape=(col_off, col_off),
    )
    rows = np.concatenate(a_rows)
    data = np.concatenate(a_data)
    # Row equilibration: every constraint's largest coefficient becomes 1 (the physical
    # derivative rows carry factors T^-r * r!-like numbers).
    row_norm = np.zeros(row_off)
    np.maximum.at(row_norm, rows, np.abs(data))
    row_norm[row_norm == 0] = 1.0
    A = sp.csc_matrix(
        (data / row_norm[rows], (rows, np.concatenate(a_cols))), shape=(row_off, col_off)
    )
    b_all = np.concatenate(b_parts) / row_norm
    return QPProblem(P, A, b_all, tuple(blocks), tuple(scales), row_norm)


def _solve(solver: osqp.OSQP, qp: QPProblem) -> tuple[npt.NDArray[np.float64], str, float]:
    result = solver.solve(raise_error=False)
    x = result.x
    status = str(result.info.status)
    if x is None or not np.all(np.isfinite(x)):
        return np.zeros(qp.A.shape[1]), status, float("inf")
    residual = float(np.max(np.abs(qp.A @ x - qp.b))) if len(qp.b) else 0.0
    return np.asarray(x, dtype=np.float64), status, residual


def solve_min_snap(
    position_waypoints: npt.ArrayLike | None,
    position_times: npt.ArrayLike | None,
    yaw_waypoints: npt.ArrayLike,
    yaw_times: npt.ArrayLike,
    config: MinSnapConfig | None = None,
) -> Trajectory:
    """Minimum-snap trajectory through the waypoints with the given segment times.

    Args:
        position_waypoints: (K, 3) m (K >= 2), or None to hold ``yaw``-only motion at
            ``hold`` (then pass the position to hold as a (1, 3) array instead).
        position_times: (K - 1,) s.
        yaw_waypoints: (L,) rad, unwrapped; its first K - 1 segments share the position
            times, the rest are yaw-only (the goal spin).
        yaw_times: (L - 1,) s.
        config: solver settings.

    Returns:
        The trajectory.

    Raises:
        PlannerError: bad input, OSQP did not report ``solved``, or a constraint residual
            is above ``config.constraint_tol``.
    """
    config = config or MinSnapConfig()
    hold = None
    if position_waypoints is not None:
        wp = np.asarray(position_waypoints, dtype=np.float64)
        if wp.ndim == 2 and len(wp) == 1:
            hold = wp[0].copy()
            position_waypoints = None
    qp = build_qp(position_waypoints, position_times, yaw_waypoints, yaw_times)
    P = sp.triu(qp.P, format="csc")
    q = np.zeros(qp.P.shape[0])
    attempts = []
    try:
        for eps in config.eps:
            solver = osqp.OSQP()
            solver.setup(
                P,
                q,
                qp.A,
                qp.b,
                qp.b,
                verbose=False,
                eps_abs=float(eps),
                eps_rel=float(eps),
                max_iter=int(config.max_iter),
                polishing=bool(config.polish),
                polish_refine_iter=int(config.polish_refine_iter),
            )
            x, status, residual = _solve(solver, qp)
            attempts.append(f"eps {eps:g}: {status!r}, residual {residual:.3g}")
            if status == "solved" and residual <= config.constraint_tol:
                break
    except (ValueError, RuntimeError, osqp.OSQPException) as err:
        raise PlannerError(
            f"OSQP failed on the min-snap QP ({qp.A.shape[1]} vars): {err}"
        ) from err
    if status != "solved" or residual > config.constraint_tol:
        raise PlannerError(
            f"min-snap QP solve not accurate (tolerance {config.constraint_tol:.3g}): "
            f"{'; '.join(attempts)}; check the waypoints and segment times"
        )
    pieces = []
    cost = 0.0
    px = qp.P @ x
    for (off, n_seg), scale in zip(qp.blocks, qp.cost_scales, strict=True):
        sl = slice(off, off + n_seg * N_COEF)
        pieces.append(x[sl].reshape(n_seg, N_COEF))
        cost += float(x[sl] @ px[sl]) / scale
    yaw_t = np.asarray(yaw_times, dtype=np.float64).reshape(-1)
    yaw = PiecewisePolynomial(pieces[-1][:, :, None].copy(), yaw_t.copy())
    if len(pieces) == 4:
        pos_t = np.asarray(position_times, dtype=np.float64).reshape(-1)
        coeffs = np.stack(pieces[:3], axis=-1)
        position = PiecewisePolynomial(coeffs, pos_t.copy())
        hold = np.asarray(position_waypoints, dtype=np.float64)[-1].copy()
        return Trajectory(position, yaw, hold, cost)
    if hold is None:
        raise PlannerError("a yaw-only trajectory needs the position to hold as a (1, 3) array")
    return Trajectory(None, yaw, hold, cost)
