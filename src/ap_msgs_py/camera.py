"""The camera conventions: CameraInfo <-> CameraModel, the optical frame, pixel rays.

The one place the project's camera geometry is written down; ap_sim, ap_mapper and ap_planner
all call it (docs/INTERFACES.md):

- **Optical frame** (REP 103): z forward, x right, y down. A camera looking along heading
  ``yaw`` (radians about world z, 0 = +x) has the rotation ``Rz(yaw) @ R_BODY_OPTICAL``:
  z forward = (cos yaw, sin yaw, 0), x right = (sin yaw, -cos yaw, 0), y down = (0, 0, -1).
  ``R_BODY_OPTICAL`` is :data:`ap_msgs_py.frames.R_LINK_OPTICAL` (the TF edge
  ``camera_link -> camera_optical_frame``).
- **Pixel rays**: pixel (u, v) (column, row) looks along ``((u + 0.5 - cx) / fx,
  (v + 0.5 - cy) / fy, 1)`` in the optical frame, so depth along the optical axis times the
  ray is the camera-frame point (:func:`back_project`).
- **Intrinsics scaling**: the same camera at another resolution keeps its field of view
  (:func:`scale_intrinsics`).

Messages written here use the ``plumb_bob`` model with zero distortion, ``R = I`` and
``P = [K | 0]``. ``ap_mapper.rendering.pixel_rays`` is the torch twin of :func:`pixel_rays`
(float32 tensors on the training device); test/test_msgs_camera.py checks that they agree.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import numpy.typing as npt
from sensor_msgs.msg import CameraInfo

from ap_msgs_py.errors import fail
from ap_msgs_py.frames import R_LINK_OPTICAL
from ap_msgs_py.stamps import StampLike, make_header

DISTORTION_MODEL = "plumb_bob"
"""Distortion model written into CameraInfo."""

R_BODY_OPTICAL = R_LINK_OPTICAL
"""(3, 3) rotation optical frame (z fwd, x right, y down) -> body / camera_link frame (x
forward, y left, z up): the optical axis looks along body x. The same matrix as
:data:`ap_msgs_py.frames.R_LINK_OPTICAL`."""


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


def yaw_rotations(yaw: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """(N, 3, 3) rotations about world z by ``yaw`` (N,) radians (body -> world, level)."""
    psi = np.asarray(yaw, dtype=np.float64).reshape(-1)
    c, s = np.cos(psi), np.sin(psi)
    z, o = np.zeros_like(psi), np.ones_like(psi)
    return np.stack(
        [np.stack([c, -s, z], 1), np.stack([s, c, z], 1), np.stack([z, z, o], 1)], axis=1
    )


def optical_poses(
    position: npt.ArrayLike, R_body: npt.ArrayLike
) -> npt.NDArray[np.float64]:
    """(N, 4, 4) T_world_cam of optical frames whose camera_link has attitude ``R_body``.

    Args:
        position: (N, 3) optical centres, metres.
        R_body: (N, 3, 3) rotations camera_link (x along the optical axis, z up) -> world.

    Returns:
        (N, 4, 4) float64 poses, rotation ``R_body @ R_BODY_OPTICAL``.
    """
    p = np.asarray(position, dtype=np.float64).reshape(-1, 3)
    R = np.asarray(R_body, dtype=np.float64).reshape(-1, 3, 3)
    T = np.tile(np.eye(4), (len(p), 1, 1))
    T[:, :3, :3] = R @ R_BODY_OPTICAL
    T[:, :3, 3] = p
    return T


def yaw_optical_poses(position: npt.ArrayLike, yaw: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """(N, 4, 4) T_world_cam of level cameras at ``position`` (N, 3) m looking along ``yaw``.

    Optical frame: z forward = (cos yaw, sin yaw, 0), x right = (sin yaw, -cos yaw, 0),
    y down = (0, 0, -1) (exactly: the rotation is ``Rz(yaw) @ R_BODY_OPTICAL``).
    """
    return optical_poses(position, yaw_rotations(yaw))


def yaw_optical_pose(position: npt.ArrayLike, yaw: float) -> npt.NDArray[np.float64]:
    """(4, 4) T_world_cam of a level camera at ``position`` (3,) m looking along ``yaw`` rad."""
    return yaw_optical_poses(position, yaw)[0]


def look_pose(
    position: npt.ArrayLike, yaw: float, pitch: float = 0.0
) -> npt.NDArray[np.float64]:
    """(4, 4) T_world_cam looking along ``yaw`` (about z) tilted up by ``pitch``, radians.

    x right stays horizontal, z forward = (cos yaw cos pitch, sin yaw cos pitch, sin pitch)
    and y down = z x x (a cross product, so at pitch 0 it equals :func:`yaw_optical_pose` to
    rounding: ``-(c^2 + s^2)`` rather than exactly -1). Used by the synthetic test scenes.
    """
    cy, sy, cp, sp = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
    fwd = np.array([cy * cp, sy * cp, sp])
    right = np.array([sy, -cy, 0.0])
    down = np.cross(fwd, right)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = right, down, fwd, position
    return T


def pixel_rays(K: npt.ArrayLike, width: int, height: int) -> npt.NDArray[np.float64]:
    """(H, W, 3) float64 optical-frame rays ``((u + 0.5 - cx) / fx, (v + 0.5 - cy) / fy, 1)``.

    Not normalised: z = 1, so a depth along the optical axis times the ray is the point.

    Args:
        K: (3, 3) intrinsics, pixels.
        width: W, pixels.
        height: H, pixels.
    """
    k = np.asarray(K, dtype=np.float64)
    u = (np.arange(int(width)) + 0.5 - k[0, 2]) / k[0, 0]
    v = (np.arange(int(height)) + 0.5 - k[1, 2]) / k[1, 1]
    gu, gv = np.meshgrid(u, v)
    return np.stack([gu, gv, np.ones_like(gu)], axis=-1)


def back_project(
    depth: npt.ArrayLike, rays: npt.ArrayLike, T_world_cam: npt.ArrayLike
) -> npt.NDArray[np.float64]:
    """(N, 3) world points of depths along the optical axis.

    Args:
        depth: (N,) metres along the optical axis (z of the point in the optical frame).
        rays: (N, 3) optical-frame rays with z = 1 (rows of :func:`pixel_rays`).
        T_world_cam: (4, 4) optical-frame pose in the world.

    Returns:
        (N, 3) float64 points ``(depth * ray) @ R.T + t``, metres.
    """
    d = np.asarray(depth, dtype=np.float64).reshape(-1)
    T = np.asarray(T_world_cam, dtype=np.float64)
    p_cam = np.asarray(rays, dtype=np.float64).reshape(-1, 3) * d[:, None]
    return p_cam @ T[:3, :3].T + T[:3, 3]


def scale_intrinsics(
    model: CameraModel, width: int, height: int
) -> npt.NDArray[np.float64]:
    """(3, 3) intrinsics of ``model``'s camera at ``width`` x ``height`` (same field of view).

    fx and cx scale by ``width / model.width``, fy and cy by ``height / model.height``.
    """
    K = np.array(model.K, dtype=np.float64)
    sx, sy = width / model.width, height / model.height
    K[0, 0], K[0, 2], K[1, 1], K[1, 2] = K[0, 0] * sx, K[0, 2] * sx, K[1, 1] * sy, K[1, 2] * sy
    return K


__all__ = [
    "DISTORTION_MODEL",
    "R_BODY_OPTICAL",
    "CameraModel",
    "back_project",
    "camera_info_to_model",
    "check_model",
    "look_pose",
    "model_to_camera_info",
    "optical_poses",
    "pixel_rays",
    "scale_intrinsics",
    "yaw_optical_pose",
    "yaw_optical_poses",
    "yaw_rotations",
]
