"""A pinhole RGB-D + semantic camera that ray casts a scene with Embree.

One ray per pixel through ``((u + 0.5 - cx) / fx, (v + 0.5 - cy) / fy, 1)`` in the optical
frame (z forward, x right, y down; ``ap_msgs_py.camera.pixel_rays``). The ray direction
keeps z = 1 in the camera frame, so Embree's hit parameter is directly the depth along the
optical axis (REP 118). Colour is the scene's surface colour times Lambertian shading from a
fixed world-frame light plus ambient: view-independent, as a NeRF assumes, while the geometry
still shows. The image is split into row blocks traced and shaded on the raycaster's thread
pool (Embree releases the GIL, as do the numpy kernels of the shading).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from ap_msgs_py.camera import pixel_rays
from ap_sim.errors import SimError
from ap_sim.scene import Scene, apply_pattern

LIGHT_DIRECTION = np.array([0.35, 0.55, 0.76])
"""Unit vector towards the directional light, world frame (mostly from above)."""


class Frame(NamedTuple):
    """One rendered observation.

    Attributes:
        rgb: (H, W, 3) uint8 colour.
        depth: (H, W) float32 metres along the optical axis, +inf where nothing is hit.
        semantic: (H, W) uint16 class id, 0 where nothing (or an unlabelled face) is hit.
    """

    rgb: npt.NDArray[np.uint8]
    depth: npt.NDArray[np.float32]
    semantic: npt.NDArray[np.uint16]


def intrinsics_from_hfov(width: int, height: int, hfov_rad: float) -> npt.NDArray[np.float64]:
    """Pinhole intrinsics with square pixels and the principal point at the image centre.

    Args:
        width: image width, pixels.
        height: image height, pixels.
        hfov_rad: horizontal field of view, radians, in (0, pi).

    Returns:
        (3, 3) float64 K.
    """
    if not 0 < hfov_rad < np.pi:
        raise SimError(f"horizontal field of view must lie in (0, pi) rad; got {hfov_rad}")
    f = (width / 2.0) / np.tan(hfov_rad / 2.0)
    return np.array([[f, 0.0, width / 2.0], [0.0, f, height / 2.0], [0.0, 0.0, 1.0]])


class RaycastCamera:
    """Renders colour, depth and class images of a scene from camera poses.

    Args:
        scene: the scene to render.
        width: image width, pixels.
        height: image height, pixels.
        K: (3, 3) intrinsics.
        ambient: share of light that reaches every surface, in [0, 1].
        background: (3,) uint8 colour of pixels that hit nothing.
    """

    def __init__(
        self,
        scene: Scene,
        width: int,
        height: int,
        K: npt.ArrayLike,
        ambient: float = 0.45,
        background: tuple[int, int, int] = (0, 0, 0),
    ) -> None:
        if width < 1 or height < 1:
            raise SimError(f"camera size must be at least 1 x 1; got {width} x {height}")
        K = np.asarray(K, dtype=np.float64)
        if K.shape != (3, 3) or K[0, 0] <= 0 or K[1, 1] <= 0:
            raise SimError(f"camera K must be (3, 3) with fx, fy > 0; got {K.tolist()}")
        if not 0 <= ambient <= 1:
            raise SimError(f"camera ambient must lie in [0, 1]; got {ambient}")
        self.scene = scene
        self.width = int(width)
        self.height = int(height)
        self.K = K
        self.ambient = float(ambient)
        self.background = np.asarray(background, np.uint8)
        self._dirs_cam = (
            pixel_rays(K, self.width, self.height).reshape(-1, 3).astype(np.float32)
        )
        self._raycaster = scene.raycaster
        # Row blocks: one per thread, but at least 2048 rays each.
        n_blocks = max(1, min(self._raycaster.threads, (self.width * self.height) // 2048))
        self._rows = np.linspace(0, self.height, n_blocks + 1).astype(int)
        light = LIGHT_DIRECTION / np.linalg.norm(LIGHT_DIRECTION)
        lam = np.abs(scene.face_normals @ light.astype(np.float32))
        # Two-sided Lambert (thin surfaces are seen from both sides).
        self._face_shade = (self.ambient + (1.0 - self.ambient) * lam).astype(np.float32)
        self._shaded_face_color = scene.face_color * self._face_shade[:, None]

    @classmethod
    def from_hfov(
        cls, scene: Scene, width: int, height: int, hfov_deg: float = 90.0, **kwargs
    ) -> RaycastCamera:
        """Camera with the given horizontal field of view (degrees) and square pixels.

        Args:
            scene: the scene to render.
            width: image width, pixels.
            height: image height, pixels.
            hfov_deg: horizontal field of view, degrees.
            **kwargs: passed to the constructor (ambient, background).

        Returns:
            The camera.
        """
        return cls(scene, width, height, intrinsics_from_hfov(width, height,
                                                               np.deg2rad(hfov_deg)), **kwargs)

    def render(self, T_world_cam: npt.ArrayLike) -> Frame:
        """Render one frame.

        Args:
            T_world_cam: (4, 4) pose of the optical frame in the world (map) frame.

        Returns:
            The colour, depth and class images.
        """
        T = np.asarray(T_world_cam, dtype=np.float64)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise SimError(f"camera pose must be a finite (4, 4) matrix; got shape {T.shape}")
        R, origin = T[:3, :3], T[:3, 3]
        h, w = self.height, self.width
        rgb = np.empty((h, w, 3), np.uint8)
        depth = np.empty((h, w), np.float32)
        semantic = np.empty((h, w), np.uint16)
        scene = self.scene

        origin32 = origin.astype(np.float32)

        def block(i: int) -> None:
            r0, r1 = self._rows[i], self._rows[i + 1]
            dirs = self._dirs_cam[r0 * w : r1 * w] @ R.T.astype(np.float32)
            t, face, hu, hv = self._raycaster._run_block(
                np.ascontiguousarray(np.broadcast_to(origin32, dirs.shape)), dirs
            )
            depth[r0:r1] = t.reshape(r1 - r0, w)
            miss = face < 0
            any_miss = bool(miss.any())
            fc = np.maximum(face, 0) if any_miss else face
            t_hit = np.where(miss, np.float32(0.0), t) if any_miss else t
            sem = scene.face_class[fc]
            if scene.vertex_color is None:
                base = self._shaded_face_color[fc]
            else:
                base = scene.base_color(fc, hu, hv) * self._face_shade[fc, None]
            pts = dirs * t_hit[:, None]
            pts += origin32
            col = apply_pattern(base, scene.face_pattern[fc], pts)
            col *= 255.0
            col += 0.5
            rgb8 = col.astype(np.uint8)
            if any_miss:
                sem[miss] = 0
                rgb8[miss] = self.background
            semantic[r0:r1] = sem.reshape(r1 - r0, w)
            rgb[r0:r1] = rgb8.reshape(r1 - r0, w, 3)

        self._raycaster.map_blocks(block, len(self._rows) - 1)
        return Frame(rgb, depth, semantic)


__all__ = [
    "LIGHT_DIRECTION",
    "Frame",
    "RaycastCamera",
    "intrinsics_from_hfov",
]
