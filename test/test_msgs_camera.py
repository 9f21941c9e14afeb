import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ap_msgs_py import CameraModel, MsgError, camera_info_to_model, model_to_camera_info


def test_from_hfov():
    m = CameraModel.from_hfov(640, 480, math.pi / 2)
    np.testing.assert_allclose(m.K, [[320, 0, 320], [0, 320, 240], [0, 0, 1]])
    assert m.hfov == pytest.approx(math.pi / 2)
    assert m.vfov == pytest.approx(2 * math.atan(240 / 320))


def test_round_trip_and_fields():
    m = CameraModel(32, 24, np.array([[30.0, 0.0, 16.5], [0.0, 31.0, 12.0], [0.0, 0.0, 1.0]]))
    msg = model_to_camera_info(m, 10, "camera_optical")
    assert msg.distortion_model == "plumb_bob" and list(msg.d) == [0.0] * 5
    np.testing.assert_array_equal(np.reshape(msg.r, (3, 3)), np.eye(3))
    p = np.reshape(msg.p, (3, 4))
    np.testing.assert_array_equal(p[:, :3], m.K)
    np.testing.assert_array_equal(p[:, 3], 0)
    back = camera_info_to_model(msg)
    assert (back.width, back.height) == (32, 24)
    np.testing.assert_array_equal(back.K, m.K)
    assert msg.header.frame_id == "camera_optical"


@settings(max_examples=30, deadline=None)
@given(
    w=st.integers(1, 4000),
    h=st.integers(1, 4000),
    fov=st.floats(0.05, 3.0),
)
def test_round_trip_property(w, h, fov):
    m = CameraModel.from_hfov(w, h, fov)
    back = camera_info_to_model(model_to_camera_info(m))
    assert (back.width, back.height) == (w, h)
    np.testing.assert_array_equal(back.K, m.K)


def _err(fn, *args, **kw) -> str:
    with pytest.raises(MsgError) as info:
        fn(*args, **kw)
    return str(info.value)


def test_bad_inputs():
    msg = model_to_camera_info(CameraModel.from_hfov(32, 24, 1.0))
    msg.d = [0.1, 0.0, 0.0, 0.0, 0.0]
    text = _err(camera_info_to_model, msg)
    assert "CameraInfo.d" in text and "0.1" in text
    msg = model_to_camera_info(CameraModel.from_hfov(32, 24, 1.0))
    msg.k[0] = 0.0
    assert "CameraInfo.k" in _err(camera_info_to_model, msg)
    msg = model_to_camera_info(CameraModel.from_hfov(32, 24, 1.0))
    msg.width = 0
    assert "CameraInfo.width" in _err(camera_info_to_model, msg)
    assert "hfov_rad" in _err(CameraModel.from_hfov, 32, 24, 4.0)
    assert "(3, 3)" in _err(model_to_camera_info, CameraModel(32, 24, np.eye(2)))
    k = np.eye(3)
    k[2, 2] = 2.0
    assert "[0, 0, 1]" in _err(model_to_camera_info, CameraModel(32, 24, k))


# ---------------------------------------------------------------- optical frame, rays
# The reference formulas below are the copies that ap_sim, ap_planner and ap_mapper carried
# before ap_msgs_py.camera owned the convention; the shared functions must reproduce them.
from ap_msgs_py.camera import (  # noqa: E402
    R_BODY_OPTICAL,
    back_project,
    look_pose,
    optical_poses,
    pixel_rays,
    scale_intrinsics,
    yaw_optical_pose,
    yaw_optical_poses,
)
from ap_msgs_py.frames import R_LINK_OPTICAL  # noqa: E402

_R_BODY_CAM = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
_YAWS = np.random.default_rng(0).uniform(-7.0, 7.0, 200)
_K = np.array([[30.5, 0.0, 16.25], [0.0, 29.0, 11.5], [0.0, 0.0, 1.0]])


def _old_yaw_camera_pose(position, yaw):  # ap_sim/ground_truth.py
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.eye(4)
    T[:3, :3] = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ _R_BODY_CAM
    T[:3, 3] = np.asarray(position, dtype=np.float64)
    return T


def _old_planner_camera_poses(position, yaw):  # ap_planner/planner.py
    p = np.asarray(position, dtype=np.float64).reshape(-1, 3)
    y = np.asarray(yaw, dtype=np.float64).reshape(-1)
    c, s = np.cos(y), np.sin(y)
    T = np.zeros((len(y), 4, 4))
    T[:, :3, 0] = np.stack([s, -c, np.zeros_like(y)], axis=-1)
    T[:, 2, 1] = -1.0
    T[:, :3, 2] = np.stack([c, s, np.zeros_like(y)], axis=-1)
    T[:, :3, 3] = p
    T[:, 3, 3] = 1.0
    return T


def _old_look_pose(position, yaw, pitch=0.0):  # ap_mapper/synthetic.py
    cy, sy, cp, sp = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
    fwd = np.array([cy * cp, sy * cp, sp])
    right = np.array([sy, -cy, 0.0])
    down = np.cross(fwd, right)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = right, down, fwd, position
    return T


def test_body_optical_rotation_is_the_tf_edge():
    np.testing.assert_array_equal(R_BODY_OPTICAL, _R_BODY_CAM)
    assert R_BODY_OPTICAL is R_LINK_OPTICAL


def test_yaw_poses_reproduce_the_old_copies_bit_for_bit():
    p = np.random.default_rng(1).normal(size=(len(_YAWS), 3))
    new = yaw_optical_poses(p, _YAWS)
    for k, y in enumerate(_YAWS):
        single = yaw_optical_pose(p[k], float(y))
        # ap_sim's copy (a matmul with R_BODY_CAM): identical bytes, signed zeros included.
        assert single.tobytes() == _old_yaw_camera_pose(p[k], float(y)).tobytes()
        assert new[k].tobytes() == single.tobytes()
    # ap_planner's copy wrote the entries directly: equal values (its zeros were all +0.0,
    # the matmul's are -0.0 in some quadrants; -0.0 == 0.0).
    np.testing.assert_array_equal(new, _old_planner_camera_poses(p, _YAWS))


def test_yaw_pose_axes():
    T = yaw_optical_pose([1.0, 2.0, 3.0], math.pi / 2)
    np.testing.assert_allclose(T[:3, 2], [0, 1, 0], atol=1e-15)  # z forward along +y
    np.testing.assert_allclose(T[:3, 0], [1, 0, 0], atol=1e-15)  # x right
    np.testing.assert_array_equal(T[:3, 1], [0, 0, -1])  # y down, exactly
    np.testing.assert_array_equal(T[:3, 3], [1, 2, 3])


def test_optical_poses_of_a_tilted_body():
    rng = np.random.default_rng(2)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    R = q * np.sign(np.linalg.det(q))
    T = optical_poses(np.zeros((1, 3)), R[None])[0]
    assert T[:3, :3].tobytes() == (R @ _R_BODY_CAM).tobytes()


@pytest.mark.parametrize("pitch", [0.0, 0.3, -0.7])
def test_look_pose_keeps_the_synthetic_formula(pitch):
    for y in _YAWS[:20]:
        new = look_pose([0.5, -1.0, 1.2], float(y), pitch)
        assert new.tobytes() == _old_look_pose([0.5, -1.0, 1.2], float(y), pitch).tobytes()
        if pitch == 0.0:  # the level case is the yaw convention, to rounding
            np.testing.assert_allclose(new, yaw_optical_pose([0.5, -1.0, 1.2], float(y)),
                                       rtol=0, atol=1e-15)


def test_pixel_rays_reproduce_the_old_copies():
    w, h = 32, 23
    rays = pixel_rays(_K, w, h)
    assert rays.shape == (h, w, 3) and rays.dtype == np.float64
    # ap_planner/baselines.py
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    old = np.stack([(u - _K[0, 2]) / _K[0, 0], (v - _K[1, 2]) / _K[1, 1], np.ones_like(u)], -1)
    assert rays.tobytes() == old.tobytes()
    # ap_mapper/synthetic.py
    vv, uu = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
    old = np.stack([(uu + 0.5 - _K[0, 2]) / _K[0, 0], (vv + 0.5 - _K[1, 2]) / _K[1, 1],
                    np.ones_like(uu, dtype=np.float64)], axis=-1)
    assert rays.tobytes() == old.tobytes()
    # pixel (u, v) looks through the centre of the pixel
    np.testing.assert_allclose(rays[5, 7], [(7.5 - 16.25) / 30.5, (5.5 - 11.5) / 29.0, 1.0])


def test_back_project_reproduces_the_object_map_formula():
    rng = np.random.default_rng(3)
    h, w, s = 12, 16, 2
    depth = rng.uniform(0.2, 5.0, (h, w))
    T = yaw_optical_pose([0.3, 0.1, 1.5], 0.8)
    vs, us = np.mgrid[0:h:s, 0:w:s]
    d = depth[::s, ::s]
    valid = d < 4.0
    dv = d[valid]
    x = (us[valid] + 0.5 - _K[0, 2]) / _K[0, 0] * dv
    y = (vs[valid] + 0.5 - _K[1, 2]) / _K[1, 1] * dv
    old = np.stack([x, y, dv], axis=1) @ T[:3, :3].T + T[:3, 3]
    new = back_project(dv, pixel_rays(_K, w, h)[::s, ::s][valid], T)
    assert new.tobytes() == old.tobytes()
    # the point's optical-frame z is the depth
    p_cam = (new - T[:3, 3]) @ T[:3, :3]
    np.testing.assert_allclose(p_cam[:, 2], dv, rtol=1e-12)


def test_scale_intrinsics_keeps_the_field_of_view():
    m = CameraModel.from_hfov(640, 480, math.pi / 2)
    K = scale_intrinsics(m, 64, 48)
    np.testing.assert_allclose(K, [[32, 0, 32], [0, 32, 24], [0, 0, 1]])
    assert CameraModel(64, 48, K).hfov == pytest.approx(m.hfov)
    assert m.K.flags.writeable is False  # the model is not modified


def test_torch_pixel_rays_agree_with_numpy():
    torch = pytest.importorskip("torch")
    from ap_mapper.rendering import camera_rays

    w, h = 9, 7
    T = yaw_optical_pose([0.0, 0.0, 1.0], 0.4)
    rays = camera_rays(w, h, _K, T)
    d = pixel_rays(_K, w, h).reshape(-1, 3)
    norm = np.linalg.norm(d, axis=1)
    np.testing.assert_allclose(rays.directions.numpy(), (d / norm[:, None]) @ T[:3, :3].T,
                               atol=1e-6)
    np.testing.assert_allclose(rays.z_scale.numpy(), 1.0 / norm, rtol=1e-6)
    assert isinstance(rays.directions, torch.Tensor)
