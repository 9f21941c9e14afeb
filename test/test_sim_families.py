"""ap_sim scene families: spec parsing, determinism, structure, connectivity, ground truth."""

from __future__ import annotations

import hashlib
import subprocess
import sys

import numpy as np
import pytest
from scipy import ndimage

from ap_sim.camera import RaycastCamera
from ap_sim.errors import SimError
from ap_sim.families import (
    FAMILIES,
    LoftConfig,
    OfficeConfig,
    RingConfig,
    generate_scene,
)
from ap_sim.floorplan import FloorPlan, build_structure
from ap_sim.generator import ApartmentConfig, generate_apartment
from ap_sim.ground_truth import STRUCTURAL_CLASSES, default_spawn, test_viewpoints
from ap_sim.loaders import load_scene, parse_family_spec

NEW_FAMILIES = tuple(f for f in FAMILIES if f != "apartment")

BODY = 0.12 + 0.25
"""The default profile's collision radius plus the planner's obstacle inflation, metres."""


def _fingerprint(scene) -> str:
    h = hashlib.sha256()
    for a in (scene.vertices, scene.faces, scene.face_object, scene.face_color,
              scene.face_pattern):
        h.update(np.ascontiguousarray(a).tobytes())
    for o in scene.objects:
        h.update(f"{o.id}|{o.class_id}|{o.name}|".encode())
    for r in scene.rooms:
        h.update(r.name.encode())
        h.update(np.asarray(r.box, np.float64).tobytes())
    return h.hexdigest()


# Recorded from generate_apartment before the scene families were added.
_APARTMENT_FINGERPRINTS = {
    (0, None): "aba7561b7e0c4da21c73679901940e1f0b3892eab66a15c0398ca5dc18a1d4ca",
    (3, None): "794afddef3d885e15b3337203f9c1ece0bd4aaf0a1adc80633fe7450c8169104",
    (7, None): "2555e54877c75fece395334b0f5f9fab5db8dbc404fb67f40da51ce0d9056a80",
    (2, (8.0, 7.0)): "195b91cde8e4239247e51b64e189052f29701f7c842c4f76c585865403bbcd57",
}


@pytest.mark.parametrize(("seed", "size"), list(_APARTMENT_FINGERPRINTS))
def test_apartment_is_bit_identical_to_before(seed, size):
    cfg = None if size is None else ApartmentConfig(width=size[0], depth=size[1])
    assert _fingerprint(generate_apartment(seed, cfg)) == _APARTMENT_FINGERPRINTS[seed, size]


def test_integer_specs_are_the_apartment():
    ref = _fingerprint(generate_apartment(3))
    for spec in (3, "3", "apartment:3", "Apartment:3", " apartment:3 "):
        assert _fingerprint(load_scene(spec)) == ref, spec
    assert _fingerprint(generate_scene("apartment", 3)) == ref
    assert load_scene("apartment").name == "apartment_0"


def test_family_specs_parse():
    assert parse_family_spec("4") == ("apartment", 4)
    assert parse_family_spec("office:12") == ("office", 12)
    assert parse_family_spec("LOFT:1") == ("loft", 1)
    assert parse_family_spec("ring") == ("ring", 0)
    for path_like in ("scenes/room.glb", "C:\\scenes\\room.glb", "C:/x.ply", "room.ply",
                      "not_a_family", "./office:1"):
        assert parse_family_spec(path_like) is None, path_like


def test_unknown_family_is_refused_naming_the_families():
    with pytest.raises(SimError) as err:
        load_scene("castle:3")
    for family in FAMILIES:
        assert family in str(err.value)
    assert "castle" in str(err.value)
    with pytest.raises(SimError, match="office, loft, ring"):
        generate_scene("castle", 0)


def test_bad_seed_is_refused():
    for spec in ("office:x", "office:-1", "office:1.5", "office:"):
        with pytest.raises(SimError, match="non-negative integer"):
            load_scene(spec)
    with pytest.raises(SimError, match=">= 0"):
        generate_scene("ring", -2)


def test_paths_are_not_misparsed(tmp_path):
    import trimesh

    # An existing file whose name looks like family:seed loads as a file.
    path = tmp_path / "office:1.obj"
    trimesh.creation.box(extents=(1.0, 1.0, 1.0)).export(path)
    assert len(load_scene(str(path)).faces) == 12
    # A Windows-style path that does not exist is a missing file, not a family.
    with pytest.raises(SimError, match="does not exist"):
        load_scene("C:\\scenes\\room.glb")
    with pytest.raises(SimError, match="does not exist"):
        load_scene(str(tmp_path / "loft:2"))


def test_config_must_match_the_family():
    with pytest.raises(SimError, match="OfficeConfig"):
        generate_scene("office", 0, ApartmentConfig())
    with pytest.raises(SimError, match="door widths"):
        OfficeConfig(door_width_min=0.7)
    with pytest.raises(SimError, match="office width"):
        OfficeConfig(width_min=20.0, width_max=15.0)
    with pytest.raises(SimError, match="divider_height"):
        LoftConfig(divider_height=2.8)
    with pytest.raises(SimError, match="cell size"):
        RingConfig(cell_min=2.0)
    scene = generate_scene("office", 1, OfficeConfig(width_min=20.0, width_max=20.0))
    assert scene.bounds[1, 0] - scene.bounds[0, 0] == pytest.approx(20.1)


@pytest.mark.parametrize("family", NEW_FAMILIES)
def test_family_is_deterministic_by_seed(family):
    a, b = load_scene(f"{family}:5"), generate_scene(family, 5)
    assert _fingerprint(a) == _fingerprint(b)
    assert a.name == f"{family}_5"
    c = generate_scene(family, 6)
    assert _fingerprint(c) != _fingerprint(a)


@pytest.mark.parametrize("family", NEW_FAMILIES)
def test_family_has_many_objects_of_many_classes(family):
    for seed in range(6):
        s = generate_scene(family, seed)
        objects = [o for o in s.objects if o.class_name not in STRUCTURAL_CLASSES]
        assert len(objects) >= 25, (seed, len(objects))
        assert len({o.class_id for o in objects}) >= 15, seed
        assert len([o for o in objects if o.aabb[1, 2] < 1.2]) >= 15  # seen from 1.5 m
        assert len(s.rooms) >= 5
        assert len(s.faces) < 8000
        # Every object lies inside the building, between floor and ceiling.
        lo, hi = s.bounds
        for o in objects:
            assert np.all(o.aabb[0] >= lo - 1e-9) and np.all(o.aabb[1] <= hi + 1e-9), o.name


def test_families_differ_in_size_and_layout():
    sizes = {}
    for family in FAMILIES:
        s = generate_scene(family, 0)
        sizes[family] = s.bounds[1, :2] - s.bounds[0, :2]
    assert sizes["office"][0] > 14.0  # long corridor
    assert sizes["loft"][0] > 11.0 and generate_scene("loft", 0).bounds[1, 2] >= 3.0
    rooms = {f: {r.name for r in generate_scene(f, 0).rooms} for f in NEW_FAMILIES}
    assert {"corridor", "corridor_branch"} <= rooms["office"]
    assert {"living_area", "kitchen_area", "dining_area", "bedroom", "bathroom"} == rooms["loft"]
    assert len(rooms["ring"]) in (8, 9)


# Office and ring scenes take seconds each (free space of a large plan): the slow tier; loft
# keeps the checks in the fast one.
@pytest.fixture(scope="module",
                params=[pytest.param((f, s), id=f"{f}:{s}",
                                     marks=[pytest.mark.slow] if f != "loft" else [])
                        for f in NEW_FAMILIES for s in (0, 1)])
def scene_and_space(request):
    family, seed = request.param
    scene = generate_scene(family, seed)
    return scene, scene.free_space(1.5, 0.05, BODY)


def test_every_room_reachable_from_the_spawn_at_flight_height(scene_and_space):
    scene, fs = scene_and_space
    spawn = default_spawn(scene, 1.5, BODY)
    labels, _ = ndimage.label(fs.free)
    row, col = fs.world_to_cell(spawn)
    reach = labels == labels[row, col]
    assert labels[row, col] > 0
    # Practically all free space is one piece (a few cells may hide behind furniture).
    assert reach.sum() >= 0.99 * fs.free.sum()
    for room in scene.rooms:
        lo = fs.world_to_cell(room.box[0, :2])
        hi = fs.world_to_cell(room.box[1, :2])
        assert reach[lo[0]:hi[0], lo[1]:hi[1]].sum() * fs.resolution**2 > 0.5, room.name
    # Closed: nothing outside the exterior walls is free.
    assert not fs.free[0].any() and not fs.free[-1].any()
    assert not fs.free[:, 0].any() and not fs.free[:, -1].any()


def test_test_viewpoints_in_free_space_and_closed_scene(scene_and_space):
    scene, _ = scene_and_space
    views = test_viewpoints(scene, 1.5)
    assert views.poses.shape == (4 * len(scene.rooms), 4, 4)
    assert all(views.rooms.count(r.name) == 4 for r in scene.rooms)
    d = scene.distance.distance(views.poses[:, :3, 3])
    assert np.all(d > 0.2)
    for T, name in zip(views.poses, views.rooms, strict=True):
        box = next(r.box for r in scene.rooms if r.name == name)
        assert np.all(T[:2, 3] >= box[0, :2]) and np.all(T[:2, 3] <= box[1, :2])
    # Walls all round, floor and ceiling: every ray from every test view hits something.
    cam = RaycastCamera.from_hfov(scene, 64, 48, 90.0)
    for T in views.poses:
        assert np.isfinite(cam.render(T).depth).all()


def _two_rooms(width: float):
    from ap_sim.building import MeshBuilder

    rng = np.random.default_rng(0)
    plan = FloorPlan(6.0, 4.0)
    plan.add_room("a", "bedroom", (0.0, 0.0), (3.0, 4.0))
    plan.add_room("b", "study", (3.0, 0.0), (6.0, 4.0))
    plan.connect("a", "b", width, rng, where=0.5)
    b = MeshBuilder(rng)
    structure = build_structure(b, rng, plan, 2.6, 2.1, 0.1, {})
    return b.build(structure.rooms, "two_rooms"), structure


def test_floor_plan_doorway_has_its_width():
    scene, structure = _two_rooms(0.9)
    fs = scene.free_space(1.0, 0.02, 0.02)
    col = fs.world_to_cell([3.0, 0.0])[1]
    line = fs.free[:, col]
    edges = np.flatnonzero(np.diff(line.astype(int)))
    assert len(edges) == 2
    assert (edges[1] - edges[0]) * fs.resolution == pytest.approx(0.9 - 0.04, abs=0.03)
    # Furniture keeps 1.1 m clear in front of the doorway on both sides.
    lo, hi = structure.keepout[0]
    assert lo[0] == pytest.approx(1.9) and hi[0] == pytest.approx(4.1)


def test_floor_plan_errors():
    rng = np.random.default_rng(0)
    plan = FloorPlan(6.0, 4.0)
    plan.add_room("a", "bedroom", (0.0, 0.0), (3.0, 4.0))
    plan.add_room("c", "study", (4.0, 0.0), (6.0, 4.0))
    with pytest.raises(SimError, match="share no wall"):
        plan.connect("a", "c", 0.9, rng)
    plan.add_room("d", "study", (2.0, 1.0), (3.5, 3.0))
    with pytest.raises(SimError, match="overlap"):
        plan.boundaries()
    p2 = FloorPlan(2.0, 4.0)
    p2.add_room("a", "bedroom", (0.0, 0.0), (2.0, 2.0))
    p2.add_room("b", "bedroom", (0.0, 2.0), (2.0, 4.0))
    with pytest.raises(SimError, match="too short"):
        p2.connect("a", "b", 1.5, rng)
    with pytest.raises(SimError, match="smaller than 1 x 1 m"):
        p2.add_room("e", "bedroom", (3.0, 0.0), (3.5, 2.0))


@pytest.mark.slow
def test_show_scene_draws_a_family(tmp_path):
    from ap_sim.show_scene import main

    out = tmp_path / "ring.png"
    assert main(["--scene", "ring:2", "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["--scene", "castle:1", "--out", str(out)]) == 2


def test_family_modules_do_not_import_rclpy():
    code = (
        "import sys, ap_sim.building, ap_sim.floorplan, ap_sim.families; "
        "sys.exit(1 if 'rclpy' in sys.modules else 0)"
    )
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


@pytest.mark.ros
def test_sim_node_takes_a_family_spec_and_refuses_an_unknown_one(ros_ctx):
    from ap_msgs_py.environment import ConfigError
    from ap_msgs_py.runtime import parameters_from_dict
    from ap_sim.node import SimNode

    context, _ = ros_ctx
    with pytest.raises(ConfigError, match="the families are apartment, office, loft, ring"):
        SimNode(context=context, parameter_overrides=parameters_from_dict({"scene": "castle:1"}))
    sim = SimNode(context=context, parameter_overrides=parameters_from_dict(
        {"scene": "loft:1", "width": 32, "height": 24, "wait_for_node": ""}))
    try:
        assert sim.scene.name == "loft_1"
        assert sim.scene.distance.distance(sim.position[None])[0] > 0.2
    finally:
        sim.close()
        sim.destroy_node()
