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
