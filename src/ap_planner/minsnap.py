"""Minimum-snap piecewise polynomials for the flat outputs (x, y, z, yaw).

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

The QP has equality constraints only, so its optimum is the solution of one linear (KKT)
system, which :func:`solve_min_snap` factorises directly with a sparse LU (see
:func:`solve_kkt` for why that, not OSQP, is the default). An answer is accepted by its
constraint residuals in physical units (:func:`constraint_residuals`): metres, radians and
m/s^r or rad/s^r, against the tolerances of :class:`~ap_planner.config.MinSnapConfig`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import numpy.typing as npt
import osqp
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .config import MinSnapConfig
from .errors import PlannerError

__all__ = [
    "DEGREE",
    "FlatState",
    "PiecewisePolynomial",
    "QPProblem",
    "Trajectory",
    "build_qp",
    "constraint_residuals",
    "derivative_row",
    "snap_cost_matrix",
    "solve_kkt",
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
    row_order: npt.NDArray[np.int64] | None = None
    """(m,) what each row constrains: 0 a waypoint value (m or rad), r >= 1 the r-th time
    derivative (a continuity jump or an end value, m/s^r or rad/s^r)."""
    row_output: npt.NDArray[np.int64] | None = None
    """(m,) index into ``blocks`` of the output each row belongs to (the last is the yaw)."""
    row_segment: npt.NDArray[np.int64] | None = None
    """(m,) the waypoint each row is at (0 .. number of segments)."""


def _output_block(
    values: npt.NDArray[np.float64],
    durations: npt.NDArray[np.float64],
    continuity: tuple[int, ...],
):
    """Cost and constraints of one output.

    Returns:
        (cost weights, rows, cols, data, b, n_rows, row orders, row waypoints).
    """
    n_seg = len(durations)
    rows: list[npt.NDArray[np.int64]] = []
    cols: list[npt.NDArray[np.int64]] = []
    data: list[npt.NDArray[np.float64]] = []
    rhs: list[npt.NDArray[np.float64]] = []
    orders: list[npt.NDArray[np.int64]] = []
    where: list[npt.NDArray[np.int64]] = []
    row = 0
    seg = np.arange(n_seg)

    def label(order: int, waypoints: npt.NDArray[np.int64]) -> None:
        orders.append(np.full(len(waypoints), order, dtype=np.int64))
        where.append(np.asarray(waypoints, dtype=np.int64))

    def add(seg_idx: npt.NDArray[np.int64], vec: npt.NDArray[np.float64], scale, r0: int):
        # one row per entry of seg_idx, 8 entries each
        k = len(seg_idx)
        rows.append(np.repeat(np.arange(r0, r0 + k), N_COEF))
        cols.append((seg_idx[:, None] * N_COEF + _K[None, :]).ravel())
        data.append((np.asarray(scale, dtype=np.float64)[:, None] * vec[None, :]).ravel())

    # Waypoints: start and end of each segment.
    add(seg, _D0[0], np.ones(n_seg), row)
    rhs.append(values[:-1])
    label(0, seg)
    row += n_seg
    add(seg, _D1[0], np.ones(n_seg), row)
    rhs.append(values[1:])
    label(0, seg + 1)
    row += n_seg
    # Continuity at interior waypoints, physical derivatives.
    if n_seg > 1:
        left = seg[:-1]
        right = seg[1:]
        for r in continuity:
            add(left, _D1[r], durations[left] ** -float(r), row)
            add(right, _D0[r], -(durations[right] ** -float(r)), row)
            rhs.append(np.zeros(n_seg - 1))
            label(r, right)
            row += n_seg - 1
    # Rest at both ends.
    for r in END_DERIVATIVES:
        add(np.array([0]), _D0[r], np.array([durations[0] ** -float(r)]), row)
        add(np.array([n_seg - 1]), _D1[r], np.array([durations[-1] ** -float(r)]), row + 1)
        rhs.append(np.zeros(2))
        label(r, np.array([0, n_seg]))
        row += 2
    weights = durations ** (1.0 - 2.0 * COST_ORDER)
    return (
        weights,
        np.concatenate(rows),
        np.concatenate(cols),
        np.concatenate(data),
        np.concatenate(rhs),
        row,
        np.concatenate(orders),
        np.concatenate(where),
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
    orders, outs, wheres = [], [], []
    blocks, scales = [], []
    col_off = 0
    row_off = 0
    hr, hc = np.nonzero(_H)
    hv = _H[hr, hc]
    for index, (values, times, continuity) in enumerate(outputs):
        weights, r, c, d, b, n_rows, order, where = _output_block(values, times, continuity)
        scale = 1.0 / float(weights.max())
        base = col_off + N_COEF * np.arange(len(times))[:, None]
        p_rows.append((base + hr[None, :]).ravel())
        p_cols.append((base + hc[None, :]).ravel())
        p_data.append(((weights * scale)[:, None] * hv[None, :]).ravel())
        a_rows.append(r + row_off)
        a_cols.append(c + col_off)
        a_data.append(d)
        b_parts.append(b)
        orders.append(order)
        outs.append(np.full(n_rows, index, dtype=np.int64))
        wheres.append(where)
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
    return QPProblem(
        P,
        A,
        b_all,
        tuple(blocks),
        tuple(scales),
        row_norm,
        np.concatenate(orders),
        np.concatenate(outs),
        np.concatenate(wheres),
    )


_POSITION_DERIVATIVES = ("waypoint", "velocity", "acceleration", "jerk", "snap")
_YAW_DERIVATIVES = ("waypoint", "rate", "acceleration", "jerk")


def constraint_residuals(qp: QPProblem, x: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """(m,) constraint residuals of ``x`` in physical units, ``|A_phys x - b_phys|``.

    The rows of ``qp.A`` are divided by their largest coefficient, so ``A x - b`` of a row
    that constrains the r-th derivative is in units of that coefficient (up to ~1e8 s^r for
    the snap of a 0.05 s segment); multiplied back by ``qp.row_norm`` each residual is a
    waypoint miss (m or rad) or a derivative jump or end value (m/s^r or rad/s^r, see
    ``qp.row_order``).
    """
    x = np.asarray(x, dtype=np.float64)
    return np.abs(qp.A @ x - qp.b) * qp.row_norm


def _tolerances(qp: QPProblem, config: MinSnapConfig) -> npt.NDArray[np.float64]:
    """(m,) accepted residual of each row in its physical unit."""
    tol = np.full(len(qp.b), float(config.derivative_tol))
    value = qp.row_order == 0
    yaw = qp.row_output == len(qp.blocks) - 1
    tol[value & yaw] = float(config.yaw_tol)
    tol[value & ~yaw] = float(config.position_tol)
    return tol


def _describe_row(qp: QPProblem, i: int) -> tuple[str, str]:
    """(what row ``i`` constrains, its unit), e.g. ('z jerk jump at waypoint 7', 'm/s^3')."""
    n_out = len(qp.blocks)
    out = int(qp.row_output[i])
    is_yaw = out == n_out - 1
    name = "yaw" if is_yaw else "xyz"[out]
    order = int(qp.row_order[i])
    k = int(qp.row_segment[i])
    base = "rad" if is_yaw else "m"
    if order == 0:
        return f"{name} waypoint {k}", base
    unit = f"{base}/s" if order == 1 else f"{base}/s^{order}"
    what = (_YAW_DERIVATIVES if is_yaw else _POSITION_DERIVATIVES)[order]
    n_seg = qp.blocks[out][1]
    where = "at the start" if k == 0 else "at the end" if k == n_seg else f"jump at waypoint {k}"
    return f"{name} {what} {where}", unit


def _check(
    qp: QPProblem, x: npt.NDArray[np.float64], tol: npt.NDArray[np.float64]
) -> tuple[bool, str]:
    """Whether every physical residual of ``x`` is within ``tol``, and the worst one in words."""
    if not np.all(np.isfinite(x)):
        return False, "non-finite answer"
    res = constraint_residuals(qp, x)
    i = int(np.argmax(res / tol))
    what, unit = _describe_row(qp, i)
    return bool(res[i] <= tol[i]), f"{res[i]:.3g} {unit} ({what}; tolerance {tol[i]:.3g} {unit})"


def _kkt_block_solve(
    P: sp.csc_matrix,
    A: sp.csc_matrix,
    b: npt.NDArray[np.float64],
    regularization: float,
    refine_iter: int,
) -> npt.NDArray[np.float64]:
    """(n, k) minimisers of one output block for the k right-hand sides ``b`` (m, k)."""
    n, m = P.shape[0], A.shape[0]
    P, A = P.tocoo(), A.tocoo()
    diag = np.arange(n + m)
    shift = np.concatenate([np.full(n, float(regularization)), np.full(m, -float(regularization))])
    K_factor = sp.csc_matrix(
        (
            np.concatenate([P.data, A.data, A.data, shift]),
            (
                np.concatenate([P.row, A.row + n, A.col, diag]),
                np.concatenate([P.col, A.col, A.row + n, diag]),
            ),
        ),
        shape=(n + m, n + m),
    )
    rhs = np.concatenate([np.zeros((n, b.shape[1])), b], axis=0)

    def residual(z: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        # against the exact (unshifted) KKT matrix
        return rhs - (K_factor @ z - shift[:, None] * z)

    try:
        lu = spla.splu(K_factor)
        z = lu.solve(rhs)
        r = residual(z)
        norm = float(np.max(np.abs(r)))
        for _ in range(int(refine_iter)):
            if not norm > 0:
                break
            z_new = z + lu.solve(r)
            r_new = residual(z_new)
            norm_new = float(np.max(np.abs(r_new)))
            if norm_new < norm:
                z, r = z_new, r_new
            if not norm_new < 0.5 * norm:  # at round-off (typically after 1-2 steps)
                break
            norm = min(norm, norm_new)
    except (RuntimeError, ValueError) as err:  # SuperLU: "Factor is exactly singular"
        raise PlannerError(
            f"sparse LU of the min-snap KKT system ({n} variables, {m} constraints) failed: {err}"
        ) from err
    if not np.all(np.isfinite(z)):
        raise PlannerError(
            f"sparse LU of the min-snap KKT system ({n} variables, {m} constraints) gave a "
            "non-finite answer"
        )
    return z[:n]


def _column_block(M: sp.csc_matrix, c0: int, c1: int, r0: int, r1: int) -> sp.csc_matrix:
    """Columns c0:c1 of ``M`` as rows r0:r1 (all their entries lie there), without copying."""
    lo, hi = M.indptr[c0], M.indptr[c1]
    return sp.csc_matrix(
        (M.data[lo:hi], M.indices[lo:hi] - r0, M.indptr[c0 : c1 + 1] - lo),
        shape=(r1 - r0, c1 - c0),
    )


def _output_blocks(qp: QPProblem):
    """Per output: (column slice, row slice, P block, A block); P and A are block-diagonal."""
    n, m = qp.P.shape[0], qp.A.shape[0]
    if qp.row_output is None:  # a hand-made QPProblem: one block
        return [(slice(0, n), slice(0, m), qp.P.tocsc(), qp.A.tocsc())]
    P, A = qp.P.tocsc(), qp.A.tocsc()
    bounds = np.flatnonzero(np.diff(qp.row_output)) + 1
    row_starts = np.concatenate([[0], bounds])
    row_ends = np.concatenate([bounds, [m]])
    out = []
    for (off, n_seg), r0, r1 in zip(qp.blocks, row_starts, row_ends, strict=True):
        c1 = off + n_seg * N_COEF
        out.append(
            (
                slice(off, c1),
                slice(int(r0), int(r1)),
                _column_block(P, off, c1, off, c1),
                _column_block(A, off, c1, int(r0), int(r1)),
            )
        )
    return out


def _same_block(a, b) -> bool:
    """Whether two (P, A) blocks from :func:`_output_blocks` hold the same entries."""
    return all(
        u.shape == v.shape
        and np.array_equal(u.indptr, v.indptr)
        and np.array_equal(u.indices, v.indices)
        and np.array_equal(u.data, v.data)
        for u, v in ((a[2], b[2]), (a[3], b[3]))
    )


def solve_kkt(
    qp: QPProblem, regularization: float = 1e-12, refine_iter: int = 5
) -> npt.NDArray[np.float64]:
    """Exact minimiser of ``1/2 x P x  s.t.  A x = b`` from sparse LUs of its KKT system.

    Solves ``[[P, A^T], [A, 0]] [x; y] = [0; b]``, factorising it with ``delta`` =
    ``regularization`` added on the diagonal (+ on P, - on the constraint block) and removing
    that perturbation by iterative refinement against the exact matrix. The outputs are
    independent (block-diagonal P and A), so each output's block is solved on its own, and
    x, y and z, which share their matrices, share one factorisation (three right-hand sides).

    Why this and not OSQP is the default (``MinSnapConfig.method``): with equality
    constraints only, the QP *is* this linear system, so one factorisation gives the answer to
    round-off (constraint residuals ~1e-12 in physical units), while OSQP's ADMM plus
    polishing (itself a regularised KKT solve with refinement) is an iterative detour whose
    accuracy degrades with the spread of segment durations (the cost weights go as T^-7).
    Measured for the whole ``solve_min_snap`` (2 shared CPU cores, OSQP 1.1.3, scipy 1.17,
    planner-like paths with ballerina yaw; direct vs the former OSQP-only solve): 3 waypoints
    1.7 vs 1.7 ms, 20 waypoints 2.5 vs 5 ms, 100-150 waypoints 6-17 vs 30-70 ms; densified
    doorway paths of 113 and 225 waypoints 6-16 and 24 ms vs 145-200 and 445 ms, where
    OSQP's answer was then rejected anyway (its KKT matrix has condition ~1e13 there, and
    its curve can stray ~1 cm from the optimum on long segments). The KKT matrix is
    nonsingular: A has full row rank (Hermite-type conditions on each segment) and P is
    positive definite on its null space (a feasible polynomial with zero snap everywhere
    and zero waypoints is zero).

    Raises:
        PlannerError: a factorisation failed (a singular system) or the answer is not
            finite.
    """
    groups: list[list] = []
    for block in _output_blocks(qp):
        if groups and _same_block(groups[-1][0], block):
            groups[-1].append(block)  # x, y, z: one factorisation, several right-hand sides
        else:
            groups.append([block])
    x = np.empty(qp.P.shape[0])
    for group in groups:
        _, _, Pb, Ab = group[0]
        b = np.stack([qp.b[rows] for _, rows, _, _ in group], axis=1)
        z = _kkt_block_solve(Pb, Ab, b, regularization, refine_iter)
        for k, (cols, _, _, _) in enumerate(group):
            x[cols] = z[:, k]
    return x


def _attempts(method: str, qp: QPProblem, config: MinSnapConfig):
    """Yield ``(label, x or None, problem)`` for each try of ``method``.

    ``problem`` is '' when the solver itself reports success (the caller checks residuals).
    """
    if method == "kkt":
        try:
            yield "kkt", solve_kkt(qp, config.kkt_regularization, config.kkt_refine_iter), ""
        except PlannerError as err:
            yield "kkt", None, str(err)
        return
    P = sp.triu(qp.P, format="csc")
    q = np.zeros(qp.P.shape[0])
    for eps in config.eps:
        label = f"osqp eps {eps:g}"
        try:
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
            result = solver.solve(raise_error=False)
        except (ValueError, RuntimeError, osqp.OSQPException) as err:
            yield label, None, f"OSQP failed: {err}"
            continue
        status = str(result.info.status)
        x = result.x
        if x is None or not np.all(np.isfinite(x)):
            yield label, None, f"status {status!r}, no finite answer"
            continue
        yield label, np.asarray(x, dtype=np.float64), "" if status == "solved" else repr(status)


def solve_min_snap(
    position_waypoints: npt.ArrayLike | None,
    position_times: npt.ArrayLike | None,
    yaw_waypoints: npt.ArrayLike,
    yaw_times: npt.ArrayLike,
    config: MinSnapConfig | None = None,
) -> Trajectory:
    """Minimum-snap trajectory through the waypoints with the given segment times.

    The QP is solved with ``config.method`` (default: the direct KKT solve, see
    :func:`solve_kkt`), then, if that fails or misses a tolerance and ``config.fallback``,
    with the other method (OSQP: each of ``config.eps`` in turn). The first answer whose
    constraint residuals (:func:`constraint_residuals`, physical units) are all within
    ``config.position_tol`` (m), ``config.yaw_tol`` (rad) and ``config.derivative_tol``
    (m/s^r, rad/s^r) is used.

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
        PlannerError: bad input, or no method gave an answer within the tolerances (the
            message lists each attempt with its worst physical residual).
    """
    config = config or MinSnapConfig()
    hold = None
    if position_waypoints is not None:
        wp = np.asarray(position_waypoints, dtype=np.float64)
        if wp.ndim == 2 and len(wp) == 1:
            hold = wp[0].copy()
            position_waypoints = None
    qp = build_qp(position_waypoints, position_times, yaw_waypoints, yaw_times)
    tol = _tolerances(qp, config)
    methods = [config.method]
    if config.fallback:
        methods.append("osqp" if config.method == "kkt" else "kkt")
    report: list[str] = []
    x = None
    for method in methods:
        for label, candidate, problem in _attempts(method, qp, config):
            if candidate is None:
                report.append(f"{label}: {problem}")
                continue
            ok, worst = _check(qp, candidate, tol)
            report.append(f"{label}: {problem + ', ' if problem else ''}largest residual {worst}")
            if ok and not problem:
                x = candidate
                break
        if x is not None:
            break
    if x is None:
        segments = f"{qp.blocks[-1][1]} yaw segments"
        if len(qp.blocks) > 1:
            segments = f"{qp.blocks[0][1]} position and {segments}"
        raise PlannerError(
            f"min-snap QP solve not accurate ({segments}, {qp.A.shape[1]} variables; "
            f"tolerances {config.position_tol:.3g} m, {config.yaw_tol:.3g} rad, "
            f"{config.derivative_tol:.3g} per s^r): {'; '.join(report)}; "
            "check the waypoints and segment times"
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
