"""Ground truth of a scene: the object table on disk, test viewpoints, object scoring."""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np
import numpy.typing as npt
from scipy.optimize import linear_sum_assignment

from ap_msgs_py.camera import R_BODY_OPTICAL, yaw_optical_pose
from ap_sim.errors import SimError
from ap_sim.scene import DEFAULT_BODY_RADIUS, MAX_BODY_RADIUS, Scene

STRUCTURAL_CLASSES = frozenset(
    {"none", "wall", "floor", "ceiling", "door", "window", "beam", "column", "stair",
     "undefined", "other-structure", "structure"}
)
"""Class names that are not objects to localize (scene structure); scoring skips them."""

R_BODY_CAM = R_BODY_OPTICAL
"""Rotation from the camera optical frame (z fwd, x right, y down) to the body frame
(x forward, y left, z up): the optical axis looks along body x
(``ap_msgs_py.camera.R_BODY_OPTICAL``)."""


def yaw_camera_pose(position: npt.ArrayLike, yaw: float) -> npt.NDArray[np.float64]:
    """Pose of a level camera looking along ``yaw`` (``ap_msgs_py.camera.yaw_optical_pose``).

    Args:
        position: (3,) optical centre, metres.
        yaw: heading of the optical axis about world z, radians (0 = +x).

    Returns:
        (4, 4) T_world_cam.
    """
    return yaw_optical_pose(position, yaw)


class ObjectRecord(NamedTuple):
    """A ground-truth object to localize (structure excluded).

    Attributes:
        id: object id.
        class_id: class id.
        centroid: (3,) metres.
    """

    id: int
    class_id: int
    centroid: npt.NDArray[np.float64]


class Match(NamedTuple):
    """One detection matched to one ground-truth object.

    Attributes:
        detection: index into the detection list.
        object_id: id of the matched ground-truth object.
        distance: centroid distance, metres.
    """

    detection: int
    object_id: int
    distance: float


class ObjectScore(NamedTuple):
    """Result of scoring localized objects against ground truth (``len()`` gives counts).

    Attributes:
        found: ids of the ground-truth objects matched by a detection.
        missed: ids of the ground-truth objects no detection matched.
        false_positives: indices of the detections matched to no ground-truth object.
        matches: the one-to-one matches.
    """

    found: tuple[int, ...]
    missed: tuple[int, ...]
    false_positives: tuple[int, ...]
    matches: tuple[Match, ...]


class TestViewpoints(NamedTuple):
    """Camera poses for reconstruction metrics.

    Attributes:
        poses: (N, 4, 4) T_world_cam, four per room.
        rooms: (N,) room name of each pose.
    """

    poses: npt.NDArray[np.float64]
    rooms: tuple[str, ...]


TestViewpoints.__test__ = False  # type: ignore[attr-defined]  # not a pytest test class


def ground_truth_objects(
    scene: Scene, ignore_classes: Iterable[str] = STRUCTURAL_CLASSES
) -> tuple[ObjectRecord, ...]:
    """The objects to localize: every object whose class is not ignored.

    Args:
        scene: the scene.
        ignore_classes: class names to skip (structure by default).

    Returns:
        The objects, in object-table order.
    """
    skip = set(ignore_classes)
    return tuple(
        ObjectRecord(o.id, o.class_id, o.centroid)
        for o in scene.objects
        if o.class_name not in skip and o.class_id != 0
    )


def object_table(scene: Scene) -> dict[str, object]:
    """The object table and rooms as JSON-ready data.

    Args:
        scene: the scene.

    Returns:
        ``{"scene", "class_names", "bounds", "rooms", "objects"}``.
    """
    return {
        "scene": scene.name,
        "class_names": list(scene.class_names),
        "bounds": scene.bounds.tolist(),
        "rooms": [{"name": r.name, "box": np.asarray(r.box).tolist()} for r in scene.rooms],
        "objects": [
            {
                "id": o.id,
                "class_id": o.class_id,
                "class_name": o.class_name,
                "name": o.name,
                "centroid": np.asarray(o.centroid).tolist(),
                "aabb": np.asarray(o.aabb).tolist(),
                "structural": o.class_name in STRUCTURAL_CLASSES,
            }
            for o in scene.objects
        ],
    }


def export_objects(scene: Scene, path: str | Path) -> Path:
    """Write the object table as JSON.

    Args:
        scene: the scene.
        path: output file.

    Returns:
        The written path.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(object_table(scene), indent=1))
    return path


def default_spawn(
    scene: Scene, height: float = 1.5, clearance: float = 0.45
) -> npt.NDArray[np.float64]:
    """A spawn point: the free cell nearest the centre of the largest room.

    Args:
        scene: the scene (without rooms, its bounds count as one room).
        height: flight height, metres.
        clearance: distance to every surface, metres (at most ``MAX_BODY_RADIUS``).

    Returns:
        (3,) position, metres.
    """
    if scene.rooms:
        boxes = [np.asarray(r.box) for r in scene.rooms]
        box = max(boxes, key=lambda b: float(np.prod(b[1, :2] - b[0, :2])))
    else:
        box = scene.bounds
    fs = scene.free_space(height, 0.05, min(clearance, MAX_BODY_RADIUS))
    centers = fs.cell_centers()[fs.free]
    inside = np.all((centers[:, :2] >= box[0, :2]) & (centers[:, :2] <= box[1, :2]), axis=1)
    if not np.any(inside):
        inside = np.ones(len(centers), bool)
    cand = centers[inside]
    if len(cand) == 0:
        raise SimError(
            f"scene '{scene.name}' has no free space at {height} m with {clearance} m "
            "clearance; give a spawn pose explicitly"
        )
    mid = box[:, :2].mean(axis=0)
    return cand[np.argmin(np.linalg.norm(cand[:, :2] - mid, axis=1))]


def test_viewpoints(
    scene: Scene, height: float = 1.5, radius: float = DEFAULT_BODY_RADIUS
) -> TestViewpoints:
    """Four test views per room, from near its centre towards its four corners.

    The views stand at the free cell nearest the room's centre at ``height``.

    Args:
        scene: the scene (with rooms).
        height: camera height, metres.
        radius: body radius for the free-space test, metres.

    Returns:
        The poses and their rooms.
    """
    if not scene.rooms:
        raise SimError(
            f"scene '{scene.name}' has no rooms; test viewpoints need room boxes "
            "(generated apartments have them; give a loaded scene rooms via its metadata)"
        )
    fs = scene.free_space(height, 0.05, radius)
    centers = fs.cell_centers()[fs.free]
    poses, names = [], []
    for room in scene.rooms:
        box = np.asarray(room.box)
        inside = np.all((centers[:, :2] >= box[0, :2]) & (centers[:, :2] <= box[1, :2]), axis=1)
        cand = centers[inside]
        if len(cand) == 0:
            raise SimError(f"room '{room.name}' has no free space at {height} m for test views")
        mid = box[:, :2].mean(axis=0)
        p = cand[np.argmin(np.linalg.norm(cand[:, :2] - mid, axis=1))]
        for corner in ((0, 0), (1, 0), (1, 1), (0, 1)):
            c = np.array([box[corner[0], 0], box[corner[1], 1]])
            d = c - p[:2]
            poses.append(yaw_camera_pose(p, float(np.arctan2(d[1], d[0]))))
            names.append(room.name)
    return TestViewpoints(np.stack(poses), tuple(names))


test_viewpoints.__test__ = False  # type: ignore[attr-defined]  # not a pytest test


def score_objects(
    detections: Sequence[tuple[int, npt.ArrayLike]],
    scene: Scene,
    radius: float = 0.5,
    ignore_classes: Iterable[str] = STRUCTURAL_CLASSES,
) -> ObjectScore:
    """Match localized objects to ground truth one-to-one (same class, within ``radius``).

    The assignment minimises the total centroid distance over admissible pairs
    (``scipy.optimize.linear_sum_assignment``).

    Args:
        detections: (class_id, (3,) position in metres) per localized object.
        scene: the scene holding the ground truth.
        radius: largest centroid distance of a match, metres.
        ignore_classes: ground-truth class names not scored (structure by default).

    Returns:
        Found and missed object ids, unmatched detection indices and the matches.
    """
    if not radius > 0:
        raise SimError(f"matching radius must be > 0; got {radius}")
    gt = ground_truth_objects(scene, ignore_classes)
    n_det = len(detections)
    det_cls = np.zeros(n_det, np.int64)
    det_pos = np.zeros((n_det, 3))
    for i, det in enumerate(detections):
        try:
            cls, pos = det
            det_cls[i] = int(cls)
            det_pos[i] = np.asarray(pos, dtype=np.float64).reshape(3)
        except (TypeError, ValueError) as err:
            raise SimError(
                f"detection {i} must be (class_id, (x, y, z)); got {det!r}"
            ) from err
    if not np.all(np.isfinite(det_pos)):
        raise SimError("detection positions contain NaN or inf")
    matches: list[Match] = []
    if n_det and gt:
        gt_cls = np.array([g.class_id for g in gt])
        gt_pos = np.stack([g.centroid for g in gt])
        dist = np.linalg.norm(det_pos[:, None, :] - gt_pos[None, :, :], axis=-1)
        ok = (det_cls[:, None] == gt_cls[None, :]) & (dist <= radius)
        big = 1e6
        cost = np.where(ok, dist, big)
        rows, cols = linear_sum_assignment(cost)
        for r, c in zip(rows, cols, strict=True):
            if ok[r, c]:
                matches.append(Match(int(r), gt[c].id, float(dist[r, c])))
    matched = {m.object_id for m in matches}
    used = {m.detection for m in matches}
    return ObjectScore(
        found=tuple(m.object_id for m in sorted(matches, key=lambda m: m.object_id)),
        missed=tuple(g.id for g in gt if g.id not in matched),
        false_positives=tuple(i for i in range(n_det) if i not in used),
        matches=tuple(matches),
    )


__all__ = [
    "R_BODY_CAM",
    "STRUCTURAL_CLASSES",
    "Match",
    "ObjectRecord",
    "ObjectScore",
    "TestViewpoints",
    "default_spawn",
    "export_objects",
    "ground_truth_objects",
    "object_table",
    "score_objects",
    "test_viewpoints",
    "yaw_camera_pose",
]
