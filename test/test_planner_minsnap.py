import json
import math
import re
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import osqp
import pytest
import scipy.linalg
import scipy.sparse as sp

from ap_planner.config import MinSnapConfig, PlannerConfig, QuadrotorParams, TimingConfig
from ap_planner.errors import PlannerError
from ap_planner.flatness import check_feasibility, flat_to_attitude
from ap_planner.minsnap import (
    END_DERIVATIVES,
    N_COEF,
    build_qp,
    constraint_residuals,
    derivative_row,
    solve_kkt,
    solve_min_snap,
)
from ap_planner.planner import TrajectoryBuilder
from ap_planner.timing import segment_times, trapezoid
from ap_planner.yaw import ballerina_yaw


def _waypoints(k, seed):
    rng = np.random.default_rng(seed)
    wp = np.cumsum(rng.uniform(-1.0, 1.0, size=(k, 3)), axis=0)
    return wp


def _derivs_at(poly, seg, s, r):
    return (derivative_row(s, r) @ poly.coeffs[seg]) / poly.durations[seg] ** r


def test_core_does_not_import_rclpy():
    code = (
        "import sys; import ap_planner.planner, ap_planner.baselines, ap_planner.minsnap; "
        "sys.exit(int('rclpy' in sys.modules))"
    )
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


@pytest.mark.parametrize("k", [2, 3, 7])
def test_min_snap_waypoints_continuity_and_rest(k):
    wp = _waypoints(k, k)
    times = segment_times(wp)
    yaw = ballerina_yaw(times, 0.4)
    traj = solve_min_snap(wp, times, yaw.waypoints, yaw.times)
    pos, yw = traj.position, traj.yaw
    # Through every waypoint (position and yaw).
    np.testing.assert_allclose(traj.sample(pos.breaks).position, wp, atol=1e-8)
    np.testing.assert_allclose(yw.evaluate(yw.breaks)[:, 0], yaw.waypoints, atol=1e-8)
    # Continuity at interior waypoints, left and right limits.
    for i in range(len(pos.durations) - 1):
        for r in (1, 2, 3, 4):
            left = _derivs_at(pos, i, 1.0, r)
            right = _derivs_at(pos, i + 1, 0.0, r)
            np.testing.assert_allclose(left, right, atol=1e-6, rtol=0)
    for i in range(len(yw.durations) - 1):
        for r in (1, 2):
            np.testing.assert_allclose(
                _derivs_at(yw, i, 1.0, r), _derivs_at(yw, i + 1, 0.0, r), atol=1e-6, rtol=0
            )
    # Rest at both ends: every constrained derivative vanishes.
    for poly in (pos, yw):
        for r in END_DERIVATIVES:
            assert np.abs(_derivs_at(poly, 0, 0.0, r)).max() < 1e-6
            assert np.abs(_derivs_at(poly, len(poly.durations) - 1, 1.0, r)).max() < 1e-6
    # After the end everything holds still at the goal.
    late = traj.sample([traj.duration + 1.0])
    np.testing.assert_allclose(late.position[0], wp[-1], atol=1e-8)
    assert np.abs(late.velocity).max() == 0 and late.yaw_rate[0] == 0


def test_min_snap_cost_is_kkt_optimal():
    wp = _waypoints(6, 3)
    times = segment_times(wp)
    yaw_wp = np.linspace(0.0, 2 * math.pi, 6)
    qp = build_qp(wp, times, yaw_wp, times)
    traj = solve_min_snap(wp, times, yaw_wp, times)
    x_sol = np.concatenate(
        [traj.position.coeffs[:, :, d].ravel() for d in range(3)] + [traj.yaw.coeffs.ravel()]
    )
    P = qp.P.toarray()
    A = qp.A.toarray()
    n, m = P.shape[0], A.shape[0]
    kkt = np.block([[P, A.T], [A, np.zeros((m, m))]])
    sol = np.linalg.solve(kkt, np.concatenate([np.zeros(n), qp.b]))
    x_kkt = sol[:n]
    np.testing.assert_allclose(A @ x_kkt, qp.b, atol=1e-8)
    cost = lambda x: float(x @ P @ x)  # noqa: E731
    assert cost(x_sol) <= cost(x_kkt) * (1 + 1e-7) + 1e-12
    np.testing.assert_allclose(x_sol, x_kkt, atol=1e-5 * max(1.0, np.abs(x_kkt).max()))
    # Any other feasible polynomial of the same degree costs more.
    null = scipy.linalg.null_space(A)
    rng = np.random.default_rng(0)
    for _ in range(20):
        other = x_sol + null @ rng.normal(scale=0.1, size=null.shape[1])
        np.testing.assert_allclose(A @ other, qp.b, atol=1e-8)
        assert cost(other) > cost(x_sol)
    # The reported cost is the physical integral of squared snap (+ yaw 4th derivative).
    t = np.linspace(0, traj.duration, 40001)
    st = traj.sample(t)
    snap_yaw = traj.yaw.evaluate(t, 4)[:, 0]
    integrand = (st.snap**2).sum(axis=1) + snap_yaw**2
    integral = float(np.sum(0.5 * (integrand[1:] + integrand[:-1]) * np.diff(t)))
    assert integral == pytest.approx(traj.cost, rel=1e-3)


def test_spin_only_trajectory_holds_position():
    builder = TrajectoryBuilder()
    traj = builder.build(np.array([[1.0, 2.0, 1.5]]), 0.3)
    st = traj.sample(np.linspace(0, traj.duration, 50))
    np.testing.assert_allclose(st.position, [[1.0, 2.0, 1.5]] * 50)
    assert st.yaw[-1] - st.yaw[0] == pytest.approx(2 * math.pi, abs=1e-8)
    assert np.abs(st.yaw_rate).max() <= TimingConfig().yaw_rate * (1 + 1e-3)


def test_goal_spin_keeps_position_still():
    wp = np.array([[0.0, 0.0, 1.5], [2.0, 0.0, 1.5]])
    traj = TrajectoryBuilder().build(wp, 0.0)
    assert traj.duration > traj.path_duration
    t = np.linspace(traj.path_duration, traj.duration, 30)
    st = traj.sample(t)
    np.testing.assert_allclose(st.position, np.tile(wp[-1], (30, 1)), atol=1e-9)
    assert st.yaw[-1] - traj.sample([traj.path_duration]).yaw[0] == pytest.approx(2 * math.pi)
    assert traj.sample([traj.duration]).yaw[0] == pytest.approx(4 * math.pi)


def test_bad_input_raises_planner_error():
    wp = _waypoints(3, 1)
    with pytest.raises(PlannerError):
        solve_min_snap(wp, [1.0, -1.0], [0, 1, 2], [1.0, 1.0])
    with pytest.raises(PlannerError):
        solve_min_snap(wp, [1.0], [0, 1, 2], [1.0, 1.0])
    with pytest.raises(PlannerError, match="finite"):
        solve_min_snap(np.where(wp == wp[1, 0], np.nan, wp), [1.0, 1.0], [0, 1, 2], [1.0, 1.0])
    with pytest.raises(PlannerError):
        solve_min_snap(wp, [1.0, 1.0], [0.0], [])
    with pytest.raises(PlannerError, match="needs the position to hold"):
        solve_min_snap(None, None, [0, 1, 2], [1.0, 1.0])
    # An impossible accuracy demand is reported (both methods tried), never a None.
    impossible = MinSnapConfig(position_tol=1e-300, yaw_tol=1e-300, derivative_tol=1e-300)
    with pytest.raises(PlannerError, match=r"not accurate.*kkt: largest residual.*osqp eps"):
        solve_min_snap(wp, [1.0, 1.0], [0, 1, 2], [1.0, 1.0], impossible)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"method": "qp"},
        {"position_tol": 0.0},
        {"yaw_tol": -1e-3},
        {"derivative_tol": math.inf},
        {"kkt_regularization": -1.0},
        {"kkt_refine_iter": 1.5},
        {"eps": ()},
        {"max_iter": 0},
    ],
)
def test_bad_solver_config_raises_planner_error(kwargs):
    with pytest.raises(PlannerError, match="MinSnapConfig"):
        MinSnapConfig(**kwargs)


def test_old_equilibrated_tolerance_is_deprecated_not_fatal():
    with pytest.warns(DeprecationWarning, match="constraint_tol is ignored"):
        cfg = MinSnapConfig(constraint_tol=1e-8)
    wp = _waypoints(4, 2)
    times = segment_times(wp)
    yaw = ballerina_yaw(times, 0.0)
    traj = solve_min_snap(wp, times, yaw.waypoints, yaw.times, cfg)
    np.testing.assert_allclose(traj.sample(traj.position.breaks).position, wp, atol=1e-9)


DATA = Path(__file__).parent / "data"


def _assert_meets_constraints(traj, wp, yaw_wp, pos_tol=1e-3, yaw_tol=1e-3, der_tol=1e-3):
    """Waypoints within pos_tol m / yaw_tol rad; derivative jumps and end values within der_tol
    (m/s^r, rad/s^r), measured on the polynomials themselves."""
    pos, yw = traj.position, traj.yaw
    assert np.abs(traj.sample(pos.breaks).position - wp).max() <= pos_tol
    assert np.abs(yw.evaluate(yw.breaks)[:, 0] - yaw_wp).max() <= yaw_tol
    for poly, orders in ((pos, (1, 2, 3, 4)), (yw, (1, 2))):
        n = len(poly.durations)
        for r in orders:
            left = np.stack([_derivs_at(poly, i, 1.0, r) for i in range(n - 1)])
            right = np.stack([_derivs_at(poly, i + 1, 0.0, r) for i in range(n - 1)])
            assert np.abs(left - right).max() <= der_tol, (r, np.abs(left - right).max())
        for r in END_DERIVATIVES:
            assert np.abs(_derivs_at(poly, 0, 0.0, r)).max() <= der_tol
            assert np.abs(_derivs_at(poly, n - 1, 1.0, r)).max() <= der_tol


def test_densified_doorway_path_that_osqp_rejected_now_solves():
    """Regression: every goal failed with 'min-snap QP solve not accurate (tolerance 1e-08):
    eps 0.0001: 'solved', residual 2.6e-07; ...' on long densified paths.

    The recorded case (test/data/minsnap_densified_doorways.json, see its description) is a
    Dijkstra path through eight doorways, shortcut to 29 waypoints and densified twice the
    way candidate_to_goal does (113 waypoints), with the planner's segment times and
    ballerina yaw. The OSQP-only solver of commit 2c72a40 raised on it (its message is in the
    file): OSQP answered 'solved' to 1e-7 on the equilibrated rows, but the acceptance test
    wanted 1e-8.
    """
    case = json.loads((DATA / "minsnap_densified_doorways.json").read_text())
    wp = np.asarray(case["position_waypoints"])
    pt = np.asarray(case["position_times"])
    yw = np.asarray(case["yaw_waypoints"])
    yt = np.asarray(case["yaw_times"])
    assert wp.shape == (113, 3) and "not accurate" in case["old_error"]
    traj = solve_min_snap(wp, pt, yw, yt)
    _assert_meets_constraints(traj, wp, yw)
    # Far tighter than the tolerances in fact: the direct KKT solve is exact to round-off.
    assert np.abs(traj.sample(traj.position.breaks).position - wp).max() < 1e-9
    # OSQP alone, judged by the physical tolerances, agrees on the optimum (to 1e-4: its
    # answer misses the constraints by ~1e-4 m/s^r, which the T^-7 cost weights feel).
    via_osqp = solve_min_snap(wp, pt, yw, yt, MinSnapConfig(method="osqp", fallback=False))
    _assert_meets_constraints(via_osqp, wp, yw)
    assert via_osqp.cost == pytest.approx(traj.cost, rel=1e-4)
    # (Between waypoints OSQP's curve may still stray by a centimetre on the 13 s segments,
    # whose T^-7 cost weights leave the KKT matrix at condition ~1e13; the direct solve
    # matches a dense LU of it to 1e-9.)


def test_large_densified_problem_solves():
    """>= 120 waypoints, as three rounds of midpoint insertion make of a 16-waypoint path."""
    rng = np.random.default_rng(7)
    wp = np.zeros((16, 3))
    wp[:, :2] = np.cumsum(rng.uniform(-2.0, 2.0, size=(16, 2)), axis=0)
    wp[:, 2] = 1.5
    for _ in range(3):
        mid = 0.5 * (wp[:-1] + wp[1:])
        wp = np.insert(wp, np.arange(1, len(wp)), mid, axis=0)
    assert len(wp) == 121
    times = segment_times(wp)
    yaw = ballerina_yaw(times, 0.7)
    traj = solve_min_snap(wp, times, yaw.waypoints, yaw.times)
    _assert_meets_constraints(traj, wp, yaw.waypoints)
    qp = build_qp(wp, times, yaw.waypoints, yaw.times)
    x = solve_kkt(qp)
    assert constraint_residuals(qp, x).max() < 1e-8
    # Through the planner's builder too (limits enforced by uniform time scaling).
    built = TrajectoryBuilder().build(wp, 0.7)
    assert np.abs(built.sample(built.position.breaks).position - wp).max() < 1e-3


def test_residuals_are_in_physical_units():
    wp = _waypoints(5, 2)
    times = np.array([0.05, 0.4, 0.08, 2.0])  # very different durations: big row scalings
    yaw_wp = np.array([0.0, 0.5, 1.0, 1.5, 2.0])
    qp = build_qp(wp, times, yaw_wp, times)
    assert qp.row_order is not None and qp.row_output is not None
    x = solve_kkt(qp)
    base = constraint_residuals(qp, x)
    assert base.max() < 1e-7  # snap rows of the 0.05 s segment: row norm ~1e8
    # Perturb the s^4 coefficient of x's segment 2 by d: p += d s^4 on that segment.
    d = 1e-3
    off, _ = qp.blocks[0]
    xp = x.copy()
    xp[off + 2 * N_COEF + 4] += d
    res = constraint_residuals(qp, xp) - base
    T = times[2]
    on_x = qp.row_output == 0

    def row(order, waypoint):
        (i,) = np.flatnonzero(on_x & (qp.row_order == order) & (qp.row_segment == waypoint))
        return i

    # At the start of the segment (waypoint 2) only the snap changes: 4! d / T^4 in m/s^4.
    assert res[row(4, 2)] == pytest.approx(24 * d / T**4, rel=1e-6)
    # At its end (waypoint 3): position d (m), then 4 d / T, 12 d / T^2, 24 d / T^3, 24 d / T^4.
    i0 = [i for i in np.flatnonzero(on_x & (qp.row_order == 0) & (qp.row_segment == 3))]
    assert max(res[i0]) == pytest.approx(d, rel=1e-6)
    for r, c in ((1, 4), (2, 12), (3, 24), (4, 24)):
        assert res[row(r, 3)] == pytest.approx(c * d / T**r, rel=1e-6)
    # The equilibrated rows would have reported something else entirely.
    i = row(4, 2)
    assert abs(qp.A[i] @ xp - qp.b[i]) == pytest.approx(res[i] / qp.row_norm[i], rel=1e-6)
    assert qp.row_norm[i] > 1e5
    # Everything else is untouched.
    touched = np.zeros(len(res), bool)
    touched[[row(4, 2), *i0] + [row(r, 3) for r in (1, 2, 3, 4)]] = True
    assert np.abs(res[~touched]).max() < 1e-7


def test_error_message_reports_physical_residual():
    wp = _waypoints(4, 3)
    times = segment_times(wp)
    yaw = ballerina_yaw(times, 0.2)
    cfg = MinSnapConfig(method="osqp", fallback=False, eps=(1e-3,), max_iter=1, polish=False)
    with pytest.raises(PlannerError, match="not accurate") as info:
        solve_min_snap(wp, times, yaw.waypoints, yaw.times, cfg)
    msg = str(info.value)
    m = re.search(r"largest residual ([0-9.e+-]+) (m|rad)(/s(\^\d)?)? \(", msg)
    assert m, msg
    # The same OSQP run by hand: the reported number is the worst physical residual.
    qp = build_qp(wp, times, yaw.waypoints, yaw.times)
    solver = osqp.OSQP()
    solver.setup(
        sp.triu(qp.P, format="csc"),
        np.zeros(qp.P.shape[0]),
        qp.A,
        qp.b,
        qp.b,
        verbose=False,
        eps_abs=1e-3,
        eps_rel=1e-3,
        max_iter=1,
        polishing=False,
        polish_refine_iter=cfg.polish_refine_iter,
    )
    res = constraint_residuals(qp, solver.solve(raise_error=False).x)
    waypoint = qp.row_order == 0
    tol = np.where(waypoint, 1e-3, cfg.derivative_tol)
    assert float(m.group(1)) == pytest.approx(res[np.argmax(res / tol)], rel=1e-2)
    # With the fallback the direct solve rescues the same bad OSQP settings.
    ok = MinSnapConfig(method="osqp", eps=(1e-3,), max_iter=1, polish=False)
    _assert_meets_constraints(
        solve_min_snap(wp, times, yaw.waypoints, yaw.times, ok), wp, yaw.waypoints
    )


def test_osqp_rescues_a_failed_direct_solve():
    wp = _waypoints(6, 4)
    times = segment_times(wp)
    yaw = ballerina_yaw(times, 0.4)
    # A huge regularisation without refinement spoils the KKT answer (residuals ~1 m).
    bad = dict(kkt_regularization=1e-2, kkt_refine_iter=0)
    with pytest.raises(PlannerError, match=r"not accurate.*kkt: largest residual"):
        solve_min_snap(wp, times, yaw.waypoints, yaw.times, MinSnapConfig(**bad, fallback=False))
    traj = solve_min_snap(wp, times, yaw.waypoints, yaw.times, MinSnapConfig(**bad))
    _assert_meets_constraints(traj, wp, yaw.waypoints)


def test_trapezoid_respects_limits():
    for length, v, a, d in [(5.0, 0.5, 1.0, 1.0), (0.1, 0.5, 1.0, 2.0), (3.0, 1.2, 0.5, 0.8)]:
        prof = trapezoid(length, v, a, d)
        t = np.linspace(0, prof.duration, 2001)
        speed = prof.speed(t)
        assert speed.max() <= v + 1e-12
        dv = np.diff(speed) / np.diff(t)
        assert dv.max() <= a + 1e-9 and dv.min() >= -d - 1e-9
        assert prof.distance(prof.duration) == pytest.approx(length)
        np.testing.assert_allclose(prof.time_at(prof.distance(t)), t, atol=1e-9)
    long = trapezoid(5.0, 0.5, 1.0, 1.0)
    assert long.duration == pytest.approx(5.0 / 0.5 + 0.5)
    short = trapezoid(0.1, 0.5, 1.0, 1.0)
    assert short.peak_speed < 0.5 and short.duration == pytest.approx(2 * math.sqrt(0.1))


def test_segment_times_split_the_profile():
    wp = np.array([[0, 0, 0], [1, 0, 0], [1, 2, 0], [1, 2, 0.5]], float)
    cfg = TimingConfig()
    times = segment_times(wp, cfg)
    prof = trapezoid(3.5, cfg.cruise_speed, cfg.acceleration, cfg.deceleration)
    assert times.sum() == pytest.approx(prof.duration)
    # The middle (cruise) segment of 2 m takes 2 / 0.5 s.
    assert times[1] == pytest.approx(4.0)


def test_built_trajectory_respects_limits_and_flatness():
    wp = np.array([[0, 0, 1.0], [1.5, 0.2, 1.5], [1.6, 2.0, 1.5], [3.0, 2.5, 1.5]])
    timing = TimingConfig()
    traj = TrajectoryBuilder(timing).build(wp, 0.0)
    report = check_feasibility(traj, timing)
    assert report.feasible, report.violations
    assert report.peak_speed <= timing.cruise_speed * 1.001
    assert report.peak_acceleration <= timing.acceleration * 1.001
    # Without limit enforcement the raw allocation overshoots the cruise speed.
    raw = TrajectoryBuilder(TimingConfig(respect_limits=False)).build(wp, 0.0)
    assert check_feasibility(raw, timing).peak_speed > report.peak_speed
    # Flatness: body rates are the derivative of the attitude, hover thrust is m g.
    params = QuadrotorParams()
    t = np.linspace(0.05, traj.duration - 0.05, 40)
    h = 1e-5
    att = flat_to_attitude(traj.sample(t), params)
    r1 = flat_to_attitude(traj.sample(t + h), params).rotation
    r0 = flat_to_attitude(traj.sample(t - h), params).rotation
    W = np.einsum("nji,njk->nik", att.rotation, (r1 - r0) / (2 * h))
    w = np.stack([W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]], axis=-1)
    np.testing.assert_allclose(w, att.body_rates, atol=1e-6)
    w1 = flat_to_attitude(traj.sample(t + h), params).body_rates
    w0 = flat_to_attitude(traj.sample(t - h), params).body_rates
    np.testing.assert_allclose((w1 - w0) / (2 * h), att.angular_acceleration, atol=1e-5)
    rest = flat_to_attitude(traj.sample([0.0]), params)
    assert rest.thrust[0] == pytest.approx(params.mass * params.gravity)
    np.testing.assert_allclose(np.linalg.norm(att.quaternion, axis=1), 1.0)


def test_sampled_states_at_rate():
    traj = TrajectoryBuilder().build(np.array([[0, 0, 1.5], [1.0, 1.0, 1.5]]), 0.0)
    states = traj.to_sampled_states(20.0)
    assert states.t[0] == 0 and states.t[-1] == pytest.approx(traj.duration)
    assert np.diff(states.t).max() <= 1 / 20 + 1e-9
    np.testing.assert_allclose(states.position[-1], [1.0, 1.0, 1.5], atol=1e-8)
    assert N_COEF == 8


def test_short_paths_are_stretched_so_the_turn_fits_instead_of_slowing_everything():
    from ap_planner.planner import TrajectoryBuilder

    cfg = PlannerConfig(timing=TimingConfig(yaw_rate=1.0, yaw_acceleration=1.0))
    builder = TrajectoryBuilder(cfg.timing, cfg.yaw)
    short = builder.build(np.array([[0.0, 0.0, 1.5], [0.2, 0.0, 1.5]]), 0.0)
    # Path >= 1.5 * 2 pi / 1 rad/s, goal spin ~ 2 pi at 1 rad/s: well under a minute in all.
    assert 9.0 <= short.path_duration <= 20.0
    assert short.duration < 40.0
    st = short.sample(np.linspace(0.0, short.duration, 2000))
    assert np.abs(st.yaw_rate).max() <= 1.0 + 1e-4


def test_a_long_straight_path_is_split_so_its_yaw_does_not_swing():
    from ap_planner.planner import split_long_segments

    timing = TimingConfig(yaw_rate=1.5, yaw_acceleration=2.0)
    wp = np.array([[0.0, 0.0, 1.5], [10.0, 0.0, 1.5]])
    # The trapezoid alone takes 20.5 s at 0.5 m/s; one segment's yaw polynomial peaked at
    # 7 rad/s and the limits stretched the path to over ten minutes.
    one = TrajectoryBuilder(replace(timing, max_segment_length=0.0)).build(wp, 0.0)
    split = TrajectoryBuilder(timing).build(wp, 0.0)
    assert one.path_duration > 200.0
    assert 20.5 <= split.path_duration <= 2 * 20.5
    assert check_feasibility(split, timing).feasible
    pieces = split_long_segments(wp, 1.0)
    assert len(pieces) == 11
    np.testing.assert_allclose(np.diff(pieces[:, 0]), 1.0)
    np.testing.assert_array_equal(pieces[[0, -1]], wp)
    # Waypoints are kept and short segments are left alone.
    bent = np.array([[0.0, 0.0, 1.5], [0.5, 0.0, 1.5], [0.5, 2.5, 1.5]])
    out = split_long_segments(bent, 1.0)
    assert len(out) == 5 and any(np.allclose(p, bent[1]) for p in out)
    assert split_long_segments(bent, 0.0) is bent
    with pytest.raises(PlannerError, match="max_segment_length"):
        TimingConfig(max_segment_length=-1.0)


@pytest.mark.parametrize("length", [0.0, 1.0, 4.0, 10.0])
def test_spin_views_see_all_around_the_goal(length):
    from ap_planner.config import SamplingConfig
    from ap_planner.planner import sample_views

    builder = TrajectoryBuilder(TimingConfig(yaw_rate=1.5, yaw_acceleration=2.0))
    wp = np.array([[0.0, 0.0, 1.5], [length, 0.0, 1.5]])[: 1 if length == 0 else 2]
    traj = builder.build(wp, 0.3)
    t, views = sample_views(traj, 8, 4)
    assert np.all(np.diff(t) > 0) and t[-1] == pytest.approx(traj.duration)
    heading = np.unwrap(traj.sample(t).yaw)
    goal = np.abs(views[:, 0, 3] - length) < 1e-6
    if length == 0:
        # A spin in place: all 8 views in it, 45 degrees apart.
        np.testing.assert_allclose(np.diff(heading), np.pi / 4, atol=0.02)
    else:
        # 4 views along the path, at the midpoints of 4 equal steps of its time, then 4 at
        # the goal, a quarter turn apart: with a 90 degree camera they see all around.
        assert goal.sum() == 4 and goal[-4:].all()
        assert np.all(t[:4] < traj.path_duration)
        np.testing.assert_allclose(t[:4], traj.path_duration * (np.arange(4) + 0.5) / 4)
        np.testing.assert_allclose(np.diff(heading[-4:]), np.pi / 2, atol=0.02)
        assert heading[-1] - heading[3] > 2 * np.pi - 0.02
    # 0 keeps the paper's equal time steps over the whole trajectory.
    t0, _ = sample_views(traj, 8, 0)
    np.testing.assert_allclose(t0, np.arange(1, 9) / 8 * traj.duration)
    with pytest.raises(PlannerError, match="spin_views"):
        SamplingConfig(n_views=8, spin_views=9)
