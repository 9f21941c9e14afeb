"""SemanticVoxelMap: back-projection convention, votes, DBSCAN localization, bounds."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from ap_mapper.errors import MapperError
from ap_mapper.objects import (
    DETECTION_DTYPE,
    Detection,
    SemanticVoxelMap,
    detections_to_array,
)

W, H = 128, 96
FX = FY = 80.0
K = np.array([[FX, 0.0, W / 2], [0.0, FY, H / 2], [0.0, 0.0, 1.0]])

# Camera looking along world +x from (0, 0, 1.5): optical z = world x, x = -world y,
# y = -world z (REP 103 map, REP 105 optical frame).
R_LOOK_X = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def pose(R: np.ndarray, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def render_boxes(T_world_cam, boxes, wall_depth=None):
    """Analytic depth/class images of world-axis-aligned boxes (slab method per pixel).

    boxes: list of (lo (3,), hi (3,), class_id). The rotation of T_world_cam must be a signed
    permutation so that the boxes stay axis-aligned in the camera frame.
    """
    us, vs = np.meshgrid(np.arange(W), np.arange(H))
    dirs = np.stack(
        [(us + 0.5 - K[0, 2]) / K[0, 0], (vs + 0.5 - K[1, 2]) / K[1, 1], np.ones((H, W))],
        axis=-1,
    )
    depth = np.full((H, W), np.inf)
    sem = np.zeros((H, W), dtype=np.uint16)
    T_cam_world = np.linalg.inv(T_world_cam)
    for lo, hi, cls in boxes:
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                            for z in (lo[2], hi[2])])
        c = corners @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
        clo, chi = c.min(axis=0), c.max(axis=0)
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (clo - 0.0) / dirs
            t2 = (chi - 0.0) / dirs
        tmin = np.nanmax(np.minimum(t1, t2), axis=-1)
        tmax = np.nanmin(np.maximum(t1, t2), axis=-1)
        hit = (tmax >= tmin) & (tmin > 0)
        closer = hit & (tmin < depth)
        depth[closer] = tmin[closer]  # dirs have z = 1: t is depth along the optical axis
        sem[closer] = cls
    if wall_depth is not None:
        behind = ~np.isfinite(depth)
        depth[behind] = wall_depth
    return depth.astype(np.float32), sem


def test_single_pixel_follows_the_ray_convention():
    m = SemanticVoxelMap([-5, -5, -5], [5, 5, 5], voxel_size=0.1, n_classes=4)
    depth = np.full((H, W), np.inf, dtype=np.float32)
    sem = np.zeros((H, W), dtype=np.uint16)
    u, v, d = 100, 20, 2.0
    depth[v, u] = d
    sem[v, u] = 3
    T = pose(R_LOOK_X, [0.3, -0.2, 1.5])
    stats = m.integrate(depth, sem, K, T)
    assert stats.n_points == 1
    p_cam = np.array([(u + 0.5 - K[0, 2]) / FX * d, (v + 0.5 - K[1, 2]) / FY * d, d])
    expected = R_LOOK_X @ p_cam + T[:3, 3]
    vc = m.voxel_classes()
    np.testing.assert_allclose(vc.points[0], expected, atol=1e-9)
    assert vc.classes.tolist() == [3]
    # Farther than max_depth, nan and non-positive depths are ignored.
    depth[v, u] = 9.0
    depth[0, 0] = np.nan
    depth[1, 1] = -1.0
    assert m.integrate(depth, sem, K, T, max_depth=8.0).n_points == 0


def test_box_centroid_is_the_visible_face_centre():
    # Box 0.6 m (y) x 0.5 m (z) face at x = 3.0, centred on the optical axis: only the front
    # face is visible; its centroid is (3.0, 0, 1.5).
    box = (np.array([3.0, -0.3, 1.25]), np.array([3.4, 0.3, 1.75]), 5)
    m = SemanticVoxelMap([-1, -4, 0], [8, 4, 3], voxel_size=0.1, n_classes=8)
    for dy in (-0.1, 0.0, 0.1):
        T = pose(R_LOOK_X, [0.0, dy, 1.5])
        depth, sem = render_boxes(T, [box], wall_depth=6.0)
        assert np.count_nonzero(sem == 5) > 50
        m.integrate(depth, sem, K, T)
    dets = m.localize(min_voxels=5)
    assert [d.class_id for d in dets] == [5]
    np.testing.assert_allclose(dets[0].centroid, [3.0, 0.0, 1.5], atol=0.03)
    # The face covers 6 x 5 voxels of 0.1 m (points on x = 3.0 may fall on either side).
    assert 25 <= dets[0].n_voxels <= 70


def test_two_boxes_of_one_class_give_two_detections():
    boxes = [
        (np.array([3.0, 0.6, 1.2]), np.array([3.3, 1.0, 1.6]), 2),
        (np.array([3.0, -1.0, 1.2]), np.array([3.3, -0.6, 1.6]), 2),
        (np.array([4.0, -0.2, 0.5]), np.array([4.3, 0.2, 0.9]), 7),
    ]
    m = SemanticVoxelMap([-1, -4, 0], [8, 4, 3], voxel_size=0.1, n_classes=8)
    T = pose(R_LOOK_X, [0.0, 0.0, 1.5])
    depth, sem = render_boxes(T, boxes, wall_depth=6.0)
    m.integrate(depth, sem, K, T)
    dets = m.localize(min_voxels=8)
    assert sorted(d.class_id for d in dets) == [2, 2, 7]
    by_y = sorted((d for d in dets if d.class_id == 2), key=lambda d: d.centroid[1])
    # Each detection lies on its own box (front face at x = 3.0, maybe part of a side face).
    assert by_y[0].centroid[1] == pytest.approx(-0.8, abs=0.1)
    assert by_y[1].centroid[1] == pytest.approx(0.8, abs=0.1)
    for d in by_y:
        assert 2.95 <= d.centroid[0] <= 3.15
        assert d.centroid[2] == pytest.approx(1.4, abs=0.05)
    # Structural classes can be left out, and the array form carries the same numbers.
    assert [d.class_id for d in m.localize(min_voxels=8, ignore_classes=[2])] == [7]
    arr = detections_to_array(dets)
    assert arr.dtype == DETECTION_DTYPE and arr.shape == (3,)
    np.testing.assert_allclose(arr["x"], [d.centroid[0] for d in dets])
    assert arr["class_id"].tolist() == [d.class_id for d in dets]


def test_votes_of_none_outweigh_sparse_mislabels():
    m = SemanticVoxelMap([0, 0, 0], [1, 1, 1], voxel_size=0.1, n_classes=4)
    p = np.full((10, 3), 0.55)
    m.integrate_points(p, np.array([0] * 7 + [2] * 3))
    assert m.voxel_classes().classes.tolist() == [0]
    assert m.localize(min_voxels=1, min_samples=1) == []
    m.integrate_points(p[:5], np.full(5, 2))
    assert m.voxel_classes().classes.tolist() == [2]
    dets = m.localize(min_voxels=1, min_samples=1)
    assert len(dets) == 1 and isinstance(dets[0], Detection) and dets[0].class_id == 2


def test_memory_is_bounded_by_max_entries():
    m = SemanticVoxelMap([0, 0, 0], [10, 10, 3], voxel_size=0.1, n_classes=4, max_entries=500)
    rng = np.random.default_rng(0)
    total_evicted = 0
    for _ in range(5):
        pts = rng.uniform([0, 0, 0], [10, 10, 3], size=(400, 3))
        total_evicted += m.integrate_points(pts, rng.integers(0, 4, 400)).n_evicted
    assert m.n_entries <= 500
    assert total_evicted > 0
    assert m.n_voxels <= m.n_entries
    # Points outside the bounds are counted, not stored.
    s = m.integrate_points(np.array([[-1.0, 5, 1], [11.0, 5, 1]]), np.array([1, 1]))
    assert s.n_outside == 2 and s.n_points == 0


@pytest.mark.parametrize(
    "kwargs",
    [
        {"bounds_min": [0, 0, 0], "bounds_max": [0, 1, 1]},
        {"bounds_min": [0, 0], "bounds_max": [1, 1]},
        {"bounds_min": [0, 0, 0], "bounds_max": [1, 1, 1], "voxel_size": 0.0},
        {"bounds_min": [0, 0, 0], "bounds_max": [1, 1, 1], "n_classes": 1},
    ],
)
def test_invalid_construction_raises(kwargs):
    with pytest.raises(MapperError):
        SemanticVoxelMap(**kwargs)


def test_bad_frames_raise_with_a_message():
    m = SemanticVoxelMap([0, 0, 0], [1, 1, 1], n_classes=4)
    depth = np.ones((H, W), np.float32)
    with pytest.raises(MapperError, match="does not match depth"):
        m.integrate(depth, np.zeros((H, W + 1), np.uint16), K, np.eye(4))
    with pytest.raises(MapperError, match="outside 0..3"):
        m.integrate(depth, np.full((H, W), 9, np.uint16), K, np.eye(4))
    with pytest.raises(MapperError, match="T_world_cam"):
        m.integrate(depth, np.zeros((H, W), np.uint16), K, np.eye(3))


def test_core_does_not_import_rclpy():
    code = "import sys, ap_mapper.objects; sys.exit('rclpy' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0
