"""sensor_msgs/CameraInfo <-> CameraModel (pinhole intrinsics: width, height, K).

Pixel (u, v) (column, row) has its ray through ``((u + 0.5 - cx) / fx, (v + 0.5 - cy) / fy,
1)`` in the optical frame (z forward, x right, y down). Messages written here use the
``plumb_bob`` model with zero distortion, ``R = I`` and ``P = [K | 0]``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import numpy.typing as npt
from sensor_msgs.msg import CameraInfo

from ap_msgs_py.errors import fail
from ap_msgs_py.stamps import StampLike, make_header

DISTORTION_MODEL = "plumb_bob"
"""Distortion model written into CameraInfo."""


class CameraModel(NamedTuple):
    """Pinhole intrinsics of an undistorted camera."""

    width: int
    """Image width, pixels (> 0)."""
    height: int
    """Image height, pixels (> 0)."""
    K: npt.NDArray[np.float64]
    """(3, 3) intrinsic matrix [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], pixels."""

    @classmethod
    def from_hfov(cls, width: int, height: int, hfov_rad: float) -> CameraModel:
        """Square pixels, principal point at the image centre, horizontal FOV ``hfov_rad``.

        Args:
            width: pixels (> 0).
            height: pixels (> 0).
            hfov_rad: horizontal field of view, radians in (0, pi).

        Raises:
            MsgError: non-positive size or a field of view outside (0, pi).
        """
        if not (isinstance(hfov_rad, int | float) and 0 < hfov_rad < math.pi):
            raise fail("hfov_rad", "radians in (0, pi)", hfov_rad)
        w, h = _size(width, "width"), _size(height, "height")
        f = 0.5 * w / math.tan(0.5 * hfov_rad)
        k = np.array([[f, 0.0, 0.5 * w], [0.0, f, 0.5 * h], [0.0, 0.0, 1.0]])
        return check_model(cls(w, h, k))

    @property
    def hfov(self) -> float:
        """Horizontal field of view, radians."""
        return 2.0 * math.atan(0.5 * self.width / float(self.K[0, 0]))

    @property
    def vfov(self) -> float:
        """Vertical field of view, radians."""
        return 2.0 * math.atan(0.5 * self.height / float(self.K[1, 1]))


def _size(v: object, field: str) -> int:
    if isinstance(v, bool) or not isinstance(v, int | np.integer) or int(v) <= 0:
        raise fail(field, "an int > 0 (pixels)", v)
    return int(v)


def check_model(model: CameraModel, prefix: str = "CameraModel") -> CameraModel:
    """Validate a CameraModel and return it with ``K`` as a read-only (3, 3) float64 copy.

    Args:
        model: the model to check.
        prefix: name of the checked object in error messages (``"CameraInfo"`` for a
            message).

    Raises:
        MsgError: non-positive size, K of the wrong shape, non-finite, with fx or fy <= 0 or
            a last row other than [0, 0, 1].
    """
    w, h = _size(model.width, f"{prefix}.width"), _size(model.height, f"{prefix}.height")
    kf = f"{prefix}.K" if prefix == "CameraModel" else f"{prefix}.k"
    k = np.array(model.K, dtype=np.float64)
    if k.shape != (3, 3):
        raise fail(kf, "shape (3, 3)", k.shape)
    if not np.isfinite(k).all():
        raise fail(kf, "finite values", k.tolist())
    if k[0, 0] <= 0 or k[1, 1] <= 0:
        raise fail(kf, "fx = K[0, 0] > 0 and fy = K[1, 1] > 0", k.tolist())
    if k[1, 0] != 0 or k[2, 0] != 0 or k[2, 1] != 0 or k[2, 2] != 1:
        raise fail(kf, "upper-triangular with K[2] = [0, 0, 1]", k.tolist())
    k.flags.writeable = False
    return CameraModel(w, h, k)


def camera_info_to_model(msg: CameraInfo) -> CameraModel:
    """Return the pinhole intrinsics of a CameraInfo.

    Raises:
        MsgError: invalid size or K, or non-zero distortion coefficients (rectify first;
            the cores assume an undistorted pinhole camera).
    """
    d = np.asarray(msg.d, dtype=np.float64)
    if d.size and np.any(d != 0):
        raise fail(
            "CameraInfo.d",
            "zero distortion (an undistorted pinhole camera; rectify the images first)",
            d.tolist(),
        )
    k = np.reshape(np.asarray(msg.k, dtype=np.float64), (3, 3))
    return check_model(CameraModel(int(msg.width), int(msg.height), k), prefix="CameraInfo")


def model_to_camera_info(
    model: CameraModel, stamp: StampLike = None, frame_id: str = ""
) -> CameraInfo:
    """Return a CameraInfo (plumb_bob, zero distortion, R = I, P = [K | 0]) for ``model``.

    Raises:
        MsgError: an invalid model (see :func:`check_model`).
    """
    m = check_model(model)
    p = np.zeros((3, 4))
    p[:, :3] = m.K
    return CameraInfo(
        header=make_header(stamp, frame_id),
        width=m.width,
        height=m.height,
        distortion_model=DISTORTION_MODEL,
        d=[0.0] * 5,
        k=m.K.reshape(-1).copy(),
        r=np.eye(3).reshape(-1),
        p=p.reshape(-1),
    )


__all__ = [
    "DISTORTION_MODEL",
    "CameraModel",
    "camera_info_to_model",
    "check_model",
    "model_to_camera_info",
]
