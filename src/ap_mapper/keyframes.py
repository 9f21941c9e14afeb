"""Bounded keyframe store at training resolution, recent/past ray batches, bootstrap."""

from __future__ import annotations

import threading
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from ap_mapper.errors import MapperError


class Frame(NamedTuple):
    """One observation at some resolution (INTERFACES.md conventions)."""

    rgb: npt.NDArray[np.uint8]
    """(H, W, 3) colour."""
    depth: npt.NDArray[np.float32]
    """(H, W) metres along the optical axis; +inf no hit, nan invalid."""
    semantic: npt.NDArray[np.uint16]
    """(H, W) class ids."""
    K: npt.NDArray[np.float64]
    """(3, 3) intrinsics for this resolution."""
    T_world_cam: npt.NDArray[np.float64]
    """(4, 4) optical-frame pose in `map`."""


class RayBatch(NamedTuple):
    """N training rays with their targets (numpy; the trainer moves them to the device)."""

    frame: npt.NDArray[np.int64]
    """(N,) keyframe slot of each ray."""
    u: npt.NDArray[np.int64]
    """(N,) pixel column."""
    v: npt.NDArray[np.int64]
    """(N,) pixel row."""
    K: npt.NDArray[np.float64]
    """(3, 3) intrinsics of the keyframes."""
    T_world_cam: npt.NDArray[np.float64]
    """(N, 4, 4) pose of each ray's frame."""
    rgb: npt.NDArray[np.float32]
    """(N, 3) colour in [0, 1]."""
    depth: npt.NDArray[np.float32]
    """(N,) depth, metres (inf / nan where not valid)."""
    semantic: npt.NDArray[np.int64]
    """(N,) class id, or -1 where the id is outside the configured classes."""


def validate_frame(frame: Frame) -> None:
    """Raise MapperError when the arrays of a frame disagree or hold bad values."""
    h, w = frame.depth.shape[:2] if frame.depth.ndim == 2 else (-1, -1)
    if h < 1:
        raise MapperError(f"depth image must be (H, W), got shape {frame.depth.shape}")
    if frame.rgb.shape != (h, w, 3) or frame.rgb.dtype != np.uint8:
        raise MapperError(
            f"colour image must be ({h}, {w}, 3) uint8 like the depth, got {frame.rgb.shape} "
            f"{frame.rgb.dtype}"
        )
    if frame.semantic.shape != (h, w):
        raise MapperError(
            f"semantic image must be ({h}, {w}) like the depth, got {frame.semantic.shape}"
        )
    T = np.asarray(frame.T_world_cam)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise MapperError(f"camera pose must be a finite (4, 4) matrix, got {T.shape}")
    if not np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-3):
        raise MapperError("camera pose rotation is not orthonormal")
    K = np.asarray(frame.K)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise MapperError(f"intrinsics must be a finite (3, 3) matrix with fx, fy > 0, got {K}")


def downsample_frame(frame: Frame, width: int, height: int) -> Frame:
    """Nearest-pixel downsampling to (width, height) with matching intrinsics.

    For integer factors s the kept source pixel of target pixel u is u*s + s//2 and the
    intrinsics are adjusted so that its ray is exactly the target pixel's ray.

    Returns:
        The frame at the target resolution (a view of the input when sizes already match).
    """
    validate_frame(frame)
    h, w = frame.depth.shape
    if (w, h) == (width, height):
        return frame
    if w < width or h < height:
        raise MapperError(
            f"frame {w}x{h} is smaller than the training resolution {width}x{height}"
        )
    K = np.array(frame.K, dtype=np.float64)
    sx, sy = w / width, h / height
    if float(sx).is_integer() and float(sy).is_integer():
        ix, iy = int(sx), int(sy)
        cols = np.arange(width) * ix + ix // 2
        rows = np.arange(height) * iy + iy // 2
        K2 = K.copy()
        K2[0, 0], K2[1, 1] = K[0, 0] / ix, K[1, 1] / iy
        K2[0, 2] = (K[0, 2] - ix // 2 - 0.5) / ix + 0.5
        K2[1, 2] = (K[1, 2] - iy // 2 - 0.5) / iy + 0.5
    else:
        cols = np.minimum(((np.arange(width) + 0.5) * sx).astype(np.int64), w - 1)
        rows = np.minimum(((np.arange(height) + 0.5) * sy).astype(np.int64), h - 1)
        K2 = K.copy()
        K2[0, 0], K2[0, 2] = K[0, 0] / sx, K[0, 2] / sx
        K2[1, 1], K2[1, 2] = K[1, 1] / sy, K[1, 2] / sy
    sel = np.ix_(rows, cols)
    return Frame(
        np.ascontiguousarray(frame.rgb[sel]), np.ascontiguousarray(frame.depth[sel]),
        np.ascontiguousarray(frame.semantic[sel]), K2, np.asarray(frame.T_world_cam),
    )


class KeyframeStore:
    """Keyframes in compact dtypes (uint8 colour, float16 depth, uint8/uint16 classes).

    Thread-safe: `add` and `sample` may be called from different threads.
    """

    def __init__(
        self,
        capacity: int,
        width: int,
        height: int,
        num_classes: int,
        *,
        n_members: int,
        recent_frames: int = 4,
        recent_fraction: float = 0.5,
        seed: int = 0,
        bootstrap: str = "redraw",
    ) -> None:
        if capacity < 1 or width < 1 or height < 1 or n_members < 1:
            raise MapperError(
                f"keyframe store needs positive capacity/size/members, got {capacity}, "
                f"{width}x{height}, {n_members}"
            )
        if bootstrap not in ("fixed", "redraw"):
            raise MapperError(f"bootstrap must be 'fixed' or 'redraw', got {bootstrap!r}")
        self.bootstrap = bootstrap
        self.capacity, self.width, self.height = capacity, width, height
        self.num_classes = num_classes
        self.recent_frames, self.recent_fraction = recent_frames, recent_fraction
        self.class_dtype = np.uint8 if num_classes < 255 else np.uint16
        self.ignore_id = int(np.iinfo(self.class_dtype).max)
        self.rgb = np.zeros((capacity, height, width, 3), np.uint8)
        self.depth = np.zeros((capacity, height, width), np.float16)
        self.semantic = np.zeros((capacity, height, width), self.class_dtype)
        self.poses = np.zeros((capacity, 4, 4), np.float64)
        self.order = np.full(capacity, -1, np.int64)  # arrival number per slot, -1 empty
        self.K: np.ndarray | None = None
        self.count = 0  # frames ever added
        self.boot_counts = np.zeros((n_members, capacity), np.int64)
        self._rng = np.random.default_rng(seed)
        self._lock = threading.Lock()

    def __len__(self) -> int:
        """Number of stored keyframes."""
        return min(self.count, self.capacity)

    def add(self, frame: Frame) -> int:
        """Store a frame already at training resolution and draw its bootstrap weights.

        With the fixed bootstrap the new frame gets a Poisson(1) weight per member (drawn
        again while every member's is 0), the other frames keep theirs; with 'redraw' every
        member's multinomial resample of all stored frames is redrawn.

        Returns:
            The slot it went to.
        """
        validate_frame(frame)
        if frame.depth.shape != (self.height, self.width):
            raise MapperError(
                f"keyframe must be {self.width}x{self.height}, got "
                f"{frame.depth.shape[1]}x{frame.depth.shape[0]} (downsample it first)"
            )
        with self._lock:
            if self.K is not None and not np.allclose(self.K, frame.K, rtol=1e-4):
                raise MapperError(
                    f"keyframe intrinsics changed: stored {self.K.tolist()}, got "
                    f"{np.asarray(frame.K).tolist()}"
                )
            self.K = np.array(frame.K, dtype=np.float64)
            n = len(self)
            if n < self.capacity:
                slot = n
            else:  # replace a random frame outside the recent window
                older = np.argsort(self.order)[: max(1, self.capacity - self.recent_frames)]
                slot = int(self._rng.choice(older))
            self.rgb[slot] = frame.rgb
            depth = np.asarray(frame.depth, np.float32)
            self.depth[slot] = np.where(np.isfinite(depth), np.minimum(depth, 6.0e4), depth)
            sem = np.asarray(frame.semantic).astype(np.int64)
            sem = np.where((sem >= 0) & (sem < self.num_classes), sem, self.ignore_id)
            self.semantic[slot] = sem.astype(self.class_dtype)
            self.poses[slot] = frame.T_world_cam
            self.order[slot] = self.count
            self.count += 1
            if self.bootstrap == "fixed":
                self._draw_frame_locked(slot)
            else:
                self._redraw_locked()
            return slot

    def _draw_frame_locked(self, slot: int) -> None:
        m = self.boot_counts.shape[0]
        w = self._rng.poisson(1.0, size=m)
        while m > 1 and not w.any():  # a frame every member left out would be wasted
            w = self._rng.poisson(1.0, size=m)
        self.boot_counts[:, slot] = np.maximum(w, 1) if m == 1 else w

    def _redraw_locked(self) -> None:
        n = len(self)
        self.boot_counts[:] = 0
        for k in range(self.boot_counts.shape[0]):
            idx = self._rng.integers(0, n, size=n)
            self.boot_counts[k, :n] = np.bincount(idx, minlength=n)

    def resample(self) -> None:
        """Redraw every member's bootstrap weights of the stored keyframes."""
        with self._lock:
            n = len(self)
            if n and self.bootstrap == "fixed":
                for slot in range(n):
                    self._draw_frame_locked(slot)
            elif n:
                self._redraw_locked()

    def recent_slots(self) -> npt.NDArray[np.int64]:
        """Slots of the newest `recent_frames` keyframes, newest first."""
        n = len(self)
        by_age = np.argsort(-self.order[:n])
        return by_age[: self.recent_frames]

    def sample(self, member: int, n_rays: int, rng: np.random.Generator) -> RayBatch:
        """Draw a ray batch for one member through its bootstrap resample.

        A fraction `recent_fraction` of the rays comes from the recent window, the rest from
        all keyframes, frames chosen in proportion to the member's bootstrap weights (the
        recent window falls back to uniform when the member's weights there are all 0).
        """
        with self._lock:
            n = len(self)
            if n == 0:
                raise MapperError("no keyframes yet: add a frame before sampling rays")
            counts = self.boot_counts[member, :n].astype(np.float64)
            recent = self.recent_slots()
            n_recent = int(round(n_rays * self.recent_fraction))
            rc = counts[recent]
            p_recent = rc / rc.sum() if rc.sum() > 0 else np.full(len(recent), 1 / len(recent))
            frames = np.concatenate([
                rng.choice(recent, size=n_recent, p=p_recent),
                rng.choice(n, size=n_rays - n_recent,
                           p=counts / counts.sum() if counts.sum() > 0 else None),
            ])
            u = rng.integers(0, self.width, size=n_rays)
            v = rng.integers(0, self.height, size=n_rays)
            sem = self.semantic[frames, v, u].astype(np.int64)
            sem[sem == self.ignore_id] = -1
            return RayBatch(
                frames, u, v, self.K.copy(), self.poses[frames],
                self.rgb[frames, v, u].astype(np.float32) / 255.0,
                self.depth[frames, v, u].astype(np.float32), sem,
            )

    def spread_poses(self, n: int) -> np.ndarray:
        """(min(n, len), 4, 4) poses of keyframes evenly spread in arrival order (copies)."""
        with self._lock:
            stored = len(self)
            if stored == 0 or n < 1:
                return np.zeros((0, 4, 4))
            slots = np.argsort(self.order[:stored], kind="stable")
            pick = slots[np.unique(np.linspace(0, stored - 1, min(n, stored)).round().astype(int))]
            return self.poses[pick].copy()

    def get(self, slot: int) -> Frame:
        """The stored keyframe in a slot (copies, float32 depth)."""
        with self._lock:
            if not 0 <= slot < len(self):
                raise MapperError(f"no keyframe in slot {slot} (have {len(self)})")
            return Frame(
                self.rgb[slot].copy(), self.depth[slot].astype(np.float32),
                self.semantic[slot].astype(np.uint16), self.K.copy(), self.poses[slot].copy(),
            )

    def state(self) -> dict[str, np.ndarray | int]:
        """Arrays and counters for a checkpoint (numpy, stored slots only)."""
        with self._lock:
            n = len(self)
            return {
                "rgb": self.rgb[:n].copy(), "depth": self.depth[:n].copy(),
                "semantic": self.semantic[:n].copy(), "poses": self.poses[:n].copy(),
                "order": self.order[:n].copy(), "boot_counts": self.boot_counts[:, :n].copy(),
                "K": np.zeros((3, 3)) if self.K is None else self.K.copy(), "count": self.count,
            }

    def load_state(self, state: dict[str, np.ndarray | int]) -> None:
        """Restore from `state()` output (capacity and resolution must match)."""
        with self._lock:
            n = int(np.asarray(state["rgb"]).shape[0])
            if n > self.capacity or np.asarray(state["rgb"]).shape[1:3] != (
                self.height, self.width
            ):
                raise MapperError(
                    f"checkpoint keyframes {np.asarray(state['rgb']).shape} do not fit a store "
                    f"of {self.capacity} frames at {self.width}x{self.height}"
                )
            self.rgb[:n] = state["rgb"]
            self.depth[:n] = state["depth"]
            self.semantic[:n] = np.asarray(state["semantic"]).astype(self.class_dtype)
            self.poses[:n] = state["poses"]
            self.order[:] = -1
            self.order[:n] = state["order"]
            self.boot_counts[:] = 0
            self.boot_counts[:, :n] = state["boot_counts"]
            self.K = np.asarray(state["K"], np.float64) if n else None
            self.count = int(state["count"])


__all__ = [
    "Frame",
    "KeyframeStore",
    "RayBatch",
    "downsample_frame",
    "validate_frame",
]
