"""ap_sim scenes: generator, free space, loaders, ground truth, layout CLI."""

from __future__ import annotations

import json
import struct
import subprocess
import sys

import numpy as np
import pytest
from scipy import ndimage

from ap_sim.errors import SimError
from ap_sim.generator import ApartmentConfig, generate_apartment
from ap_sim.ground_truth import (
    STRUCTURAL_CLASSES,
    default_spawn,
    export_objects,
    score_objects,
    test_viewpoints,
)
from ap_sim.loaders import load_scene, read_ply
from ap_sim.scene import PATTERN_PLASTER, PATTERN_RUG, apply_pattern


@pytest.fixture(scope="module")
def apartment():
    return generate_apartment(0)


def test_cores_do_not_import_rclpy():
    code = (
        "import sys, ap_sim.scene, ap_sim.generator, ap_sim.loaders, ap_sim.camera, "
        "ap_sim.flight, ap_sim.ground_truth, ap_sim.show_scene; "
        "sys.exit(1 if 'rclpy' in sys.modules else 0)"
    )
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


def test_generator_is_deterministic_by_seed():
    a, b, c = generate_apartment(3), generate_apartment(3), generate_apartment(4)
    np.testing.assert_array_equal(a.vertices, b.vertices)
    np.testing.assert_array_equal(a.faces, b.faces)
    np.testing.assert_array_equal(a.face_object, b.face_object)
    np.testing.assert_array_equal(a.face_color, b.face_color)
    assert [o.name for o in a.objects] == [o.name for o in b.objects]
    assert a.vertices.shape != c.vertices.shape or not np.allclose(a.vertices, c.vertices)


@pytest.mark.parametrize("seed", [0, 1, 7])
def test_generated_apartment_meets_the_spec(seed):
    s = generate_apartment(seed)
    names = [r.name for r in s.rooms]
    assert "hallway" in names and len(names) >= 5
    objects = [o for o in s.objects if o.class_name not in STRUCTURAL_CLASSES]
    assert len(objects) >= 25
    assert len({o.class_id for o in objects}) >= 15
    ceiling = s.bounds[1, 2]
    assert 2.5 <= ceiling <= 3.0
    assert 8.0 <= s.bounds[1, 0] - s.bounds[0, 0] <= 11.0
    assert len(s.faces) < 5000
    # Things at heights a camera at 1.5 m sees: on the floor and on tables.
    low = [o for o in objects if o.aabb[1, 2] < 1.2]
    assert len(low) >= 15


@pytest.mark.slow
def test_doorway_widths_follow_the_config():
    cfg = ApartmentConfig(door_width_min=0.9, door_width_max=0.9)
    s = generate_apartment(2, cfg)
    fs = s.free_space(1.0, 0.02, 0.02)  # a thin probe: wall interiors must still be solid
    # A horizontal scan along the hallway's north wall line finds the door gaps.
    hall = next(r for r in s.rooms if r.name == "hallway")
    row = fs.world_to_cell([0.0, hall.box[1, 1]])[0]
    line = fs.free[row]
    edges = np.flatnonzero(np.diff(line.astype(int)))
    runs = [(b - a) * fs.resolution for a, b in zip(edges[::2], edges[1::2], strict=False)]
    door_runs = [r for r in runs if r < 1.5]
    assert door_runs, "no doorway found along the hallway wall"
    for r in door_runs:  # gap minus the 2 cm probe sphere on both sides
        assert r == pytest.approx(0.9 - 0.04, abs=0.05)


def test_config_validation_names_the_field():
    with pytest.raises(SimError, match="door widths"):
        ApartmentConfig(door_width_min=1.5, door_width_max=1.0)
    with pytest.raises(SimError, match="ceiling"):
        ApartmentConfig(ceiling_min=3.2, ceiling_max=3.0)


@pytest.mark.parametrize("seed", [0, 5])
def test_every_room_reachable_at_flight_height(seed):
    s = generate_apartment(seed)
    fs = s.free_space(1.5, 0.05, 0.2)
    labels, _ = ndimage.label(fs.free)
    comps = []
    for room in s.rooms:
        lo = fs.world_to_cell(room.box[0, :2])
        hi = fs.world_to_cell(room.box[1, :2])
        sub = labels[lo[0] : hi[0], lo[1] : hi[1]]
        ids = set(np.unique(sub[sub > 0]).tolist())
        assert ids, f"room {room.name} has no free space at 1.5 m"
        comps.append(ids)
    # One component spans every room.
    common = set.intersection(*comps)
    assert common, "rooms are not connected through doorways at 1.5 m"


def test_free_space_excludes_obstacles_and_solid_interiors(apartment):
    fs = apartment.free_space(1.5, 0.05, 0.2)
    centers = fs.cell_centers()
    d = apartment.distance.distance(centers[fs.free])
    assert np.all(d > 0.2)
    tall = [o for o in apartment.objects if o.class_name in ("wardrobe", "fridge", "shelf")]
    assert tall
    for o in tall:
        c = fs.world_to_cell(o.centroid[:2])
        assert not fs.free[c[0], c[1]], o.name
    # Outside the exterior walls nothing is free.
    assert not fs.free[0].any() and not fs.free[:, 0].any()


def test_mesh_distance_is_exact_for_a_plane():
    s = generate_apartment(0)
    # The floor is the plane z = 0: points 3..30 cm above open floor in the living room.
    room = next(r for r in s.rooms if r.name == "hallway")
    xy = room.box[:, :2].mean(axis=0)
    heights = np.array([0.03, 0.1, 0.2, 0.3])
    pts = np.column_stack([np.full(4, xy[0]), np.full(4, xy[1]), heights])
    d = s.distance.distance(pts)
    np.testing.assert_allclose(d, heights, atol=1e-9)


def test_patterns_vary_at_centimetre_scale():
    base = np.full((200, 3), 0.6, np.float32)
    x = np.linspace(0.0, 0.2, 200)
    pts = np.column_stack([x, np.zeros(200), np.full(200, 1.0)])
    for kind in (PATTERN_PLASTER, PATTERN_RUG):
        col = apply_pattern(base, np.full(200, kind), pts)
        assert col.std() > 0.01
        np.testing.assert_array_equal(col, apply_pattern(base, np.full(200, kind), pts))


def _write_replica(directory, binary=True):
    """A 2-object Replica-format scene: a floor quad (object 0, class 1) and a box (object 5,
    class 3) as quads with per-face object ids and vertex colours."""
    floor = [(0, 0, 0), (4, 0, 0), (4, 3, 0), (0, 3, 0)]
    lo, hi = np.array([1.0, 1.0, 0.0]), np.array([2.0, 1.5, 0.8])
    box = [(x, y, z) for z in (lo[2], hi[2]) for y in (lo[1], hi[1]) for x in (lo[0], hi[0])]
    verts = floor + box
    colors = [(200, 10, 10)] * 4 + [(10, 200, 10)] * 8
    b = 4
    box_quads = [
        (b + 0, b + 2, b + 3, b + 1), (b + 4, b + 5, b + 7, b + 6), (b + 0, b + 1, b + 5, b + 4),
        (b + 2, b + 6, b + 7, b + 3), (b + 0, b + 4, b + 6, b + 2), (b + 1, b + 3, b + 7, b + 5),
    ]
    quads = [(0, 1, 2, 3)] + box_quads
    obj = [0] + [5] * 6
    header = (
        "ply\nformat {} 1.0\ncomment written by the test\nelement vertex {}\n"
        "property float x\nproperty float y\nproperty float z\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\n"
        "element face {}\nproperty list uchar int vertex_indices\nproperty int object_id\n"
        "end_header\n"
    ).format("binary_little_endian" if binary else "ascii", len(verts), len(quads))
    path = directory / "mesh_semantic.ply"
    with open(path, "wb") as f:
        f.write(header.encode())
        if binary:
            for v, c in zip(verts, colors, strict=True):
                f.write(struct.pack("<fffBBB", *v, *c))
            for q, o in zip(quads, obj, strict=True):
                f.write(struct.pack("<B4ii", 4, *q, o))
        else:
            for v, c in zip(verts, colors, strict=True):
                f.write((" ".join(f"{x:g}" for x in v) + " {} {} {}\n".format(*c)).encode())
            for q, o in zip(quads, obj, strict=True):
                f.write(("4 " + " ".join(str(i) for i in (*q, o)) + "\n").encode())
    info = {
        "classes": [{"id": 1, "name": "floor"}, {"id": 3, "name": "box"}],
        "objects": [
            {"id": 0, "class_id": 1, "class_name": "floor"},
            {"id": 5, "class_id": 3, "class_name": "box"},
        ],
    }
    (directory / "info_semantic.json").write_text(json.dumps(info))
    return lo, hi


@pytest.mark.parametrize("binary", [True, False])
def test_replica_loader_round_trip(tmp_path, binary):
    lo, hi = _write_replica(tmp_path, binary)
    s = load_scene(str(tmp_path))
    assert len(s.faces) == 14  # 7 quads -> 14 triangles
    assert s.class_names[0] == "none" and s.class_names[1] == "floor"
    assert s.class_names[3] == "box"
    box = s.object_by_id(5)
    assert box.class_id == 3 and box.class_name == "box"
    np.testing.assert_allclose(box.aabb, np.stack([lo, hi]), atol=1e-6)
    np.testing.assert_allclose(box.centroid, (lo + hi) / 2, atol=1e-6)
    assert (s.face_class == 3).sum() == 12 and (s.face_class == 1).sum() == 2
    np.testing.assert_allclose(s.vertex_color[0], [200 / 255, 10 / 255, 10 / 255], atol=1e-6)
    # habitat/ layout and the mesh file itself load too.
    sub = tmp_path / "scene" / "habitat"
    sub.mkdir(parents=True)
    _write_replica(sub, binary)
    assert len(load_scene(tmp_path / "scene").faces) == 14
    assert len(load_scene(tmp_path / "mesh_semantic.ply").faces) == 14


def test_replica_loader_errors_name_what_is_expected(tmp_path):
    with pytest.raises(SimError, match="info_semantic.json"):
        (tmp_path / "mesh_semantic.ply").write_bytes(b"ply\nformat ascii 1.0\nend_header\n")
        load_scene(tmp_path)
    _write_replica(tmp_path)
    text = (tmp_path / "mesh_semantic.ply").read_bytes()
    (tmp_path / "mesh_semantic.ply").write_bytes(text.replace(b"object_id", b"segment_id"))
    with pytest.raises(SimError, match="no face property 'object_id'"):
        load_scene(tmp_path)
    (tmp_path / "mesh_semantic.ply").write_bytes(text[: len(text) // 2])
    with pytest.raises(SimError, match="truncated"):
        load_scene(tmp_path)
    (tmp_path / "info_semantic.json").write_text("{not json")
    (tmp_path / "mesh_semantic.ply").write_bytes(text)
    with pytest.raises(SimError, match="info_semantic.json"):
        load_scene(tmp_path)
    with pytest.raises(SimError, match="does not exist"):
        load_scene(tmp_path / "missing.glb")


def test_read_ply_mixed_polygons(tmp_path):
    p = tmp_path / "m.ply"
    body = b"".join(
        [struct.pack("<fff", *v) for v in [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)]]
        + [struct.pack("<B3i", 3, 0, 1, 2), struct.pack("<B4i", 4, 0, 1, 2, 3)]
    )
    p.write_bytes(
        b"ply\nformat binary_little_endian 1.0\nelement vertex 4\nproperty float x\n"
        b"property float y\nproperty float z\nelement face 2\n"
        b"property list uchar int vertex_indices\nend_header\n" + body
    )
    ply = read_ply(p)
    faces = ply["face"].data["vertex_indices"]
    assert [list(f) for f in faces] == [[0, 1, 2], [0, 1, 2, 3]]


def test_generic_mesh_with_class_map(tmp_path):
    import trimesh

    scene = trimesh.Scene()
    floor = trimesh.creation.box(extents=(4, 4, 0.02))
    floor.apply_translation([0, 0, -0.01])
    chair = trimesh.creation.box(extents=(0.5, 0.5, 0.9))
    chair.apply_translation([1.0, 0.5, 0.45])
    scene.add_geometry(floor, node_name="Floor", geom_name="g_floor")
    scene.add_geometry(chair, node_name="Chair.001", geom_name="g_chair")
    path = tmp_path / "room.glb"
    scene.export(path)
    s = load_scene(path, class_map={"chair*": "chair", "floor": "floor"})
    assert set(s.class_names) == {"none", "chair", "floor"}
    chair_obj = next(o for o in s.objects if o.class_name == "chair")
    np.testing.assert_allclose(chair_obj.centroid, [1.0, 0.5, 0.45], atol=1e-6)
    default = load_scene(path)
    assert "chair" in default.class_names


def test_load_scene_by_seed():
    a = load_scene("4")
    b = load_scene(4)
    np.testing.assert_array_equal(a.vertices, b.vertices)


def test_score_objects_one_to_one(apartment):
    gt = [o for o in apartment.objects if o.class_name not in STRUCTURAL_CLASSES]
    a, b = gt[0], gt[1]
    dets = [
        (a.class_id, a.centroid + [0.1, 0.0, 0.0]),
        (a.class_id, a.centroid + [0.2, 0.0, 0.0]),  # duplicate: a false positive
        ((b.class_id % (len(apartment.class_names) - 1)) + 1, b.centroid),  # wrong class
        (b.class_id, b.centroid + [0.0, 0.6, 0.0]),  # too far
    ]
    score = score_objects(dets, apartment, radius=0.5)
    assert score.found == (a.id,)
    assert score.matches[0].object_id == a.id and score.matches[0].detection == 0
    assert score.matches[0].distance == pytest.approx(0.1)
    assert score.false_positives == (1, 2, 3)
    assert len(score.missed) == len(gt) - 1 and a.id not in score.missed
    perfect = score_objects([(o.class_id, o.centroid) for o in gt], apartment)
    assert len(perfect.found) == len(gt) and not perfect.missed and not perfect.false_positives
    with pytest.raises(SimError):
        score_objects([(1, [0.0, np.nan, 0.0])], apartment)


def _two_chairs():
    import trimesh

    from ap_sim.scene import Scene, make_object

    a = trimesh.creation.box(extents=(0.2, 0.2, 0.2))
    b = a.copy()
    b.apply_translation([0.6, 0.0, 0.0])
    verts = np.concatenate([a.vertices, b.vertices])
    faces = np.concatenate([a.faces, b.faces + 8]).astype(np.int32)
    face_obj = np.repeat([1, 2], 12).astype(np.int32)
    names = ("none", "chair")
    objects = tuple(make_object(i, 1, names, f"chair_{i}", verts[faces[face_obj == i].ravel()])
                    for i in (1, 2))
    return Scene(verts, faces, face_obj, objects, names, np.full((24, 3), 0.5, np.float32),
                 np.zeros(24, np.uint8))


def test_score_objects_assignment_is_optimal_not_greedy():
    scene = _two_chairs()
    # d0 is nearest chair 1 but also within 0.5 m of chair 2; d1 only reaches chair 1.
    dets = [(1, [0.2, 0.0, 0.0]), (1, [-0.25, 0.0, 0.0])]
    res = score_objects(dets, scene, radius=0.5)
    assert res.found == (1, 2) and not res.false_positives and not res.missed
    assert {(m.detection, m.object_id) for m in res.matches} == {(0, 2), (1, 1)}


def test_test_viewpoints_four_per_room(apartment):
    views = test_viewpoints(apartment, 1.5)
    assert views.poses.shape == (4 * len(apartment.rooms), 4, 4)
    assert all(views.rooms.count(r.name) == 4 for r in apartment.rooms)
    assert np.allclose(views.poses[:, 2, 3], 1.5)
    d = apartment.distance.distance(views.poses[:, :3, 3])
    assert np.all(d > 0.2)
    for T in views.poses:
        R = T[:3, :3]
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert abs(R[2, 2]) < 1e-12  # level: optical axis horizontal


def test_default_spawn_is_free(apartment):
    p = default_spawn(apartment, 1.5, 0.45)
    assert apartment.distance.distance(p[None])[0] > 0.45
    living = next(r for r in apartment.rooms if r.name == "living_room")
    assert np.all(p[:2] >= living.box[0, :2]) and np.all(p[:2] <= living.box[1, :2])


def test_show_scene_cli_writes_png_and_objects(tmp_path):
    from ap_sim.show_scene import main

    out, objs = tmp_path / "layout.png", tmp_path / "objects.json"
    assert main(["--scene", "0", "--out", str(out), "--objects", str(objs)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    table = json.loads(objs.read_text())
    assert len(table["objects"]) == len(generate_apartment(0).objects)
    assert main(["--scene", str(tmp_path / "nope"), "--out", str(out)]) == 2
    assert export_objects(generate_apartment(0), tmp_path / "o.json").exists()


@pytest.mark.parametrize("size", [6.0, 7.0])
def test_small_apartments_generate(size):
    # Rooms of a 6-7 m apartment are too small for some furniture along some walls; the
    # generator must skip those walls (it used to draw from an empty interval and raise).
    for seed in range(3):
        scene = generate_apartment(seed, ApartmentConfig(width=size, depth=size))
        lo, hi = scene.bounds
        assert hi[0] - lo[0] <= size + 0.5 and len(scene.objects) > 5
