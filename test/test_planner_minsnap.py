import math
import subprocess
import sys

import numpy as np
import pytest
import scipy.linalg

from ap_planner.config import MinSnapConfig, QuadrotorParams, TimingConfig
from ap_planner.errors import PlannerError
from ap_planner.flatness import check_feasibility, flat_to_attitude
from ap_planner.minsnap import (
    END_DERIVATIVES,
    N_COEF,
    build_qp,
    derivative_row,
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
    x_osqp = np.concatenate(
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
    assert cost(x_osqp) <= cost(x_kkt) * (1 + 1e-7) + 1e-12
    np.testing.assert_allclose(x_osqp, x_kkt, atol=1e-5 * max(1.0, np.abs(x_kkt).max()))
    # Any other feasible polynomial of the same degree costs more.
    null = scipy.linalg.null_space(A)
    rng = np.random.default_rng(0)
    for _ in range(20):
        other = x_osqp + null @ rng.normal(scale=0.1, size=null.shape[1])
        np.testing.assert_allclose(A @ other, qp.b, atol=1e-8)
        assert cost(other) > cost(x_osqp)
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
    # An impossible accuracy demand is reported, never a None.
    with pytest.raises(PlannerError, match="not accurate"):
        solve_min_snap(
            wp,
            [1.0, 1.0],
            [0, 1, 2],
            [1.0, 1.0],
            MinSnapConfig(eps=(1e-3,), max_iter=1, polish=False, constraint_tol=1e-15),
        )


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
    from ap_planner.config import PlannerConfig
    from ap_planner.planner import TrajectoryBuilder

    cfg = PlannerConfig(yaw_rate=1.0, yaw_acceleration=1.0)
    builder = TrajectoryBuilder(cfg.timing(), cfg.yaw())
    short = builder.build(np.array([[0.0, 0.0, 1.5], [0.2, 0.0, 1.5]]), 0.0)
    # Path >= 1.5 * 2 pi / 1 rad/s, goal spin ~ 2 pi at 1 rad/s: well under a minute in all.
    assert 9.0 <= short.path_duration <= 20.0
    assert short.duration < 40.0
    st = short.sample(np.linspace(0.0, short.duration, 2000))
    assert np.abs(st.yaw_rate).max() <= 1.0 + 1e-4
