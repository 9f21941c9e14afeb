"""A pinhole RGB-D + semantic camera that ray casts a scene with Embree.

One ray per pixel through ``((u + 0.5 - cx) / fx, (v + 0.5 - cy) / fy, 1)`` in the optical
frame (z forward, x right, y down; ``ap_msgs_py.camera.pixel_rays``). The ray direction
keeps z = 1 in the camera frame, so Embree's hit parameter is directly the depth along the
optical axis (REP 118). Colour is the scene's surface colour times Lambertian shading from a
fixed world-frame light plus ambient: view-independent, as a NeRF assumes, while the geometry
still shows. The image is split into row blocks of about 24k rays, traced and shaded on the
raycaster's thread pool (Embree releases the GIL, as do the numpy kernels of the shading);
small blocks keep the shading's arrays in cache and let the two threads share the work evenly.

The shading is :meth:`Scene.surface_color` (``apply_pattern``) times the face's Lambert
factor, computed with the same float32 operations in the same order, so the images are
bit-identical to that straightforward formulation (``test_sim_camera.py`` checks it), but
laid out for speed: per-face tables (shaded colour, class, pattern offset) with one extra
entry that a miss (face -1) reads, colour channels in planes, the fine pattern as one value
per lattice cell (its channels are equal for every pattern but the rug, which is patched),
the coarse brightness tabulated per pattern kind, and the coarse lattice cell taken from the
fine one (``floor(p * 12.5) == floor(p * 200) >> 4`` exactly, as 12.5 = 200 / 16).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from ap_msgs_py.camera import pixel_rays
from ap_sim.errors import SimError
from ap_sim.raycast import shared_origin
from ap_sim.scene import (
    _COARSE_CELL,
    _FINE_CELL,
    _LUT_BITS,
    PATTERN_RUG,
    Scene,
    _pattern_lookup_tables,
    _pattern_tables,
)

LIGHT_DIRECTION = np.array([0.35, 0.55, 0.76])
"""Unit vector towards the directional light, world frame (mostly from above)."""

_BLOCK_RAYS = 24_576
"""Rays per row block of a frame (about; whole rows, at least 2048 rays a block)."""
_LUT_MASK = (1 << _LUT_BITS) - 1
_KIND_SHIFT = 3 * _LUT_BITS
_COARSE_SHIFT = 4
"""The coarse lattice cell (8 cm) is 16 = 2**4 fine cells (5 mm): floor(p / 8 cm) is the fine
cell index shifted right by 4, bit for bit, because the float32 scale factors 12.5 and 200
differ by a power of two (a product's rounding commutes with it). Checked below."""
if np.float32(1.0 / _COARSE_CELL) * (1 << _COARSE_SHIFT) != np.float32(1.0 / _FINE_CELL):
    raise ImportError("ap_sim.camera: the coarse pattern cell must be 16 fine cells")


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
        # The same rays in planes (3, H*W): R @ planes gives the world rays in planes with the
        # same bits as rays @ R.T, and the shading reads planes at full speed.
        self._dirs_cam_planes = np.ascontiguousarray(self._dirs_cam.T)
        self._raycaster = scene.raycaster
        # Row blocks of about _BLOCK_RAYS rays, a multiple of the thread count (the threads
        # finish together), at least 2048 rays each (fewer blocks for small images).
        n = self.width * self.height
        threads = self._raycaster.threads
        n_blocks = -(-max(threads, -(-n // _BLOCK_RAYS)) // threads) * threads
        n_blocks = max(1, min(n_blocks, n // 2048, self.height))
        self._rows = np.linspace(0, self.height, n_blocks + 1).astype(int)
        light = LIGHT_DIRECTION / np.linalg.norm(LIGHT_DIRECTION)
        lam = np.abs(scene.face_normals @ light.astype(np.float32))
        # Two-sided Lambert (thin surfaces are seen from both sides).
        self._face_shade = (self.ambient + (1.0 - self.ambient) * lam).astype(np.float32)
        self._shaded_face_color = scene.face_color * self._face_shade[:, None]
        # Per-face tables with one more entry, read by a miss (face -1, np.take's "wrap"):
        # the background colour (exact through the uint8 conversion), class 0, flat pattern.
        bg = (self.background.astype(np.float32) / np.float32(255.0))[:, None]
        self._face_rgb = np.ascontiguousarray(
            np.concatenate([self._shaded_face_color.T, bg], axis=1), dtype=np.float32
        )
        self._face_class = np.append(scene.face_class, np.uint16(0)).astype(np.uint16)
        kinds = scene.face_pattern.astype(np.int32)
        self._face_kind_offset = np.append(kinds << _KIND_SHIFT, 0).astype(np.int32)
        self._has_rug = bool(np.any(kinds == PATTERN_RUG))
        self._fine_gray, self._coarse_gain = _pattern_lookup_tables()
        self._fine_rgb = _pattern_tables()[0]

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
        origin_col = origin32[:, None]
        R32 = R.astype(np.float32)
        depth_f = depth.reshape(-1)
        semantic_f = semantic.reshape(-1)
        rgb_f = rgb.reshape(-1, 3)
        vertex_color = scene.vertex_color is not None

        def block(i: int) -> None:
            a, b = self._rows[i] * w, self._rows[i + 1] * w
            n = b - a
            dirs = R32 @ self._dirs_cam_planes[:, a:b]  # (3, n) world rays in planes
            t, face32, hu, hv = self._raycaster._cast(shared_origin(origin32, n), dirs.T)
            face = face32.astype(np.intp)  # np.take converts other index types on every call
            any_miss = bool(face32.min() < 0)
            miss = face < 0 if any_miss else None
            np.copyto(depth_f[a:b], t)
            if any_miss:
                depth_f[a:b][miss] = np.inf
                t = np.where(miss, np.float32(0.0), t)
            np.take(self._face_class, face, out=semantic_f[a:b], mode="wrap")
            koff = np.take(self._face_kind_offset, face, mode="wrap")
            # Hit points in planes (x, y, z rows), then their fine lattice cells.
            q = dirs * t
            q += origin_col
            q *= np.float32(1.0 / _FINE_CELL)
            np.floor(q, out=q)
            qi = q.astype(np.int32)
            cell = qi & _LUT_MASK
            fine_idx = cell[0] << (2 * _LUT_BITS)
            cell[1] <<= _LUT_BITS
            fine_idx |= cell[1]
            fine_idx |= cell[2]
            fine_idx += koff
            qi >>= _COARSE_SHIFT
            qi &= _LUT_MASK
            coarse_idx = qi[0] << (2 * _LUT_BITS)
            qi[1] <<= _LUT_BITS
            coarse_idx |= qi[1]
            coarse_idx |= qi[2]
            coarse_idx += koff
            fine = np.take(self._fine_gray, fine_idx, mode="wrap")
            gain = np.take(self._coarse_gain, coarse_idx, mode="wrap")
            # Base colour (shaded), times the fine factor.
            if not vertex_color:
                col = np.empty((3, n), np.float32)
                for c in range(3):
                    np.take(self._face_rgb[c], face, out=col[c], mode="wrap")
                col *= fine
            else:
                fc = np.maximum(face, 0) if any_miss else face
                base = scene.base_color(fc, hu, hv) * self._face_shade[fc, None]
                col = np.multiply(base.T, fine)
            if self._has_rug:
                rug = np.flatnonzero(koff == (PATTERN_RUG << _KIND_SHIFT))
                if len(rug):
                    if not vertex_color:
                        base_rug = np.take(self._face_rgb, face[rug], axis=1)
                    else:
                        base_rug = base[rug].T
                    col[:, rug] = base_rug * self._fine_rgb[fine_idx[rug]].T
            col *= gain
            np.clip(col, np.float32(0.0), np.float32(1.0), out=col)
            col *= np.float32(255.0)
            col += np.float32(0.5)
            out = rgb_f[a:b]
            for c in range(3):
                np.copyto(out[:, c], col[c], casting="unsafe")
            if vertex_color and any_miss:
                out[miss] = self.background

        self._raycaster.map_blocks(block, len(self._rows) - 1)
        return Frame(rgb, depth, semantic)


__all__ = [
    "LIGHT_DIRECTION",
    "Frame",
    "RaycastCamera",
    "intrinsics_from_hfov",
]
