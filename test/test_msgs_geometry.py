import math

import numpy as np
import pytest
from geometry_msgs.msg import Pose, PoseArray
from hypothesis import given, settings
from hypothesis import strategies as st
from nav_msgs.msg import Odometry

from ap_msgs_py import (
    BodyState,
    MsgError,
    matrices_to_pose_array,
    matrix_to_pose,
    matrix_to_pose_stamped,
    matrix_to_quaternion,
    odometry_to_state,
    pose_array_to_matrices,
    pose_stamped_to_matrix,
    pose_to_matrix,
    quaternion_to_matrix,
    quaternion_to_yaw,
    stamp_to_ns,
    state_to_odometry,
    yaw_to_quaternion,
)


def random_transforms(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4))
    ts = np.tile(np.eye(4), (n, 1, 1))
    for i in range(n):
        ts[i, :3, :3] = quaternion_to_matrix(q[i])
    ts[:, :3, 3] = rng.uniform(-10, 10, size=(n, 3))
    return ts


def test_quaternion_matrix_known_values():
    # 90 degrees about z maps x to y.
    r = quaternion_to_matrix([0, 0, math.sin(math.pi / 4), math.cos(math.pi / 4)])
    np.testing.assert_allclose(r @ [1, 0, 0], [0, 1, 0], atol=1e-15)
    # 180 degrees about x (w = 0): the Shepperd branch for x.
    q = matrix_to_quaternion(np.diag([1.0, -1.0, -1.0]))
    np.testing.assert_allclose(np.abs(q), [1, 0, 0, 0], atol=1e-15)
    # Unnormalised input is normalised.
    np.testing.assert_allclose(quaternion_to_matrix([0, 0, 0, 5]), np.eye(3))


def test_yaw_helpers():
    for yaw in (-3.0, -0.5, 0.0, 1.0, 3.1):
        q = yaw_to_quaternion(yaw)
        assert q[3] >= 0
        assert quaternion_to_yaw(q) == pytest.approx(yaw, abs=1e-12)
    qs = yaw_to_quaternion(np.array([0.1, 0.2]))
    assert qs.shape == (2, 4)
    np.testing.assert_allclose(quaternion_to_yaw(qs), [0.1, 0.2], atol=1e-15)


@settings(max_examples=60, deadline=None)
@given(
    q=st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(
        lambda v: np.linalg.norm(v) > 1e-3
    ),
    p=st.lists(st.floats(-1e3, 1e3), min_size=3, max_size=3),
)
def test_pose_round_trip_property(q, p):
    t = np.eye(4)
    t[:3, :3] = quaternion_to_matrix(q)
    t[:3, 3] = p
    pose = matrix_to_pose(t)
    back = pose_to_matrix(pose)
    np.testing.assert_allclose(back, t, atol=1e-12)
    # Message -> matrix -> message keeps the (canonical, w >= 0) quaternion.
    again = matrix_to_pose(back)
    qa = [pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w]
    qb = [again.orientation.x, again.orientation.y, again.orientation.z, again.orientation.w]
    np.testing.assert_allclose(qa, qb, atol=1e-12)
    assert (again.position.x, again.position.y, again.position.z) == tuple(p)


def test_pose_stamped_and_array_round_trip():
    ts = random_transforms(6)
    msg = matrix_to_pose_stamped(ts[0], 42, "map")
    assert msg.header.frame_id == "map" and stamp_to_ns(msg.header.stamp) == 42
    np.testing.assert_allclose(pose_stamped_to_matrix(msg), ts[0], atol=1e-12)
    arr = matrices_to_pose_array(ts, 7_000_000_001, "map")
    assert len(arr.poses) == 6 and stamp_to_ns(arr.header.stamp) == 7_000_000_001
    np.testing.assert_allclose(pose_array_to_matrices(arr), ts, atol=1e-12)
    assert pose_array_to_matrices(PoseArray()).shape == (0, 4, 4)
    assert len(matrices_to_pose_array(np.zeros((0, 4, 4)), None, "map").poses) == 0


def test_odometry_round_trip_and_frames():
    rng = np.random.default_rng(3)
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    state = BodyState(
        position=np.array([1.0, -2.0, 1.5]),
        quaternion=q,
        linear_velocity=np.array([0.3, 0.1, -0.2]),
        angular_velocity=np.array([0.0, 0.1, 0.7]),
    )
    msg = state_to_odometry(state, 5, "map", "base_link")
    assert msg.child_frame_id == "base_link" and msg.header.frame_id == "map"
    # nav_msgs: the twist is in the child frame.
    r = quaternion_to_matrix(q)
    lin = msg.twist.twist.linear
    np.testing.assert_allclose([lin.x, lin.y, lin.z], r.T @ state.linear_velocity, atol=1e-12)
    back = odometry_to_state(msg)
    for a, b in zip(back, state, strict=True):
        np.testing.assert_allclose(a, b, atol=1e-12)
    assert odometry_to_state(state_to_odometry(back, 5)).position.tolist() == [1.0, -2.0, 1.5]


def _err(fn, *args) -> str:
    with pytest.raises(MsgError) as info:
        fn(*args)
    return str(info.value)


def test_nan_and_zero_quaternion():
    pose = Pose()
    pose.orientation.w = 0.0
    text = _err(pose_to_matrix, pose)
    assert "Pose orientation" in text and "non-zero" in text and "[0.0, 0.0, 0.0, 0.0]" in text
    pose.orientation.w = float("nan")
    assert "finite" in _err(pose_to_matrix, pose) and "nan" in _err(pose_to_matrix, pose)
    arr = PoseArray(poses=[Pose(), Pose()])
    arr.poses[1].orientation.w = 0.0
    assert "PoseArray.poses orientation[1]" in _err(pose_array_to_matrices, arr)
    odo = Odometry()
    odo.pose.pose.orientation.w = 0.0
    assert "Odometry.pose.pose" in _err(odometry_to_state, odo)
    assert "quaternion" in _err(quaternion_to_matrix, [0, 0, 0, 0])


def test_nan_position():
    pose = Pose()
    pose.position.y = float("nan")
    assert "Pose.position" in _err(pose_to_matrix, pose)


def test_non_orthonormal_and_reflection():
    t = np.eye(4)
    t[0, 0] = 1.01
    text = _err(matrix_to_pose, t)
    assert "orthonormal" in text and "pose matrix rotation" in text and "0.02" in text
    t = np.diag([1.0, 1.0, -1.0, 1.0])
    assert "det" in _err(matrix_to_pose, t)
    ts = random_transforms(3)
    ts[2, :3, :3] *= 2
    assert "pose matrices rotation[2]" in _err(matrices_to_pose_array, ts, 0, "map")


def test_wrong_shapes_and_last_row():
    assert "(4, 4)" in _err(matrix_to_pose, np.eye(3))
    assert "(N, 4, 4)" in _err(matrices_to_pose_array, np.eye(4), 0, "map")
    t = np.eye(4)
    t[3, 0] = 1.0
    assert "last row" in _err(matrix_to_pose, t)
    t = np.eye(4)
    t[0, 3] = np.inf
    assert "translation" in _err(matrix_to_pose, t)
    assert "(3, 3) or (4, 4)" in _err(matrix_to_quaternion, np.eye(2))
    bad = BodyState(np.zeros(2), np.array([0, 0, 0, 1.0]), np.zeros(3), np.zeros(3))
    assert "BodyState.position" in _err(state_to_odometry, bad, 0)
