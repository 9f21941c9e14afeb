"""Write the crashing inputs found while fuzzing to test/data/fuzz/ (run from the repo root)."""
# ruff: noqa  (a one-off generator of the byte strings below, kept for the record)
import io, json, struct, sys
from pathlib import Path
sys.path.insert(0, "test")
import numpy as np, torch
import fuzz_targets as ft
out = Path("test/data/fuzz")
(out / "ply").mkdir(parents=True, exist_ok=True)
H = b"ply\nformat binary_little_endian 1.0\n"
ply = {
  # hang: a list count of -1 made np.frombuffer read the whole rest and not advance, 10^12 times
  "negative_list_count_hang.ply": H + b"element face 1000000000000\nproperty list char char vertex_indices\nend_header\n" + b"\x00" + b"\xff" * 63,
  # the same with 60 rows: rows of -1 items re-read the same byte and gave garbage
  "negative_list_count.ply": H + b"element face 60\nproperty list char char vertex_indices\nend_header\n" + b"\x00" + b"\xff" * 63,
  "element_count_not_a_number.ply": H + b"element vertex x\nproperty float x\nend_header\n",
  "repeated_property.ply": H + b"element vertex 1\nproperty uchar red\nproperty uchar red\nend_header\n\x01\x02",
  "no_newline_after_end_header.ply": H + b"element vertex 0\nend_header",
  "ascii_value_out_of_range.ply": b"ply\nformat ascii 1.0\nelement vertex 1\nproperty uchar red\nend_header\n300\n",
  "format_without_name.ply": b"ply\nformat\nend_header\n",
  "face_indices_scalar.ply": b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty int vertex_indices\nproperty int object_id\nend_header\n0 0 0\n1 0 0\n0 1 0\n0 1\n",
}
for k, v in ply.items():
    (out / "ply" / k).write_bytes(v)
(out / "info_semantic").mkdir(exist_ok=True)
info = {
  # hang / out of memory: the class-name table had one entry per id up to 10^12
  "class_id_1e12_hang.json": json.dumps({"objects": [{"id": 1, "class_id": 10**12, "class_name": "chair"}], "classes": []}),
  "object_id_2pow63.json": json.dumps({"objects": [{"id": 2**63, "class_id": 1}], "classes": []}),
  "id_infinity.json": '{"objects": [{"id": 1e999, "class_id": 1}], "classes": []}',
  "nested_5000.json": "[" * 5000,
}
for k, v in info.items():
    (out / "info_semantic" / k).write_text(v)
(out / "rooms").mkdir(exist_ok=True)
(out / "rooms" / "nested_5000.json").write_text("[" * 5000)
(out / "rooms" / "nan_box.json").write_text('[{"name": "a", "box": [[0, 0, 0], [NaN, 1, 1]]}]')
# GLB whose faces index past its vertices (IndexError in load_mesh)
import trimesh
m = trimesh.Trimesh(vertices=np.eye(3), faces=[[0, 1, 2], [0, 1, 1100]], process=False, validate=False)
glb = trimesh.Scene({"Chair.001": m}).export(file_type="glb")
(out / "glb").mkdir(exist_ok=True)
(out / "glb" / "face_index_out_of_range.glb").write_bytes(glb)
# MCAP whose chunk record claims 2^40 bytes: rosbags asked for them (MemoryError)
seed = bytearray(ft._bag_seed())
pos = 8
while seed[pos] != 0x06:
    pos += 9 + struct.unpack_from("<Q", seed, pos + 1)[0]
struct.pack_into("<Q", seed, pos + 1, 2**40)
(out / "bag").mkdir(exist_ok=True)
(out / "bag" / "chunk_length_2pow40.mcap").write_bytes(bytes(seed))
# trajectories (validate_states / plan_flight): MemoryError, ValueError, ZeroDivisionError
(out / "trajectory").mkdir(exist_ok=True)
for name, t_end, v in (("duration_2pow31_s_memoryerror", 2.0**31, 0.0),
                       ("duration_1e300_s_valueerror", 1e300, 0.0),
                       ("speed_1e200_zerodivision", 1.0, 1e200)):
    (out / "trajectory" / f"{name}.json").write_text(json.dumps(
        {"t": [0.0, t_end], "velocity": [[v, v, v]] * 2}))
# messages (ap_msgs_py)
(out / "msgs").mkdir(exist_ok=True)
(out / "msgs" / "cloud_count_2pow31.json").write_text(json.dumps({"type": "PointCloud2",
    "fields": [{"name": "x", "offset": 0, "datatype": 1, "count": 2**31}], "point_step": 2**32 - 1}))
(out / "msgs" / "cloud_offset_2pow31.json").write_text(json.dumps({"type": "PointCloud2",
    "fields": [{"name": "x", "offset": 2**31, "datatype": 1, "count": 1}], "point_step": 2**32 - 1}))
(out / "msgs" / "pose_quaternion_1e300.json").write_text(json.dumps({"type": "Pose",
    "orientation": [1e300, 0.0, 0.0, 1.0]}))
(out / "msgs" / "grid_orientation_nan.json").write_text('{"type": "OccupancyGrid", "orientation": [0.0, 0.0, 0.0, NaN]}')
# checkpoints: torch files of plain containers with the wrong types
(out / "checkpoint").mkdir(exist_ok=True)
for name, state in (("format_tensor.pt", {"format": torch.zeros(2)}),
                    ("config_float.pt", {"format": 2, "config": 1.5}),
                    ("config_bad_field_type.pt", {"format": 2, "config": {"num_classes": [1, 2]}}),
                    ("ensemble_a_list.pt", "SEED:keyframes")):
    if isinstance(state, str):
        from ap_mapper.checkpoint import _config_to_primitive
        state = {"format": 2, "config": _config_to_primitive(ft._trainer().cfg),
                 "ensemble": [], "counters": {"steps": [1]}}
    torch.save(state, out / "checkpoint" / name)
for p in sorted(out.rglob("*")):
    if p.is_file(): print(p, p.stat().st_size)
