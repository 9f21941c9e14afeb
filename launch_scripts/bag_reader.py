"""Read a rosbag2 (MCAP, as written by ``launch_scripts.recorder``): its topics and messages.

:func:`bag_topics` lists a bag's topics with type, count and offered QoS; :func:`read_bag`
yields its messages in time order as the recorded CDR bytes. Both run the structural check
of :mod:`launch_scripts.mcap_check` before handing the bag to rosbags, so a truncated or
damaged bag raises :class:`BagReadError` naming the file, the byte offset of the first damaged
record and how many messages before it are intact (rather than failing part-way, or asking
for gigabytes because of a damaged length field). No ROS here.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import NamedTuple

from rosbags.interfaces import Qos
from rosbags.rosbag2 import Reader, ReaderError

from launch_scripts.mcap_check import locate_damage

__all__ = ["BagMessage", "BagReadError", "BagTopic", "bag_topics", "read_bag"]


class BagReadError(ValueError):
    """A bag cannot be read; the message names the file and where reading failed."""

    def __init__(self, message: str, *, file: Path, offset: int | None = None,
                 index: int | None = None) -> None:
        super().__init__(message)
        self.file = file
        """The file (bag directory or ``.mcap``) that failed."""
        self.offset = offset
        """Byte offset of the first damaged record in the ``.mcap``, when found."""
        self.index = index
        """Number of messages read successfully before the failure."""


class BagTopic(NamedTuple):
    """One topic of a bag."""

    name: str
    """Topic name."""
    msgtype: str
    """Message type, e.g. ``sensor_msgs/msg/Image``."""
    count: int
    """Messages on the topic."""
    offered_qos: tuple[Qos, ...]
    """QoS profiles the recorded publishers offered."""


class BagMessage(NamedTuple):
    """One recorded message."""

    index: int
    """Position in the bag's (time-ordered) message sequence, from 0."""
    topic: str
    """Topic name."""
    msgtype: str
    """Message type."""
    timestamp_ns: int
    """Receive time at recording, ns."""
    data: bytes
    """Serialized CDR message."""


def _mcap_files(path: Path) -> list[Path]:
    if path.is_file():
        return [path]
    return sorted(path.glob("*.mcap"))


def _read_error(path: Path, err: BaseException, index: int | None) -> BagReadError:
    """Build a BagReadError naming the file, the damaged offset and the message index."""
    where = f" after {index} messages" if index is not None else ""
    for mcap in _mcap_files(path):
        try:
            damage = locate_damage(mcap)
        except OSError:
            continue
        if damage is not None:
            return BagReadError(
                f"bag '{path}': reading failed{where}: '{mcap}' is damaged at byte offset "
                f"{damage.offset} of {mcap.stat().st_size} ({damage.reason}); "
                f"{damage.messages_before} messages before it are intact [{err}]",
                file=mcap, offset=damage.offset,
                index=damage.messages_before if index is None else index,
            )
    return BagReadError(f"bag '{path}': reading failed{where}: {err}", file=path, index=index)


# MemoryError and OverflowError: a length field that slipped past the structural walk and
# asks for more than can be allocated (the allocation fails at once, nothing is used).
_READ_ERRORS = (ReaderError, FileNotFoundError, OSError, struct.error, ValueError, KeyError,
                IndexError, EOFError, MemoryError, OverflowError)


def _open_reader(path: Path) -> Reader:
    if not path.exists():
        raise BagReadError(f"bag '{path}' does not exist", file=path)
    if path.is_dir() and not (path / "metadata.yaml").exists():
        files = _mcap_files(path)
        hint = (f"; open the storage file directly: {files[0]}" if files else "")
        err = FileNotFoundError(f"'{path}/metadata.yaml' is missing (the recorder did not "
                                f"close the bag){hint}")
        raise _read_error(path, err, None) from err
    # The structural walk comes first: rosbags allocates whatever length a record claims, so a
    # damaged length field of a few bytes would otherwise ask for gigabytes (MemoryError).
    for mcap in _mcap_files(path):
        try:
            damage = locate_damage(mcap)
        except OSError as err:
            raise _read_error(path, err, None) from err
        if damage is not None:
            raise _read_error(path, ReaderError("structural check failed"), None)
    try:
        reader = Reader(path)
        reader.open()
    except _READ_ERRORS as err:
        raise _read_error(path, err, None) from err
    return reader


def bag_topics(bag: str | Path) -> list[BagTopic]:
    """Topics of a bag (directory or ``.mcap`` file) with type, count and offered QoS.

    Raises:
        BagReadError: the bag is missing, truncated or damaged.
    """
    path = Path(bag)
    reader = _open_reader(path)
    try:
        return [
            BagTopic(name, info.msgtype or "", info.msgcount,
                     tuple(q for c in info.connections for q in c.ext.offered_qos_profiles))
            for name, info in reader.topics.items()
        ]
    finally:
        reader.close()


def read_bag(
    bag: str | Path, topics: Sequence[str] | None = None, check: bool = True
) -> Iterator[BagMessage]:
    """Yield a bag's messages in time order (optionally only ``topics``).

    Args:
        bag: bag directory or ``.mcap`` file.
        topics: only these topics (None = all).
        check: walk the MCAP records first (:func:`locate_damage`, one pass over the file) so
            that a damaged bag fails before its first message rather than part-way.

    Raises:
        BagReadError: the bag is missing, truncated or damaged, or yields fewer messages than
            its index lists.
    """
    path = Path(bag)
    reader = _open_reader(path)
    index = 0
    try:
        if check:
            for mcap_file in _mcap_files(path):
                if locate_damage(mcap_file) is not None:
                    raise _read_error(path, ReaderError("structural check failed"), None)
        conns = [c for c in reader.connections if topics is None or c.topic in topics]
        expected = sum(c.msgcount for c in conns)
        try:
            for conn, ts, data in reader.messages(connections=conns):
                yield BagMessage(index, conn.topic, conn.msgtype, int(ts), bytes(data))
                index += 1
        except _READ_ERRORS as err:
            raise _read_error(path, err, index) from err
        if index != expected:
            err = ReaderError(f"read {index} messages, the bag's index lists {expected}")
            raise _read_error(path, err, index)
    finally:
        reader.close()
