"""Mesh extraction: marching cubes on the ensemble density, vertices coloured by class."""

from __future__ import annotations

import os
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch

from ap_mapper.ensemble import Ensemble
from ap_mapper.errors import MapperError


class Mesh(NamedTuple):
    """A triangle mesh in `map`."""

    vertices: np.ndarray
    """(V, 3) float32 metres."""
    faces: np.ndarray
    """(F, 3) int64 vertex indices."""
    classes: np.ndarray
    """(V,) uint16 ensemble class id at each vertex."""
    colors: np.ndarray
    """(V, 3) uint8 palette colour of the class."""


def palette(n: int) -> np.ndarray:
    """(n, 3) uint8 distinct colours (golden-ratio hues); class 0 is grey."""
    import colorsys

    out = np.zeros((n, 3), np.uint8)
    for i in range(n):
        r, g, b = colorsys.hsv_to_rgb((i * 0.618033988749895) % 1.0, 0.65, 0.95)
        out[i] = (int(r * 255), int(g * 255), int(b * 255))
    out[0] = (128, 128, 128)
    return out


def extract_mesh(
    ensemble: Ensemble, *, resolution: float = 0.05, level: float = 10.0
) -> Mesh:
    """Marching cubes (scikit-image) on the mean member density over the scene bounds.

    Args:
        ensemble: the trained ensemble.
        resolution: sampling step of the density volume, metres.
        level: iso-density, 1/m.

    Returns:
        Mesh (raises MapperError when the density never crosses the level).
    """
    from skimage.measure import marching_cubes

    lo = np.asarray(ensemble.cfg.bounds_min, np.float64)
    hi = np.asarray(ensemble.cfg.bounds_max, np.float64)
    n = np.maximum(np.ceil((hi - lo) / resolution).astype(int) + 1, 2)
    axes = [np.linspace(lo[a], hi[a], n[a]) for a in range(3)]
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    dens = ensemble.density_at(torch.as_tensor(pts, dtype=torch.float32)).mean(0).numpy()
    vol = dens.reshape(tuple(n))
    if not vol.min() < level < vol.max():
        raise MapperError(
            f"density range [{vol.min():.3g}, {vol.max():.3g}] never crosses level {level}"
        )
    spacing = tuple((hi - lo) / (n - 1))
    verts, faces, _, _ = marching_cubes(vol, level=level, spacing=spacing)
    verts = (verts + lo).astype(np.float32)
    classes = ensemble.class_at(torch.as_tensor(verts)).numpy().astype(np.uint16)
    colors = palette(ensemble.cfg.num_classes)[classes]
    return Mesh(verts, faces.astype(np.int64), classes, colors)


def write_ply(mesh: Mesh, path: str | os.PathLike) -> Path:
    """Write a binary little-endian PLY with per-vertex colour and class id."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    v = np.zeros(len(mesh.vertices), dtype=[
        ("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("red", "u1"), ("green", "u1"),
        ("blue", "u1"), ("class_id", "<u2"),
    ])
    v["x"], v["y"], v["z"] = mesh.vertices.T
    v["red"], v["green"], v["blue"] = mesh.colors.T
    v["class_id"] = mesh.classes
    f = np.zeros(len(mesh.faces), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    f["n"] = 3
    f["i"] = mesh.faces
    header = (
        "ply\nformat binary_little_endian 1.0\n"
        f"element vertex {len(v)}\nproperty float x\nproperty float y\nproperty float z\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\n"
        "property ushort class_id\n"
        f"element face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n"
    )
    with open(path, "wb") as fh:
        fh.write(header.encode("ascii"))
        fh.write(v.tobytes())
        fh.write(f.tobytes())
    return path


__all__ = [
    "Mesh",
    "extract_mesh",
    "palette",
    "write_ply",
]
