import numpy as np
import pytest
from builtin_interfaces.msg import Duration
from hypothesis import given, settings
from hypothesis import strategies as st
from nav_msgs.msg import Path

from ap_msgs_py import (
    JOINT_NAME,
    MsgError,
    SampledStates,
    matrices_to_path,
    path_to_matrices,
    quaternion_to_matrix,
    stamp_to_ns,
    states_to_trajectory,
    trajectory_id,
    trajectory_to_states,
)


def make_states(n: int = 8, seed: int = 0) -> SampledStates:
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.01, 0.5, size=n)) - 0.01
    yaw = np.cumsum(rng.uniform(-1.0, 1.0, size=n))  # continuous, leaves (-pi, pi]
    yaw -= 2 * np.pi * np.round(yaw[0] / (2 * np.pi))
    return SampledStates(
        t=t,
        position=rng.normal(size=(n, 3)),
        velocity=rng.normal(size=(n, 3)),
        acceleration=rng.normal(size=(n, 3)),
        yaw=yaw,
        yaw_rate=rng.normal(size=n),
    )


def assert_states_close(a: SampledStates, b: SampledStates) -> None:
    np.testing.assert_allclose(a.t, b.t, atol=1e-9)  # time_from_start is integer ns
    np.testing.assert_array_equal(a.position, b.position)
    np.testing.assert_array_equal(a.velocity, b.velocity)
    np.testing.assert_array_equal(a.acceleration, b.acceleration)
    np.testing.assert_array_equal(a.yaw_rate, b.yaw_rate)
    np.testing.assert_allclose(a.yaw, b.yaw, atol=1e-12)


def test_round_trip_and_layout():
    s = make_states()
    msg = states_to_trajectory(s, 12_000_000_345, "map")
    assert msg.joint_names == [JOINT_NAME] and msg.header.frame_id == "map"
    assert trajectory_id(msg) == 12_000_000_345
    p = msg.points[3]
    assert len(p.transforms) == 1 and p.velocities[0].angular.z == s.yaw_rate[3]
    assert p.time_from_start.sec * 10**9 + p.time_from_start.nanosec == round(s.t[3] * 1e9)
    q = p.transforms[0].rotation
    r = quaternion_to_matrix([q.x, q.y, q.z, q.w])
    np.testing.assert_allclose(r[:2, 0], [np.cos(s.yaw[3]), np.sin(s.yaw[3])], atol=1e-12)
    back = trajectory_to_states(msg)
    assert_states_close(s, back)
    # Message -> states -> message is exact (times are integer ns both ways).
    again = states_to_trajectory(back, msg.header.stamp, "map")
    assert [(p.time_from_start.sec, p.time_from_start.nanosec) for p in again.points] == [
        (p.time_from_start.sec, p.time_from_start.nanosec) for p in msg.points
    ]


def test_yaw_unwrapped_across_pi():
    n = 5
    yaw = np.linspace(2.8, 3.6, n)  # crosses +pi
    s = SampledStates(np.arange(n) * 0.1, np.zeros((n, 3)), np.zeros((n, 3)),
                      np.zeros((n, 3)), yaw, np.zeros(n))  # fmt: skip
    back = trajectory_to_states(states_to_trajectory(s, 1))
    np.testing.assert_allclose(back.yaw, yaw, atol=1e-12)


def test_missing_velocities_read_as_zero():
    msg = states_to_trajectory(make_states(3), 1)
    for p in msg.points:
        p.velocities = []
        p.accelerations = []
    back = trajectory_to_states(msg)
    assert not back.velocity.any() and not back.acceleration.any() and not back.yaw_rate.any()


def test_states_are_read_only():
    s = make_states(3)
    with pytest.raises(ValueError):
        s.position[0, 0] = 1.0
    assert len(s) == 3 and s.duration == s.t[-1] and s.quaternion.shape == (3, 4)


@settings(max_examples=30, deadline=None)
@given(n=st.integers(1, 12), seed=st.integers(0, 10_000))
def test_round_trip_property(n, seed):
    s = make_states(n, seed)
    assert_states_close(s, trajectory_to_states(states_to_trajectory(s, seed)))


def test_path_round_trip():
    rng = np.random.default_rng(1)
    ts = np.tile(np.eye(4), (4, 1, 1))
    for i in range(4):
        ts[i, :3, :3] = quaternion_to_matrix(rng.normal(size=4))
    ts[:, :3, 3] = rng.normal(size=(4, 3))
    msg = matrices_to_path(ts, 99, "map")
    assert stamp_to_ns(msg.header.stamp) == 99 and len(msg.poses) == 4
    assert all(p.header.frame_id == "map" for p in msg.poses)
    np.testing.assert_allclose(path_to_matrices(msg), ts, atol=1e-12)
    assert path_to_matrices(Path()).shape == (0, 4, 4)


def _err(fn, *args, **kw) -> str:
    with pytest.raises(MsgError) as info:
        fn(*args, **kw)
    return str(info.value)


def test_mismatched_lengths():
    s = make_states(4)
    text = _err(SampledStates, s.t, s.position[:3], s.velocity, s.acceleration, s.yaw,
                s.yaw_rate)  # fmt: skip
    assert "SampledStates.position" in text and "(4, 3)" in text and "(3, 3)" in text
    text = _err(SampledStates, s.t, s.position, s.velocity, s.acceleration, s.yaw[:2],
                s.yaw_rate)  # fmt: skip
    assert "SampledStates.yaw" in text and "(4,)" in text and "(2,)" in text


def test_non_monotonic_t():
    s = make_states(4)
    t = s.t.copy()
    t[2] = t[1]
    text = _err(SampledStates, t, s.position, s.velocity, s.acceleration, s.yaw, s.yaw_rate)
    assert "SampledStates.t[2]" in text and "strictly increasing" in text
    msg = states_to_trajectory(s, 1)
    msg.points[3].time_from_start = Duration(sec=0, nanosec=0)
    text = _err(trajectory_to_states, msg)
    assert "points[3].time_from_start" in text and "strictly increasing" in text
    t = s.t.copy()
    t[0] = -0.1
    assert ">= 0" in _err(SampledStates, t, s.position, s.velocity, s.acceleration, s.yaw,
                          s.yaw_rate)  # fmt: skip


def test_nan_values_and_quaternions():
    s = make_states(3)
    v = s.velocity.copy()
    v[1, 2] = np.nan
    assert "SampledStates.velocity[1]" in _err(
        SampledStates, s.t, s.position, v, s.acceleration, s.yaw, s.yaw_rate
    )
    msg = states_to_trajectory(s, 1)
    msg.points[1].transforms[0].rotation.w = 0.0
    msg.points[1].transforms[0].rotation.z = 0.0
    assert "non-zero quaternion" in _err(trajectory_to_states, msg)


def test_bad_message_structure():
    msg = states_to_trajectory(make_states(2), 1)
    msg.joint_names = ["a", "b"]
    assert "joint_names" in _err(trajectory_to_states, msg)
    msg = states_to_trajectory(make_states(2), 1)
    msg.points[0].transforms = []
    text = _err(trajectory_to_states, msg)
    assert "points[0].transforms" in text and "got 0" in text
    assert "SampledStates" in _err(states_to_trajectory, "nope", 1)
