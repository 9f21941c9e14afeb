"""Pure parts of the Foxglove bridge (no rclpy, no foxglove): channels, filters, buffering.

- :func:`channel_spec` turns a ROS topic and its type into what the bridge advertises: a
  ``ros2msg`` schema (the message definition with its dependencies, as ``ros2 bag`` and
  ``foxglove_bridge`` write it) and ``cdr`` message encoding, so raw serialized messages are
  forwarded unchanged.
- :class:`TopicFilter` selects topics by name or glob and reports patterns that matched
  nothing.
- :class:`LatestSlots` is the bounded per-channel buffer between the ROS callbacks and the
  sender thread: one slot per channel, the newest message wins, every overwritten message is
  counted as dropped.
"""

from __future__ import annotations

import fnmatch
import threading
from collections.abc import Iterable, Sequence
from functools import lru_cache
from typing import Any, NamedTuple

__all__ = [
    "BridgeError",
    "ChannelSpec",
    "LatestSlots",
    "Pending",
    "TopicFilter",
    "channel_spec",
    "ros2msg_schema",
]

SCHEMA_ENCODING = "ros2msg"
"""Schema encoding of every channel (ROS 2 .msg text with dependencies)."""
MESSAGE_ENCODING = "cdr"
"""Message encoding of every channel (ROS 2 serialized CDR, as on the wire)."""


class BridgeError(RuntimeError):
    """The bridge cannot do what was asked (the message names the topic, type or port)."""


@lru_cache(maxsize=1)
def _typestore() -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


@lru_cache(maxsize=256)
def ros2msg_schema(msgtype: str) -> bytes:
    """The ``ros2msg`` schema text of a message type, dependencies appended.

    Args:
        msgtype: e.g. ``"sensor_msgs/msg/Image"``.

    Raises:
        BridgeError: the type is malformed or unknown to the rosbags Jazzy typestore.
    """
    parts = msgtype.split("/")
    if len(parts) != 3 or parts[1] != "msg" or not all(parts):
        raise BridgeError(f"message type {msgtype!r} is not of the form 'pkg/msg/Name'")
    ts = _typestore()
    if msgtype not in ts.fielddefs:
        raise BridgeError(
            f"message type {msgtype!r} is unknown to the rosbags Jazzy typestore; "
            "the bridge cannot describe it to clients"
        )
    text, _md5 = ts.generate_msgdef(msgtype, ros_version=2)
    return text.encode()


class ChannelSpec(NamedTuple):
    """What the bridge advertises for one topic."""

    topic: str
    """ROS topic name (also the channel's topic)."""
    schema_name: str
    """The ROS message type, e.g. ``sensor_msgs/msg/Image``."""
    schema: bytes
    """``ros2msg`` definition text."""
    schema_encoding: str = SCHEMA_ENCODING
    """Always ``ros2msg``."""
    message_encoding: str = MESSAGE_ENCODING
    """Always ``cdr``."""


def channel_spec(topic: str, msgtype: str) -> ChannelSpec:
    """The channel of a ROS topic.

    Raises:
        BridgeError: the topic name is not absolute or the type is unknown.
    """
    if not topic.startswith("/"):
        raise BridgeError(f"topic {topic!r} is not a fully qualified name (expected '/...')")
    return ChannelSpec(topic, msgtype, ros2msg_schema(msgtype))


class TopicFilter:
    """Which topics to bridge: exact names or ``fnmatch`` globs; none given = all.

    Args:
        patterns: e.g. ``["/camera/*", "/mapper/occupancy"]``.

    Raises:
        BridgeError: an empty pattern or one that is not absolute.
    """

    def __init__(self, patterns: Sequence[str] | None = None) -> None:
        pats = list(patterns or [])
        for p in pats:
            if not p or not p.startswith(("/", "*")):
                raise BridgeError(
                    f"topic filter {p!r} must be a topic name or glob starting with '/' "
                    "(e.g. /camera/*)"
                )
        self.patterns = pats
        """The patterns as given."""
        self._hits: set[str] = set()

    def matches(self, topic: str) -> bool:
        """Whether ``topic`` is bridged; remembers which patterns matched something."""
        if not self.patterns:
            return True
        hit = False
        for p in self.patterns:
            if fnmatch.fnmatchcase(topic, p):
                self._hits.add(p)
                hit = True
        return hit

    def unmatched(self) -> list[str]:
        """Patterns that have matched no topic seen so far."""
        return [p for p in self.patterns if p not in self._hits]


class Pending(NamedTuple):
    """One message waiting to be sent."""

    key: str
    """Channel (topic) it belongs to."""
    data: bytes
    """Serialized payload."""
    log_time_ns: int
    """Receive time, nanoseconds."""


class LatestSlots:
    """Newest-wins buffer: one slot per key, written by producers, drained by one consumer.

    :meth:`put` never blocks: a message still waiting in its slot is replaced and counted in
    :attr:`dropped`. :meth:`take` blocks until something is waiting (or ``timeout_s``).
    Memory is bounded by one message per key.
    """

    def __init__(self) -> None:
        """Create an empty buffer."""
        self._cond = threading.Condition()
        self._slots: dict[str, Pending] = {}
        self._order: list[str] = []
        self.dropped: dict[str, int] = {}
        """Messages overwritten before they were sent, per key."""
        self.accepted: dict[str, int] = {}
        """Messages put, per key."""
        self._closed = False

    def put(self, key: str, data: bytes, log_time_ns: int) -> bool:
        """Store the newest message of ``key``.

        Returns:
            False if an unsent message of ``key`` was replaced (one drop counted) or the
            buffer is closed.
        """
        with self._cond:
            if self._closed:
                return False
            self.accepted[key] = self.accepted.get(key, 0) + 1
            replaced = key in self._slots
            if replaced:
                self.dropped[key] = self.dropped.get(key, 0) + 1
            else:
                self._order.append(key)
            self._slots[key] = Pending(key, data, int(log_time_ns))
            self._cond.notify()
            return not replaced

    def take(self, timeout_s: float | None = None) -> list[Pending]:
        """Everything waiting, oldest slot first; empty after ``timeout_s`` or when closed."""
        with self._cond:
            if not self._slots and not self._closed:
                self._cond.wait(timeout_s)
            out = [self._slots[k] for k in self._order]
            self._slots.clear()
            self._order.clear()
            return out

    def discard(self, keys: Iterable[str]) -> None:
        """Forget waiting messages of ``keys`` (e.g. a channel nobody watches any more)."""
        with self._cond:
            for k in keys:
                if self._slots.pop(k, None) is not None:
                    self._order.remove(k)

    def total_dropped(self) -> int:
        """Sum of :attr:`dropped`."""
        with self._cond:
            return sum(self.dropped.values())

    def close(self) -> None:
        """Wake the consumer; later puts are refused."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` was called."""
        return self._closed
