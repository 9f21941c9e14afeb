"""An analytic box room (walls + boxes) raycast in numpy: frames for tests and benchmarks."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from ap_mapper.keyframes import Frame
from ap_msgs_py.camera import look_pose, pixel_rays

_PALETTE = np.array(
    [[0, 0, 0], [200, 60, 60], [60, 200, 60], [60, 60, 200], [200, 200, 60], [200, 60, 200],
     [60, 200, 200], [230, 140, 40], [120, 80, 200], [240, 240, 240]],
    dtype=np.float64,
)


@dataclass(frozen=True)
class BoxRoom:
    """A closed room with axis-aligned boxes inside; surfaces checkered for texture."""

    room_min: tuple[float, float, float] = (-2.0, -2.0, 0.0)
    """Room inner lower corner, metres."""
    room_max: tuple[float, float, float] = (2.0, 2.0, 2.5)
    """Room inner upper corner, metres."""
    boxes: tuple[tuple[tuple[float, float, float], tuple[float, float, float]], ...] = (
        ((0.6, 0.4, 0.0), (1.4, 1.2, 0.9)),
        ((-1.5, -1.3, 0.0), (-0.8, -0.2, 1.6)),
    )
    """(lower, upper) corners of the boxes, metres."""
    checker: float = 0.5
    """Edge of the checker squares, metres."""

    @property
    def num_classes(self) -> int:
        """Class ids used: 0 none, 1-6 room faces, 7.. boxes."""
        return 7 + len(self.boxes)

    def render(
        self, width: int, height: int, K: npt.NDArray[np.float64], T_world_cam: np.ndarray
    ) -> Frame:
        """Raycast one frame (INTERFACES.md conventions: optical-axis depth, uint16 classes)."""
        d_cam = pixel_rays(K, width, height).reshape(-1, 3)
        d = d_cam @ np.asarray(T_world_cam)[:3, :3].T
        o = np.asarray(T_world_cam)[:3, 3]
        inv = 1.0 / np.where(np.abs(d) < 1e-12, 1e-12, d)
        lo, hi = np.array(self.room_min), np.array(self.room_max)
        ta, tb = (lo - o) * inv, (hi - o) * inv
        t_exit = np.maximum(ta, tb).min(axis=1)
        face_axis = np.argmin(np.maximum(ta, tb), axis=1)
        face_pos = np.take_along_axis(d, face_axis[:, None], 1)[:, 0] > 0
        t = t_exit
        cls = 1 + 2 * face_axis + face_pos.astype(np.int64)
        for b, (blo, bhi) in enumerate(self.boxes):
            ta, tb = (np.array(blo) - o) * inv, (np.array(bhi) - o) * inv
            t0 = np.minimum(ta, tb).max(axis=1)
            t1 = np.maximum(ta, tb).min(axis=1)
            hit = (t0 <= t1) & (t0 > 1e-6) & (t0 < t)
            t = np.where(hit, t0, t)
            cls = np.where(hit, 7 + b, cls)
        p = o + d * t[:, None]
        q = np.floor(p / self.checker).astype(np.int64)
        shade = np.where((q.sum(axis=1) % 2) == 0, 1.0, 0.6)
        rgb = np.clip(_PALETTE[cls % len(_PALETTE)] * shade[:, None], 0, 255).astype(np.uint8)
        return Frame(
            rgb.reshape(height, width, 3), t.reshape(height, width).astype(np.float32),
            cls.reshape(height, width).astype(np.uint16), np.asarray(K, np.float64),
            np.asarray(T_world_cam, np.float64),
        )


def intrinsics(width: int, height: int, hfov_deg: float = 90.0) -> npt.NDArray[np.float64]:
    """(3, 3) pinhole intrinsics with square pixels and the principal point at the centre."""
    f = 0.5 * width / np.tan(np.radians(hfov_deg) / 2)
    return np.array([[f, 0, width / 2], [0, f, height / 2], [0, 0, 1.0]])


def spin_poses(
    position: npt.ArrayLike, n: int, pitch: float = 0.0, offset: float = 0.0
) -> np.ndarray:
    """(n, 4, 4) poses turning a full circle in place."""
    return np.stack([
        look_pose(position, offset + 2 * np.pi * i / n, pitch) for i in range(n)
    ])


def two_rooms() -> BoxRoom:
    """Two rooms joined by a doorway: room A x in [-2, 1.9], room B x in [2.1, 6] (metres).

    The wall between them (x in [1.9, 2.1]) is two boxes with a 1 m wide, 2 m high doorway
    at y in [-0.5, 0.5] and a lintel above it; each room has two pieces of furniture.
    Bounds for a mapper: (-2.2, -2.2, -0.2) .. (6.2, 2.2, 2.7).
    """
    return BoxRoom(
        room_min=(-2.0, -2.0, 0.0),
        room_max=(6.0, 2.0, 2.5),
        boxes=(
            ((1.9, -2.0, 0.0), (2.1, -0.5, 2.5)),  # wall, right of the doorway
            ((1.9, 0.5, 0.0), (2.1, 2.0, 2.5)),  # wall, left of the doorway
            ((1.9, -0.5, 2.0), (2.1, 0.5, 2.5)),  # lintel
            ((-1.5, -1.3, 0.0), (-0.8, -0.2, 1.6)),  # room A furniture
            ((0.2, 0.8, 0.0), (1.0, 1.6, 0.9)),
            ((4.0, -1.2, 0.0), (5.0, -0.2, 1.0)),  # room B furniture
            ((3.4, 0.9, 0.0), (4.4, 1.8, 1.5)),
        ),
    )


__all__ = [
    "BoxRoom",
    "intrinsics",
    "look_pose",
    "spin_poses",
    "two_rooms",
]
