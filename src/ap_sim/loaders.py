"""Scene loading: generated scenes, Replica-format directories and generic meshes.

``load_scene(spec)`` takes

- an int, or a string of digits: the seed of a generated apartment;
- ``"family:seed"`` (``"office:3"``) or a bare family name (seed 0): a generated scene of one
  of ``ap_sim.families.FAMILIES`` (``"apartment:3"`` is the same as ``"3"``);
- a directory: a Replica-format scene, ``mesh_semantic.ply`` (vertex colours, per-face
  ``object_id``) with ``info_semantic.json`` (objects with class ids; class names), either in
  the directory itself or in its ``habitat/`` subdirectory, plus an optional ``rooms.json``
  (``[{"name": ..., "box": [[x0, y0, z0], [x1, y1, z1]]}, ...]``);
- a file: a ``mesh_semantic.ply`` (its ``info_semantic.json`` beside it), or any mesh trimesh
  reads (PLY, OBJ, GLB/GLTF), whose mesh/node names map to classes.

A path that exists always wins over a family spec, so a file or directory whose name holds a
colon still loads.

PLY files are read by the small parser below (ASCII and binary, both endiannesses,
polygon faces triangulated as fans), so no extra package is needed.
"""

from __future__ import annotations

import fnmatch
import json
import re
from collections.abc import Mapping
from pathlib import Path
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from ap_sim.errors import SimError
from ap_sim.families import FAMILIES, FamilyConfig, family_names, generate_scene
from ap_sim.scene import (
    PATTERN_FLAT,
    PATTERN_PLASTER,
    Room,
    Scene,
    make_object,
)

_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}

MAX_SEMANTIC_ID = 65535
"""Largest object or class id of a Replica scene (class ids are stored as uint16)."""

_MESH_SUFFIXES = (".ply", ".obj", ".glb", ".gltf", ".off", ".stl")

_SPEC_HELP = (
    "expected a generator seed (digits), family:seed for a generated scene of one of the "
    f"families {', '.join(FAMILIES)}, a Replica-format scene directory holding "
    "mesh_semantic.ply and info_semantic.json, or a mesh file (.ply, .obj, .glb, .gltf)"
)

_FAMILY_SPEC = re.compile(r"(?P<family>[A-Za-z][A-Za-z0-9_\-]+)(?::(?P<seed>[^/\\]*))?")
"""``family`` or ``family:seed``: a name of two or more characters (so a drive letter such as
``C:`` is never one) and a seed holding no path separator."""


class PlyProperty(NamedTuple):
    """One property of a PLY element.

    Attributes:
        name: property name.
        dtype: numpy type string of the value (of the items, for a list).
        count_dtype: numpy type string of a list's count, None for a scalar property.
    """

    name: str
    dtype: str
    count_dtype: str | None


class PlyElement(NamedTuple):
    """One element of a PLY file with its data.

    Attributes:
        name: element name ("vertex", "face", ...).
        count: number of rows.
        properties: the properties in file order.
        data: property name -> (count,) array for scalars; (count, k) array for lists of
            equal length k, else an object array of 1-D arrays.
    """

    name: str
    count: int
    properties: tuple[PlyProperty, ...]
    data: dict[str, np.ndarray]


def _ply_error(path: Path, what: str) -> SimError:
    return SimError(f"PLY file '{path}' is malformed: {what}")


def read_ply(path: str | Path) -> dict[str, PlyElement]:
    """Read a PLY file (ASCII or binary).

    Args:
        path: the file.

    Returns:
        Element name -> element with its data.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as err:
        raise SimError(f"cannot read PLY file '{path}': {err}") from err
    if not raw.startswith(b"ply"):
        raise _ply_error(path, "it does not start with 'ply'")
    end = raw.find(b"end_header")
    if end < 0:
        raise _ply_error(path, "no 'end_header' line")
    body_start = raw.find(b"\n", end) + 1
    if body_start == 0:
        raise _ply_error(path, "no newline after 'end_header'")
    header = raw[:end].decode("ascii", errors="replace").splitlines()
    fmt = None
    specs: list[tuple[str, int, list[PlyProperty]]] = []
    for line in header[1:]:
        tok = line.split()
        if not tok or tok[0] in ("comment", "obj_info"):
            continue
        if tok[0] == "format":
            fmt = tok[1] if len(tok) > 1 else None
        elif tok[0] == "element":
            if len(tok) != 3 or not re.fullmatch(r"\d+", tok[2]):
                raise _ply_error(path, f"bad element line '{line}' (expected 'element NAME "
                                       "COUNT' with a count >= 0)")
            specs.append((tok[1], int(tok[2]), []))
        elif tok[0] == "property":
            if not specs:
                raise _ply_error(path, f"property before any element: '{line}'")
            try:
                if tok[1] == "list":
                    prop = PlyProperty(tok[4], _PLY_TYPES[tok[3]], _PLY_TYPES[tok[2]])
                    if prop.count_dtype.startswith("f"):
                        raise KeyError(tok[2])  # a list's length is an integer type
                else:
                    prop = PlyProperty(tok[2], _PLY_TYPES[tok[1]], None)
            except (KeyError, IndexError) as err:
                raise _ply_error(path, f"bad property line '{line}'") from err
            if any(q.name == prop.name for q in specs[-1][2]):
                raise _ply_error(path, f"element '{specs[-1][0]}' repeats property "
                                       f"'{prop.name}'")
            specs[-1][2].append(prop)
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise _ply_error(path, f"unknown format '{fmt}'")
    body = raw[body_start:]
    for name, count, props in specs:
        # Every row takes at least one byte (binary) or one line (ASCII): a header claiming
        # more rows than that is refused before anything is allocated for them.
        if props and count > len(body):
            raise _ply_error(path, f"element '{name}' claims {count} rows but the body has "
                                   f"{len(body)} bytes; file is truncated")
    if fmt == "ascii":
        return _read_ply_ascii(path, body, specs)
    order = "<" if fmt == "binary_little_endian" else ">"
    out: dict[str, PlyElement] = {}
    offset = 0
    for name, count, props in specs:
        data, offset = _read_binary_element(path, body, offset, order, name, count, props)
        out[name] = PlyElement(name, count, tuple(props), data)
    return out


def _read_binary_element(path, body, offset, order, name, count, props):
    if not props:
        return {}, offset
    if all(p.count_dtype is None for p in props):
        dtype = np.dtype([(p.name, order + p.dtype) for p in props])
        need = dtype.itemsize * count
        if offset + need > len(body):
            raise _ply_error(path, f"element '{name}' needs {need} bytes; file is truncated")
        arr = np.frombuffer(body, dtype=dtype, count=count, offset=offset)
        return {p.name: arr[p.name].copy() for p in props}, offset + need
    if count == 0:
        return {p.name: np.zeros(0) for p in props}, offset
    # Assume every list has the length of the first row's, check, else parse row by row.
    fields, pos = [], offset
    for p in props:
        if p.count_dtype is None:
            fields.append((p.name, order + p.dtype))
            pos += np.dtype(p.dtype).itemsize
        else:
            if pos + np.dtype(p.count_dtype).itemsize > len(body):
                raise _ply_error(path, f"element '{name}' is truncated")
            k = int(np.frombuffer(body, order + p.count_dtype, 1, pos)[0])
            if k < 0 or k * np.dtype(p.dtype).itemsize > len(body):
                raise _ply_error(path, f"element '{name}' has a list '{p.name}' of {k} items")
            fields.append((p.name + "__n", order + p.count_dtype))
            fields.append((p.name, order + p.dtype, (k,)))
            pos += np.dtype(p.count_dtype).itemsize + k * np.dtype(p.dtype).itemsize
    dtype = np.dtype(fields)
    if offset + dtype.itemsize * count <= len(body):
        arr = np.frombuffer(body, dtype=dtype, count=count, offset=offset)
        uniform = all(
            np.all(arr[p.name + "__n"] == dtype[p.name].shape[0])
            for p in props
            if p.count_dtype is not None
        )
        if uniform:
            return {p.name: arr[p.name].copy() for p in props}, offset + dtype.itemsize * count
    cols: dict[str, list] = {p.name: [] for p in props}
    pos = offset
    try:
        for _ in range(count):
            for p in props:
                if p.count_dtype is None:
                    cols[p.name].append(np.frombuffer(body, order + p.dtype, 1, pos)[0])
                    pos += np.dtype(p.dtype).itemsize
                else:
                    k = int(np.frombuffer(body, order + p.count_dtype, 1, pos)[0])
                    if not 0 <= k <= len(body):  # -1 would read the whole rest, not advance
                        raise ValueError(f"list '{p.name}' of {k} items")
                    pos += np.dtype(p.count_dtype).itemsize
                    cols[p.name].append(np.frombuffer(body, order + p.dtype, k, pos))
                    pos += k * np.dtype(p.dtype).itemsize
    except ValueError as err:
        raise _ply_error(path, f"element '{name}' is truncated") from err
    data = {}
    for p in props:
        if p.count_dtype is None:
            data[p.name] = np.asarray(cols[p.name])
        else:
            obj = np.empty(count, dtype=object)
            obj[:] = cols[p.name]
            data[p.name] = obj
    return data, pos


def _read_ply_ascii(path, body, specs) -> dict[str, PlyElement]:
    lines = body.decode("ascii", errors="replace").split("\n")
    out: dict[str, PlyElement] = {}
    row = 0
    for name, count, props in specs:
        cols: dict[str, list] = {p.name: [] for p in props}
        for _ in range(count):
            while row < len(lines) and not lines[row].strip():
                row += 1
            if row >= len(lines):
                raise _ply_error(path, f"element '{name}' has fewer than {count} rows")
            tok = lines[row].split()
            row += 1
            i = 0
            try:
                for p in props:
                    if p.count_dtype is None:
                        cols[p.name].append(float(tok[i]))
                        i += 1
                    else:
                        k = int(tok[i])
                        if not 0 <= k <= len(tok) - i - 1:
                            raise ValueError(f"list '{p.name}' of {k} items")
                        cols[p.name].append(np.array(tok[i + 1 : i + 1 + k], dtype=np.float64))
                        i += 1 + k
            except (IndexError, ValueError) as err:
                raise _ply_error(path, f"bad row in element '{name}': '{lines[row - 1]}'") from err
        try:
            data = _ascii_columns(cols, props, count)
        except (OverflowError, ValueError) as err:
            raise _ply_error(path, f"element '{name}' has a value its property type cannot "
                                   f"hold: {err}") from err
        out[name] = PlyElement(name, count, tuple(props), data)
    return out


def _ascii_columns(cols: dict[str, list], props, count: int) -> dict[str, np.ndarray]:
    data = {}
    for p in props:
        if p.count_dtype is None:
            data[p.name] = np.asarray(cols[p.name], dtype=p.dtype)
        else:
            lens = {len(x) for x in cols[p.name]}
            if len(lens) <= 1:
                k = lens.pop() if lens else 0
                data[p.name] = np.asarray(cols[p.name], dtype=p.dtype).reshape(count, k)
            else:
                obj = np.empty(count, dtype=object)
                obj[:] = [x.astype(p.dtype) for x in cols[p.name]]
                data[p.name] = obj
    return data


def _triangulate(polys: np.ndarray, per_face: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Fan-triangulate polygons; repeat per-face values for each triangle."""
    if polys.dtype != object:
        k = polys.shape[1]
        if k < 3:
            raise SimError(f"faces must have at least 3 vertices; got {k}")
        tris = np.concatenate(
            [polys[:, [0, j, j + 1]] for j in range(1, k - 1)], axis=0
        ).reshape(k - 2, len(polys), 3).transpose(1, 0, 2).reshape(-1, 3)
        return tris, np.repeat(per_face, k - 2)
    tris, vals = [], []
    for poly, val in zip(polys, per_face, strict=True):
        for j in range(1, len(poly) - 1):
            tris.append([poly[0], poly[j], poly[j + 1]])
            vals.append(val)
    if not tris:
        raise SimError("the mesh has no faces with at least 3 vertices")
    return np.asarray(tris), np.asarray(vals)


def _up_to_z(vertices: np.ndarray, up: str) -> np.ndarray:
    if up == "z":
        return vertices
    if up == "y":  # y-up (x right, y up, z toward viewer) -> z-up, right-handed
        return np.stack([vertices[:, 0], -vertices[:, 2], vertices[:, 1]], axis=1)
    raise SimError(f"up axis must be 'z' or 'y'; got '{up}'")


def _read_rooms(path: Path, up: str) -> tuple[Room, ...] | None:
    if not path.exists():
        return None
    try:
        data = json.loads(path.read_text())
        rooms = []
        for r in data:
            box = np.asarray(r["box"], dtype=np.float64).reshape(2, 3)
            if not np.isfinite(box).all():
                raise ValueError(f"room {r['name']!r} has a non-finite box {box.tolist()}")
            rooms.append(Room(str(r["name"]), np.sort(box, axis=0)))
        return tuple(rooms)
    except (OSError, ValueError, KeyError, TypeError, RecursionError) as err:
        raise SimError(
            f"rooms file '{path}' is malformed: {err} (expected a JSON list of "
            '{"name": str, "box": [[x0, y0, z0], [x1, y1, z1]]} in the z-up map frame)'
        ) from err


def _whole_scene_room(vertices: np.ndarray) -> tuple[Room, ...]:
    return (Room("scene", np.stack([vertices.min(axis=0), vertices.max(axis=0)])),)


def load_replica(directory: str | Path, up: str = "z") -> Scene:
    """Load a Replica-format scene.

    Args:
        directory: the scene directory (``mesh_semantic.ply`` and ``info_semantic.json``
            in it or in its ``habitat/`` subdirectory), or the ``mesh_semantic.ply`` itself.
        up: the mesh's up axis, "z" (Replica's own meshes) or "y"; converted to z-up.

    Returns:
        The scene; class ids are Replica's, ``class_names`` indexed by them (gaps named
        ``class_<i>``; id 0 is "none"); rooms from ``rooms.json`` if present, else one room
        spanning the mesh.
    """
    path = Path(directory)
    if path.is_file():
        mesh_path = path
        base = path.parent
    else:
        base = path if (path / "mesh_semantic.ply").exists() else path / "habitat"
        mesh_path = base / "mesh_semantic.ply"
    info_path = base / "info_semantic.json"
    for p, what in ((mesh_path, "mesh"), (info_path, "semantic info")):
        if not p.exists():
            raise SimError(
                f"Replica scene '{directory}' has no {what} file '{p.name}' (looked for "
                f"'{p}'; a Replica scene directory holds mesh_semantic.ply and "
                "info_semantic.json)"
            )
    ply = read_ply(mesh_path)
    if "vertex" not in ply or "face" not in ply:
        raise SimError(f"PLY file '{mesh_path}' needs 'vertex' and 'face' elements; got "
                       f"{sorted(ply)}")
    vert = ply["vertex"].data
    face = ply["face"].data
    for key in ("x", "y", "z"):
        if key not in vert:
            raise SimError(f"PLY file '{mesh_path}' has no vertex property '{key}'")
    if "object_id" not in face:
        raise SimError(
            f"scene file '{mesh_path}' has no face property 'object_id' (expected Replica "
            "mesh_semantic.ply, whose faces carry the object id of each face)"
        )
    index_key = next((k for k in ("vertex_indices", "vertex_index") if k in face), None)
    if index_key is None:
        raise SimError(f"PLY file '{mesh_path}' has no face property 'vertex_indices'")
    for label, col, want_list in (*((f"vertex '{k}'", vert[k], False) for k in "xyz"),
                                  ("face 'object_id'", face["object_id"], False),
                                  (f"face '{index_key}'", face[index_key], True)):
        if (col.ndim == 2 or col.dtype == object) != want_list or col.ndim > 2:
            raise SimError(f"PLY file '{mesh_path}': {label} must be a "
                           f"{'list' if want_list else 'scalar'} property")
    vertices = np.stack([vert["x"], vert["y"], vert["z"]], axis=1).astype(np.float64)
    vertices = _up_to_z(vertices, up)
    tris, face_obj = _triangulate(face[index_key], np.asarray(face["object_id"]))
    tris = tris.astype(np.int64)
    if len(tris) and (tris.min() < 0 or tris.max() >= len(vertices)):
        raise SimError(f"PLY file '{mesh_path}' has face indices outside its "
                       f"{len(vertices)} vertices")
    if all(k in vert for k in ("red", "green", "blue")):
        vcol = np.stack([vert["red"], vert["green"], vert["blue"]], axis=1).astype(np.float32)
        vcol /= 255.0 if vert["red"].dtype.kind in "ui" else 1.0
        pattern = PATTERN_FLAT
    else:
        vcol = np.full(vertices.shape, 0.6, np.float32)
        pattern = PATTERN_PLASTER
    try:
        info = json.loads(info_path.read_text())
        raw_objects = info["objects"]
        raw_classes = info.get("classes", [])
        obj_class = {int(o["id"]): int(o.get("class_id", 0) or 0) for o in raw_objects}
        obj_name = {int(o["id"]): str(o.get("class_name", "")) for o in raw_objects}
        class_name = {int(c["id"]): str(c["name"]) for c in raw_classes}
        ids = [*obj_class, *obj_class.values(), *class_name]
        if any(not -(2**31) <= i <= MAX_SEMANTIC_ID for i in ids):
            # Class ids index the class-name table (one entry per id up to the largest) and
            # face ids are stored as int32: an id of 10**12 would allocate for 10**12 names.
            raise ValueError(f"an object or class id outside [-2**31, {MAX_SEMANTIC_ID}]: "
                             f"{min(ids)}..{max(ids)}")
    except (OSError, ValueError, KeyError, TypeError, AttributeError, OverflowError,
            RecursionError) as err:
        raise SimError(
            f"semantic info '{info_path}' is malformed: {err!r} (expected JSON with "
            '"objects": [{"id", "class_id", "class_name"}, ...] and "classes": '
            '[{"id", "name"}, ...])'
        ) from err
    for oid, name in obj_name.items():
        cid = obj_class[oid]
        if cid > 0 and cid not in class_name and name:
            class_name[cid] = name
    n_classes = max([0, *class_name, *obj_class.values()]) + 1
    names = ["none"] + [class_name.get(i, f"class_{i}") for i in range(1, n_classes)]
    face_obj = face_obj.astype(np.int64)
    known = np.isin(face_obj, np.fromiter(obj_class, np.int64, len(obj_class)))
    face_obj = np.where(known, face_obj, -1).astype(np.int32)
    objects = []
    order = np.argsort(face_obj, kind="stable")
    sorted_ids = face_obj[order]
    uniq, starts = np.unique(sorted_ids, return_index=True)
    bounds = np.append(starts, len(sorted_ids))
    for j, oid in enumerate(uniq):
        if oid < 0:
            continue
        fidx = order[bounds[j] : bounds[j + 1]]
        cid = max(0, obj_class[int(oid)])
        label = names[cid]
        objects.append(make_object(int(oid), cid, tuple(names), f"{label}_{oid}",
                                   vertices[tris[fidx].ravel()]))
    rooms = _read_rooms(base / "rooms.json", up) or _read_rooms(path / "rooms.json", up)
    n_f = len(tris)
    return Scene(
        vertices=vertices,
        faces=tris.astype(np.int32),
        face_object=face_obj,
        objects=tuple(objects),
        class_names=tuple(names),
        face_color=np.full((n_f, 3), 0.6, np.float32),
        face_pattern=np.full(n_f, pattern, np.uint8),
        vertex_color=vcol,
        rooms=rooms or _whole_scene_room(vertices),
        name=path.name if path.is_dir() else path.parent.name,
    )


def _default_class(name: str) -> str:
    """'Chair.001' -> 'chair', 'table_2' -> 'table', 'mesh' -> 'mesh'."""
    base = re.sub(r"[\s._\-]*\d+$", "", name.strip().lower())
    base = re.sub(r"\.(ply|obj|glb|gltf|stl|off)$", "", base)
    return base or "object"


def load_mesh(
    path: str | Path,
    class_map: Mapping[str, str] | None = None,
    up: str = "z",
) -> Scene:
    """Load a generic mesh (PLY, OBJ, GLB, GLTF) through trimesh.

    Each node (or geometry) of the file becomes one object. Its class comes from
    ``class_map``: fnmatch patterns, case-insensitive, matched against the node name and
    then the geometry name, mapped to class names (unmatched nodes get class "none");
    without a map, the class is the name stripped of trailing numbers ("Chair.001" ->
    "chair").

    Args:
        path: the mesh file.
        class_map: pattern -> class name.
        up: the mesh's up axis, "z" or "y"; converted to z-up.

    Returns:
        The scene (class ids in sorted order of the class names, after "none").
    """
    import trimesh

    path = Path(path)
    if not path.exists():
        raise SimError(f"mesh file '{path}' does not exist ({_SPEC_HELP})")
    try:
        tscene = trimesh.load_scene(str(path))
    except Exception as err:  # trimesh raises many types for unreadable files
        raise SimError(f"trimesh cannot read mesh file '{path}': {err}") from err
    parts = []
    for node in tscene.graph.nodes_geometry:
        transform, geom_name = tscene.graph[node]
        geom = tscene.geometry[geom_name]
        if not isinstance(geom, trimesh.Trimesh) or len(geom.faces) == 0:
            continue
        mesh = geom.copy()
        mesh.apply_transform(transform)
        parts.append((str(node), str(geom_name), mesh))
    if not parts:
        raise SimError(f"mesh file '{path}' holds no triangles")

    def classify(node: str, geom: str) -> str:
        if class_map is None:
            return _default_class(node if node != "world" else geom)
        for pattern, cls in class_map.items():
            for candidate in (node, geom):
                if fnmatch.fnmatch(candidate.lower(), pattern.lower()):
                    return cls
        return "none"

    classes = [classify(n, g) for n, g, _ in parts]
    names = ("none", *sorted({c for c in classes if c != "none"}))
    cid_of = {c: i for i, c in enumerate(names)}
    verts, faces, fobj, fcol, vcols = [], [], [], [], []
    n_v = 0
    all_vertex_colored = True
    for k, (_, _, mesh) in enumerate(parts):
        v = np.asarray(mesh.vertices, np.float64)
        f = np.asarray(mesh.faces, np.int64)
        if f.min() < 0 or f.max() >= len(v) or not np.isfinite(v).all():
            raise SimError(f"mesh file '{path}': geometry '{parts[k][1]}' has face indices "
                           f"outside its {len(v)} vertices or non-finite vertices")
        visual = mesh.visual
        if visual.kind == "vertex":
            vc = np.asarray(visual.vertex_colors, np.float32)[:, :3] / 255.0
            fc = vc[f].mean(axis=1)
        else:
            all_vertex_colored = False
            try:
                fc = np.asarray(visual.to_color().face_colors, np.float32)[:, :3] / 255.0
            except Exception:  # textures trimesh cannot reduce to a colour
                fc = np.full((len(f), 3), 0.6, np.float32)
            vc = np.full((len(v), 3), 0.6, np.float32)
        verts.append(v)
        faces.append(f + n_v)
        fobj.append(np.full(len(f), k + 1, np.int32))
        fcol.append(fc)
        vcols.append(vc)
        n_v += len(v)
    vertices = _up_to_z(np.concatenate(verts), up)
    tris = np.concatenate(faces)
    face_obj = np.concatenate(fobj)
    objects = []
    seen: dict[str, int] = {}
    for k, ((node, geom, _), cls) in enumerate(zip(parts, classes, strict=True)):
        label = node if node != "world" else geom
        seen[label] = seen.get(label, 0) + 1
        if seen[label] > 1:
            label = f"{label}_{seen[label] - 1}"
        fv = tris[face_obj == k + 1].ravel()
        objects.append(make_object(k + 1, cid_of[cls], names, label, vertices[fv]))
    n_f = len(tris)
    return Scene(
        vertices=vertices,
        faces=tris.astype(np.int32),
        face_object=face_obj,
        objects=tuple(objects),
        class_names=names,
        face_color=np.concatenate(fcol).astype(np.float32),
        face_pattern=np.full(n_f, PATTERN_FLAT if all_vertex_colored else PATTERN_PLASTER,
                             np.uint8),
        vertex_color=np.concatenate(vcols) if all_vertex_colored else None,
        rooms=_read_rooms(path.with_name("rooms.json"), up) or _whole_scene_room(vertices),
        name=path.stem,
    )


def parse_family_spec(spec: str) -> tuple[str, int] | None:
    """Read a generated-scene spec: digits, ``family:seed`` or a bare family name.

    Args:
        spec: the scene spec.

    Returns:
        (family, seed), or None when ``spec`` does not have that form (a path, say). A bare
        name that is not a family also gives None; ``name:seed`` with an unknown family or a
        seed that is not a non-negative integer raises ``SimError``.
    """
    text = str(spec).strip()
    if re.fullmatch(r"\d+", text):
        return "apartment", int(text)
    m = _FAMILY_SPEC.fullmatch(text)
    if m is None:
        return None
    family, seed = m.group("family").lower(), m.group("seed")
    if seed is None:
        return (family, 0) if family in FAMILIES else None
    if family not in FAMILIES:
        raise SimError(
            f"scene '{text}': unknown scene family '{m.group('family')}' (and no such file or "
            f"directory); the families are {family_names()}"
        )
    if not re.fullmatch(r"\d+", seed.strip()):
        raise SimError(
            f"scene '{text}': the seed after '{m.group('family')}:' must be a non-negative "
            f"integer; got '{seed}'"
        )
    return family, int(seed)


def load_scene(
    spec: int | str | Path,
    class_map: Mapping[str, str] | None = None,
    up: str = "z",
    config: FamilyConfig | None = None,
) -> Scene:
    """Load a scene: a generated one, a Replica-format directory or a mesh file.

    Args:
        spec: an int or a string of digits (apartment seed), ``"family:seed"`` or a family
            name (see ``ap_sim.families``), a directory (Replica format) or a mesh file. An
            existing path is loaded as a path even if it looks like ``family:seed``.
        class_map: node-name pattern -> class name, for generic meshes.
        up: up axis of a loaded mesh, "z" or "y".
        config: the family's configuration (e.g. ``ApartmentConfig`` for a seed) for a
            generated scene.

    Returns:
        The scene.
    """
    if isinstance(spec, bool):
        raise SimError(f"scene spec must be a seed or a path; got {spec!r}")
    if isinstance(spec, int | np.integer):
        return generate_scene("apartment", int(spec), config)
    text = str(spec).strip()
    if re.fullmatch(r"\d+", text):
        return generate_scene("apartment", int(text), config)
    if not text:
        raise SimError(f"scene spec is empty ({_SPEC_HELP})")
    path = Path(text).expanduser()
    if not path.exists():
        family = parse_family_spec(text)
        if family is not None:
            return generate_scene(*family, config)
        raise SimError(f"scene '{text}' does not exist ({_SPEC_HELP})")
    if path.is_dir():
        return load_replica(path, up=up)
    if path.name == "mesh_semantic.ply":
        return load_replica(path, up=up)
    if path.suffix.lower() not in _MESH_SUFFIXES:
        raise SimError(f"scene file '{text}' has an unknown type '{path.suffix}' ({_SPEC_HELP})")
    return load_mesh(path, class_map=class_map, up=up)


def mesh_arrays(scene: Scene) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int32]]:
    """The scene's vertices and faces (for exporting or re-meshing).

    Args:
        scene: the scene.

    Returns:
        (V, 3) vertices and (F, 3) faces.
    """
    return scene.vertices, scene.faces


__all__ = [
    "MAX_SEMANTIC_ID",
    "PlyElement",
    "PlyProperty",
    "load_mesh",
    "load_replica",
    "load_scene",
    "mesh_arrays",
    "parse_family_spec",
    "read_ply",
]
