"""A thin, thread-parallel wrapper around Embree (the ``embreex`` package).

Embree's ``EmbreeScene.run`` releases the GIL while it traces, so rays split into row blocks
and traced from a small thread pool scale with the number of cores.
"""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor
from typing import NamedTuple

import numpy as np
import numpy.typing as npt
from embreex import mesh_construction, rtcore_scene

from ap_sim.errors import SimError

_MISS_T = 1.0e30
"""Embree reports a miss as tfar = 1e37; anything above this threshold is a miss."""


class Hits(NamedTuple):
    """First hits of a batch of rays.

    Attributes:
        t: (N,) float32 ray parameter of the hit (distance in units of the direction's
            length), +inf where nothing was hit.
        face: (N,) int32 index of the hit triangle, -1 where nothing was hit.
        u: (N,) float32 barycentric coordinate of vertex 1 (hit = (1-u-v) v0 + u v1 + v v2).
        v: (N,) float32 barycentric coordinate of vertex 2.
    """

    t: npt.NDArray[np.float32]
    face: npt.NDArray[np.int32]
    u: npt.NDArray[np.float32]
    v: npt.NDArray[np.float32]


def shared_origin(origin: npt.ArrayLike, n: int) -> npt.NDArray[np.float32]:
    """(n, 3) float32 zero-stride view of one ray origin (no copy; Embree reads it n times).

    Args:
        origin: (3,) the origin.
        n: number of rays.

    Returns:
        A writable-flagged view (embreex's buffer arguments do not accept read-only arrays
        in every release), never to be written to.
    """
    o = np.array(origin, dtype=np.float32).reshape(3)
    return np.ndarray((int(n), 3), np.float32, buffer=o, strides=(0, o.itemsize))


class Raycaster:
    """First-hit ray queries against a static triangle mesh with Embree.

    Args:
        vertices: (V, 3) vertex positions, metres.
        faces: (F, 3) vertex indices per triangle.
        threads: number of threads the rays of one call are split across.
        robust: Embree's robust mode (slower; the default triangle test already left no
            ray through the seams of 7.4 M test rays in generated apartments).
    """

    def __init__(
        self,
        vertices: npt.ArrayLike,
        faces: npt.ArrayLike,
        threads: int = 2,
        robust: bool = False,
    ) -> None:
        verts = np.ascontiguousarray(vertices, dtype=np.float32)
        tris = np.ascontiguousarray(faces, dtype=np.int32)
        if verts.ndim != 2 or verts.shape[1] != 3 or tris.ndim != 2 or tris.shape[1] != 3:
            raise SimError(
                f"raycaster expects vertices (V, 3) and faces (F, 3); got {verts.shape} and "
                f"{tris.shape}"
            )
        if len(tris) == 0:
            raise SimError("raycaster needs at least one triangle; the mesh has none")
        if threads < 1:
            raise SimError(f"raycaster threads must be >= 1; got {threads}")
        self._scene = rtcore_scene.EmbreeScene(robust=bool(robust))
        self._mesh = mesh_construction.TriangleMesh(self._scene, verts, tris)
        self.threads = int(threads)
        self._pool = ThreadPoolExecutor(max_workers=self.threads) if self.threads > 1 else None

    def _cast(
        self, origins: np.ndarray, directions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Embree's raw answer: tfar (1e37 on a miss), primID (-1), u, v; no GIL held.

        ``origins`` and ``directions`` are (N, 3) float32; either may be a strided view (a
        shared origin as a zero-stride view, see :func:`shared_origin`).
        """
        out = self._scene.run(origins, directions, output=True)
        return out["tfar"], out["primID"], out["u"], out["v"]

    def _run_block(
        self, origins: np.ndarray, directions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        t, face, u, v = self._cast(origins, directions)
        t = np.where(face >= 0, t, np.float32(np.inf)).astype(np.float32, copy=False)
        return t, face, u, v

    def intersect(self, origins: npt.ArrayLike, directions: npt.ArrayLike) -> Hits:
        """Trace rays and return their first hits.

        Args:
            origins: (N, 3) or (3,) ray origins, metres (a single origin is shared).
            directions: (N, 3) ray directions, not necessarily unit length.

        Returns:
            The first hit of each ray.
        """
        dirs = np.ascontiguousarray(directions, dtype=np.float32).reshape(-1, 3)
        orig = np.asarray(origins, dtype=np.float32)
        if orig.shape == (3,):
            orig = shared_origin(orig, len(dirs))
        else:
            if orig.ndim == 1:
                orig = np.broadcast_to(orig, dirs.shape)
            orig = np.ascontiguousarray(orig.reshape(-1, 3))
        if len(orig) != len(dirs):
            raise SimError(
                f"ray origins and directions must match; got {len(orig)} and {len(dirs)}"
            )
        n = len(dirs)
        if n == 0:
            empty = np.empty(0, np.float32)
            return Hits(empty, np.empty(0, np.int32), empty, empty)
        if self._pool is None or n < 4096:
            return Hits(*self._run_block(orig, dirs))
        edges = np.linspace(0, n, self.threads + 1).astype(int)
        futures = [
            self._pool.submit(self._run_block, orig[a:b], dirs[a:b])
            for a, b in zip(edges[:-1], edges[1:], strict=True)
        ]
        parts = [f.result() for f in futures]
        return Hits(*(np.concatenate([p[i] for p in parts]) for i in range(4)))

    def map_blocks(self, fn, n_blocks: int) -> list:
        """Run ``fn(block_index)`` for each block on ``threads`` threads.

        The calling thread works too, alongside ``threads - 1`` workers of the pool; each
        takes the next block not yet taken, so uneven blocks still share out evenly, and a
        worker that is slow to be scheduled (a busy machine) delays nothing: the caller
        takes its blocks.

        Args:
            fn: callable taking a block index and returning anything.
            n_blocks: number of blocks.

        Returns:
            The results in block order (the first exception raised by ``fn``, if any, is
            re-raised once every thread has stopped).
        """
        if self._pool is None or n_blocks <= 1:
            return [fn(i) for i in range(n_blocks)]
        results: list = [None] * n_blocks
        lock = threading.Lock()
        state = {"next": 0, "failed": False}

        def work() -> None:
            while True:
                with lock:
                    i = state["next"]
                    if i >= n_blocks or state["failed"]:
                        return
                    state["next"] = i + 1
                try:
                    results[i] = fn(i)
                except BaseException:
                    state["failed"] = True
                    raise

        futures = [self._pool.submit(work) for _ in range(min(self.threads, n_blocks) - 1)]
        try:
            work()
        finally:
            errors = []
            for f in futures:
                err = f.exception()
                if err is not None:
                    errors.append(err)
        if errors:
            raise errors[0]
        return results

    def close(self) -> None:
        """Shut the thread pool down (the raycaster stays usable single-threaded)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None
            self.threads = 1


__all__ = [
    "Hits",
    "Raycaster",
    "shared_origin",
]
