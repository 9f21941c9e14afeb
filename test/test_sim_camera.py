"""ap_sim camera: depth against analytic geometry, classes on the right faces, colour."""

from __future__ import annotations

import dataclasses
import threading

import numpy as np
import pytest

from ap_sim.camera import LIGHT_DIRECTION, RaycastCamera, intrinsics_from_hfov
from ap_sim.errors import SimError
from ap_sim.generator import generate_apartment
from ap_sim.ground_truth import yaw_camera_pose
from ap_sim.raycast import Raycaster
from ap_sim.scene import (
    N_PATTERNS,
    PATTERN_FLAT,
    PATTERN_PLASTER,
    PATTERN_RUG,
    PATTERN_WOOD,
    Scene,
    apply_pattern,
    make_object,
)

W, H = 32, 24

_BOX_FACES = np.array(
    [[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7], [0, 1, 5], [0, 5, 4],
     [3, 7, 6], [3, 6, 2], [0, 4, 7], [0, 7, 3], [1, 2, 6], [1, 6, 5]]
)


def _box(lo, hi):
    (x0, y0, z0), (x1, y1, z1) = lo, hi
    v = np.array([[x0, y0, z0], [x1, y0, z0], [x1, y1, z0], [x0, y1, z0],
                  [x0, y0, z1], [x1, y0, z1], [x1, y1, z1], [x0, y1, z1]], float)
    return v, _BOX_FACES.copy()


def _plane_and_box_scene(pattern=PATTERN_FLAT):
    """A wall x = 3 (object 1, class 1) and a box x in [2, 2.5] (six faces = objects 2..7,
    classes 2..7, in _BOX_FACES order -z,+z,-y,+y,-x,+x)."""
    wall_v = np.array([[3.0, -10, -10], [3.0, 10, -10], [3.0, 10, 10], [3.0, -10, 10]])
    wall_f = np.array([[0, 2, 1], [0, 3, 2]])
    box_v, box_f = _box([2.0, -0.3, -0.2], [2.5, 0.4, 0.3])
    verts = np.concatenate([wall_v, box_v])
    faces = np.concatenate([wall_f, box_f + 4]).astype(np.int32)
    face_obj = np.array([1, 1] + [2 + k // 2 for k in range(12)], np.int32)
    names = ("none", "wall", "bottom", "top", "side_n", "side_p", "front", "back")
    objects = tuple(
        make_object(i, i, names, names[i], verts[faces[face_obj == i].ravel()])
        for i in range(1, 8)
    )
    n = len(faces)
    colors = np.tile([0.8, 0.6, 0.4], (n, 1)).astype(np.float32)
    return Scene(verts, faces, face_obj, objects, names, colors,
                 np.full(n, pattern, np.uint8), name="analytic")


def _rays_world(cam, T):
    K = cam.K
    u = (np.arange(cam.width) + 0.5 - K[0, 2]) / K[0, 0]
    v = (np.arange(cam.height) + 0.5 - K[1, 2]) / K[1, 1]
    gu, gv = np.meshgrid(u, v)
    d_cam = np.stack([gu, gv, np.ones_like(gu)], -1)
    return d_cam @ T[:3, :3].T


def _look(position, yaw, pitch):
    """Camera pose with yaw about z and pitch (nose down > 0) about the camera x axis."""
    T = yaw_camera_pose(position, yaw)
    c, s = np.cos(pitch), np.sin(pitch)
    Rx = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    T[:3, :3] = T[:3, :3] @ Rx
    return T


@pytest.mark.parametrize(
    "position,yaw,pitch",
    [([0.0, 0.0, 0.0], 0.0, 0.0), ([0.2, -0.1, 0.05], 0.15, 0.1), ([0.5, 0.3, -0.2], -0.3, -0.2)],
)
def test_depth_matches_analytic_plane_and_box(position, yaw, pitch):
    scene = _plane_and_box_scene()
    cam = RaycastCamera.from_hfov(scene, W, H, 90.0)
    T = _look(position, yaw, pitch)
    frame = cam.render(T)
    d = _rays_world(cam, T)
    o = np.asarray(position)
    # Wall x = 3: t along the z=1 camera ray is depth directly.
    t_wall = (3.0 - o[0]) / d[..., 0]
    expected = t_wall.copy()
    expected_cls = np.full((H, W), 1)
    # Box front face x = 2 (the camera is in front of it, at x < 2).
    t_front = (2.0 - o[0]) / d[..., 0]
    hit = o + t_front[..., None] * d
    on_front = (np.abs(hit[..., 1] - 0.05) <= 0.35) & (np.abs(hit[..., 2] - 0.05) <= 0.25)
    expected[on_front] = t_front[on_front]
    expected_cls[on_front] = 6
    # Side faces of the box may be visible from an offset camera: intersect them too.
    for axis, value, cls in ((1, -0.3, 4), (1, 0.4, 5), (2, -0.2, 2), (2, 0.3, 3)):
        t_side = (value - o[axis]) / d[..., axis]
        p = o + t_side[..., None] * d
        other = 3 - axis
        inside = (p[..., 0] >= 2.0) & (p[..., 0] <= 2.5) & (t_side > 0)
        lim = (-0.3, 0.4) if other == 1 else (-0.2, 0.3)
        inside &= (p[..., other] >= lim[0]) & (p[..., other] <= lim[1])
        closer = inside & (t_side < expected)
        expected[closer] = t_side[closer]
        expected_cls[closer] = cls
    # Pixels whose rays graze an edge can go either way; compare the rest to 1 mm.
    margin = np.zeros((H, W), bool)
    for t_alt in (t_front,):
        p = o + t_alt[..., None] * d
        margin |= (np.abs(np.abs(p[..., 1] - 0.05) - 0.35) < 0.01) | (
            np.abs(np.abs(p[..., 2] - 0.05) - 0.25) < 0.01
        )
    ok = ~margin
    assert ok.sum() > 0.8 * W * H
    np.testing.assert_allclose(frame.depth[ok], expected[ok], atol=1e-3)
    np.testing.assert_array_equal(frame.semantic[ok], expected_cls[ok])
    assert frame.depth.dtype == np.float32 and frame.semantic.dtype == np.uint16
    assert frame.rgb.dtype == np.uint8 and frame.rgb.shape == (H, W, 3)


def test_class_ids_on_each_face_of_a_box():
    scene = _plane_and_box_scene()
    cam = RaycastCamera.from_hfov(scene, W, H, 60.0)
    centre = np.array([2.25, 0.05, 0.05])
    # View each face from outside along its normal: (camera offset, expected class).
    views = [
        (np.array([-1.0, 0.0, 0.0]), 6),  # front (-x)
        (np.array([0.0, -1.0, 0.0]), 4),  # -y side
        (np.array([0.0, 1.0, 0.0]), 5),  # +y side
        (np.array([0.0, 0.0, 1.0]), 3),  # top
        (np.array([0.0, 0.0, -1.0]), 2),  # bottom
    ]
    for offset, cls in views:
        pos = centre + 1.5 * offset
        fwd = -offset
        up = np.array([0.0, 0.0, 1.0]) if abs(fwd[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
        x = np.cross(fwd, up)
        x /= np.linalg.norm(x)
        y = np.cross(fwd, x)
        T = np.eye(4)
        T[:3, :3] = np.stack([x, y, fwd], axis=1)
        T[:3, 3] = pos
        frame = cam.render(T)
        assert frame.semantic[H // 2, W // 2] == cls, (offset, frame.semantic[H // 2, W // 2])
        assert frame.depth[H // 2, W // 2] == pytest.approx(1.5 - 0.25 if cls == 6 else
                                                            1.5 - (0.35 if cls in (4, 5)
                                                                   else 0.25), abs=1e-3)


def test_misses_are_inf_class_zero_background():
    scene = _plane_and_box_scene()
    cam = RaycastCamera.from_hfov(scene, W, H, 90.0, background=(1, 2, 3))
    frame = cam.render(yaw_camera_pose([0.0, 0.0, 0.0], np.pi))  # looking away from the wall
    assert np.all(np.isinf(frame.depth)) and np.all(frame.depth > 0)
    assert np.all(frame.semantic == 0)
    assert np.all(frame.rgb == [1, 2, 3])


def test_lambertian_shading_and_texture():
    scene = _plane_and_box_scene(PATTERN_PLASTER)
    cam = RaycastCamera.from_hfov(scene, 64, 48, 90.0)
    T = _look([1.0, -1.2, 0.6], 0.6, 0.3)
    frame = cam.render(T)
    lum = frame.rgb.astype(float).mean(axis=2)
    front = lum[frame.semantic == 6]
    side = lum[frame.semantic == 4]
    top = lum[frame.semantic == 3]
    assert len(front) and len(side) and len(top)
    means = sorted([front.mean(), side.mean(), top.mean()])
    assert means[-1] - means[0] > 10  # differently oriented faces shade differently
    assert lum[frame.semantic == 1].std() > 1.0  # the textured wall is not one flat colour


def test_generated_scene_render_and_intrinsics():
    scene = generate_apartment(0)
    K = intrinsics_from_hfov(W, H, np.pi / 2)
    assert K[0, 0] == pytest.approx(W / 2) and K[0, 2] == W / 2 and K[1, 2] == H / 2
    cam = RaycastCamera(scene, W, H, K)
    living = next(r for r in scene.rooms if r.name == "living_room")
    T = yaw_camera_pose([*living.box[:, :2].mean(axis=0), 1.5], 0.3)
    frame = cam.render(T)
    assert np.all(np.isfinite(frame.depth))  # closed apartment: every ray hits
    assert np.all(frame.depth > 0.05)
    assert len(np.unique(frame.semantic)) >= 3
    assert np.all(frame.semantic > 0)
    with pytest.raises(SimError):
        cam.render(np.eye(3))
    with pytest.raises(SimError):
        RaycastCamera(scene, 0, 10, K)


def _reference_frame(cam, T):
    """The camera's images the straightforward way: one ``intersect`` of all rays, then
    ``Scene.base_color`` times the Lambert factor through ``apply_pattern`` on (N, 3) arrays."""
    scene = cam.scene
    T = np.asarray(T, dtype=np.float64)
    o = T[:3, 3].astype(np.float32)
    dirs = cam._dirs_cam @ T[:3, :3].T.astype(np.float32)
    hits = scene.raycaster.intersect(o, dirs)
    hit = hits.face >= 0
    fc = np.where(hit, hits.face, 0)
    t = np.where(hit, hits.t, np.float32(0.0))
    light = (LIGHT_DIRECTION / np.linalg.norm(LIGHT_DIRECTION)).astype(np.float32)
    lam = np.abs(scene.face_normals @ light)
    shade = (cam.ambient + (1.0 - cam.ambient) * lam).astype(np.float32)
    base = scene.base_color(fc, hits.u, hits.v) * shade[fc, None]
    pts = dirs * t[:, None] + o
    col = apply_pattern(base, scene.face_pattern[fc], pts)
    rgb = (col * 255.0 + 0.5).astype(np.uint8)
    rgb[~hit] = cam.background
    sem = np.where(hit, scene.face_class[fc], 0).astype(np.uint16)
    h, w = cam.height, cam.width
    return rgb.reshape(h, w, 3), hits.t.reshape(h, w), sem.reshape(h, w)


def _mixed_pattern_scene(vertex_color=False):
    """The plane-and-box scene with every pattern kind: wall triangles rug and wood, the box
    faces cycling through all kinds; optionally with random per-vertex colours."""
    scene = _plane_and_box_scene()
    n = len(scene.faces)
    pattern = np.arange(n, dtype=np.uint8) % N_PATTERNS
    pattern[:2] = [PATTERN_RUG, PATTERN_WOOD]
    scene = dataclasses.replace(scene, face_pattern=pattern)
    if vertex_color:
        rng = np.random.default_rng(5)
        vc = rng.uniform(0.0, 1.0, scene.vertices.shape).astype(np.float32)
        scene = dataclasses.replace(scene, vertex_color=vc)
    return scene


@pytest.mark.parametrize("vertex_color", [False, True])
@pytest.mark.parametrize("size", [(32, 24), (160, 90), (256, 200)])
def test_render_equals_straightforward_shading_bit_for_bit(vertex_color, size):
    """The row-block, planar, table-driven fast path changes no bit of any image."""
    scene = _mixed_pattern_scene(vertex_color)
    w, h = size
    cam = RaycastCamera.from_hfov(scene, w, h, 90.0, background=(7, 8, 9))
    rug_pixels = 0
    for T in (
        _look([0.3, -0.2, 0.1], 0.2, 0.25),  # box and wall
        _look([1.0, -1.2, 0.6], 0.6, 0.3),  # box corner, three faces
        _look([0.0, 8.5, 0.5], 0.0, -0.1),  # past the wall's edge: misses
    ):
        frame = cam.render(T)
        rgb, depth, sem = _reference_frame(cam, T)
        np.testing.assert_array_equal(frame.rgb, rgb)
        np.testing.assert_array_equal(frame.depth, depth)
        np.testing.assert_array_equal(frame.semantic, sem)
        assert frame.rgb.flags.c_contiguous and frame.depth.flags.c_contiguous
        faces = scene.raycaster.intersect(
            T[:3, 3], cam._dirs_cam @ T[:3, :3].T.astype(np.float32)
        ).face
        rug_pixels += int(np.sum(scene.face_pattern[faces[faces >= 0]] == PATTERN_RUG))
    assert rug_pixels > 0
    assert np.isinf(frame.depth).any() and (frame.rgb == [7, 8, 9]).all(axis=-1).any()
    if w * h >= 4 * 2048:
        assert len(cam._rows) - 1 >= 2  # more than one row block was exercised


def test_map_blocks_runs_each_block_once_and_reraises():
    v = np.array([[0.0, 0, 1], [1, 0, 1], [0, 1, 1]])
    rc = Raycaster(v, np.array([[0, 1, 2]]), threads=2)
    seen, lock = [], threading.Lock()

    def fn(i):
        with lock:
            seen.append(i)
        return i * i

    assert rc.map_blocks(fn, 9) == [i * i for i in range(9)]
    assert sorted(seen) == list(range(9))

    def bad(i):
        if i == 3:
            raise ValueError("block 3")
        return i

    with pytest.raises(ValueError, match="block 3"):
        rc.map_blocks(bad, 8)
    rc.close()
    assert rc.map_blocks(fn, 3) == [0, 1, 4]
