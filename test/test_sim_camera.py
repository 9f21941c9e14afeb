"""ap_sim camera: depth against analytic geometry, classes on the right faces, colour."""

from __future__ import annotations

import numpy as np
import pytest

from ap_sim.camera import RaycastCamera, intrinsics_from_hfov
from ap_sim.errors import SimError
from ap_sim.generator import generate_apartment
from ap_sim.ground_truth import yaw_camera_pose
from ap_sim.scene import PATTERN_FLAT, PATTERN_PLASTER, Scene, make_object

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
