"""Resume a run whose mapper (or launcher) died: its last checkpoint plus the frames it lacks.

``python -m launch_scripts.explore --resume RUN_DIR`` calls :func:`catch_up` before any node
starts. The mapper's checkpoints (periodic, ``checkpoint_period_s``, and final) store the
header stamps of every frame they hold (``frame_stamps``). The run's bags (``bag/``, then
``bag-resume-1/``, ...) hold every observation the recorder received. Every complete
recorded frame (colour, depth, class image and pose with one stamp) whose stamp is not in
the checkpoint is integrated into the checkpoint's trainer, in stamp order, and the checkpoint
is written back; the mapper then starts from it (``resume:=true``). So a frame is lost only
if the recorder never received it: frames recorded = frames stored, and :class:`CatchUp`
counts both. See docs/recording.md ("Resuming a run").
"""

from __future__ import annotations

import struct
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from ap_msgs_py import topics

__all__ = ["CatchUp", "ResumeError", "bag_segments", "catch_up", "next_segment",
           "recorded_frame_stamps"]

_KEYS = {topics.COLOR: "color", topics.DEPTH: "depth", topics.SEMANTIC: "semantic",
         topics.CAMERA_POSE: "pose"}


class ResumeError(RuntimeError):
    """The run directory cannot be resumed; the message says what is missing."""


class CatchUp(NamedTuple):
    """What :func:`catch_up` did."""

    checkpoint: Path
    """The checkpoint resumed from (rewritten with the replayed frames)."""
    in_checkpoint: int
    """Frames (with a stamp) the checkpoint held before."""
    recorded: int
    """Complete frames in the run's bags."""
    replayed: int
    """Recorded frames the checkpoint lacked, now integrated."""
    rejected: int
    """Recorded frames the mapper refused (bad encoding or size; the mapper would too)."""
    unpaired: int
    """Observation messages in the bags without a complete frame (e.g. cut by the kill)."""
    bags: tuple[Path, ...]
    """The bag segments read."""

    @property
    def stored(self) -> int:
        """Frames with a stamp in the checkpoint now."""
        return self.in_checkpoint + self.replayed

    def describe(self) -> str:
        """One line for people."""
        return (
            f"checkpoint {self.checkpoint} held {self.in_checkpoint} frames; the bags "
            f"({', '.join(b.name for b in self.bags)}) hold {self.recorded} complete frames; "
            f"{self.replayed} replayed into it, {self.rejected} rejected, {self.unpaired} "
            f"unpaired messages; frames lost: {self.recorded - self.stored_of_recorded}"
        )

    @property
    def stored_of_recorded(self) -> int:
        """Recorded frames that are in the checkpoint now (all of them unless rejected)."""
        return self.recorded - self.rejected


def bag_segments(run_dir: Path) -> list[Path]:
    """The run's bags in order: ``bag/`` then ``bag-resume-1/``, ``bag-resume-2/``, ..."""
    run_dir = Path(run_dir)
    resumed = sorted(run_dir.glob("bag-resume-*"), key=lambda p: _segment_index(p.name))
    return [p for p in [run_dir / "bag", *resumed] if p.is_dir()]


def _segment_index(name: str) -> int:
    try:
        return int(name.rsplit("-", 1)[1])
    except (IndexError, ValueError):
        return 0


def next_segment(run_dir: Path) -> int:
    """Number of the next resume of ``run_dir`` (1 for the first)."""
    return 1 + max((_segment_index(p.name) for p in Path(run_dir).glob("bag-resume-*")),
                   default=0)


def _header_stamp_ns(data: bytes) -> int | None:
    """Header stamp of a CDR message whose first field is ``std_msgs/Header`` (fast path)."""
    if len(data) < 12 or data[0] != 0 or data[1] not in (0, 1):
        return None
    sec, nsec = struct.unpack_from("<iI" if data[1] == 1 else ">iI", data, 4)
    return sec * 1_000_000_000 + nsec


def _bag_path(bag: Path) -> Path:
    """The directory when it was closed, else its MCAP file (readable if intact)."""
    if (bag / "metadata.yaml").exists():
        return bag
    files = sorted(bag.glob("*.mcap"))
    return files[0] if files else bag


def _recorded(bags: Sequence[Path]) -> Iterator[tuple[str, int, bytes]]:
    from launch_scripts.bag_reader import BagReadError, read_bag

    for bag in bags:
        try:
            for m in read_bag(_bag_path(bag), [*_KEYS, topics.CAMERA_INFO]):
                stamp = _header_stamp_ns(m.data)
                if stamp is not None:
                    yield m.topic, stamp, m.data
        except BagReadError as err:
            raise ResumeError(
                f"cannot resume from bag '{bag}': {err} (a bag cut by a killed launcher has no "
                "footer; replay it with the .mcap file or start a new run)"
            ) from err


def _frames(bags: Sequence[Path]) -> Iterator[tuple[int, dict[str, bytes], bytes | None]]:
    """(stamp, {key: CDR}, latest camera_info CDR) of each complete recorded frame, streamed.

    Also yields ``(-1, partial, None)`` at the end for every incomplete stamp.
    """
    pending: dict[int, dict[str, bytes]] = {}
    info: bytes | None = None
    for topic, stamp, data in _recorded(bags):
        if topic == topics.CAMERA_INFO:
            info = data
            continue
        group = pending.setdefault(stamp, {})
        group[_KEYS[topic]] = data
        if len(group) == len(_KEYS):
            del pending[stamp]
            yield stamp, group, info
    for group in pending.values():
        yield -1, group, None


def recorded_frame_stamps(bags: Sequence[Path]) -> tuple[np.ndarray, int]:
    """(stamps of complete recorded frames, unpaired observation messages) of ``bags``."""
    stamps, unpaired = [], 0
    for stamp, group, _ in _frames(bags):
        if stamp < 0:
            unpaired += len(group)
        else:
            stamps.append(stamp)
    return np.asarray(sorted(set(stamps)), np.int64), unpaired


def _deserialize(data: bytes, cls: Any) -> Any:
    from rclpy.serialization import deserialize_message

    return deserialize_message(data, cls)


def catch_up(run_dir: Path, checkpoint: Path | None = None, log: Any = print) -> CatchUp:
    """Integrate the recorded frames the run's checkpoint lacks; rewrite the checkpoint.

    Raises:
        ResumeError: no checkpoint, or a bag cannot be read.
    """
    from geometry_msgs.msg import PoseStamped
    from sensor_msgs.msg import CameraInfo, Image

    from ap_mapper.checkpoint import load_checkpoint, save_checkpoint
    from ap_mapper.errors import MapperError
    from ap_mapper.node import observation_to_frame
    from ap_msgs_py.camera import camera_info_to_model

    run_dir = Path(run_dir)
    path = Path(checkpoint) if checkpoint is not None else run_dir / "checkpoint.pt"
    if not path.is_file():
        raise ResumeError(
            f"cannot resume {run_dir}: no mapper checkpoint {path} (the mapper writes one every "
            "checkpoint_period_s; this run died before its first)"
        )
    try:
        trainer = load_checkpoint(path, device="cpu")
    except MapperError as err:
        raise ResumeError(f"cannot resume {run_dir}: {err}") from err
    have = set(trainer.frame_stamps.tolist())
    in_checkpoint = len(have)
    bags = bag_segments(run_dir)
    recorded = replayed = rejected = unpaired = 0
    classes = {"color": Image, "depth": Image, "semantic": Image, "pose": PoseStamped}
    todo: list[tuple[int, dict[str, bytes], bytes | None]] = []
    for stamp, group, info in _frames(bags):
        if stamp < 0:
            unpaired += len(group)
            continue
        recorded += 1
        if stamp not in have:
            todo.append((stamp, group, info))
    for stamp, group, info in sorted(todo, key=lambda t: t[0]):
        try:
            if info is None:
                raise MapperError(f"no {topics.CAMERA_INFO} recorded before it")
            cam = camera_info_to_model(_deserialize(info, CameraInfo))
            msgs = {k: _deserialize(v, classes[k]) for k, v in group.items()}
            trainer.add_frame(observation_to_frame(msgs, cam), stamp)
            replayed += 1
        except (MapperError, ValueError) as err:
            rejected += 1
            log(f"resume: recorded frame at {stamp} ns rejected: {err}")
    if replayed:
        save_checkpoint(trainer, path)
    return CatchUp(path, in_checkpoint, recorded, replayed, rejected, unpaired, tuple(bags))
