"""Record ROS 2 topics to a rosbag2 in MCAP format, written with ``rosbags``.

Subscriptions are ``raw=True``: the recorder receives each message as its serialized CDR bytes
and writes them unchanged, so recording costs no (de)serialization. Writing happens in a
separate thread fed by a bounded queue; executor callbacks only enqueue bytes and never block
on disk. Like ``ros2 bag record``, each topic is subscribed once a publisher appears, with a
QoS adapted to the publishers' offered QoS (reliable only if every publisher is reliable,
transient-local only if every publisher is), and the offered profiles are stored in the bag.

In process::

    node = RecorderNode(context=ctx, out_dir=run_dir / "bag")
    executor.add_node(node)
    ...                                 # spin
    stats = node.close()                # flushes, writes metadata.yaml

Stand-alone (stops on Ctrl-C or after ``--duration``)::

    python -m launch_scripts.recorder runs/x/bag [--topics /camera/pose ...] [--duration 60]
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import queue
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.topic_endpoint_info import TopicEndpointInfo
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import StoragePlugin, Writer, WriterError
from rosbags.typesys import Stores, get_typestore

from ap_msgs_py.errors import MsgError
from ap_msgs_py.frames import TF_TOPIC, TF_TYPE, TfFromPoses
from ap_msgs_py.runtime import light_executor
from ap_msgs_py.topics import TOPICS

__all__ = [
    "DEFAULT_TOPICS",
    "BagRecorder",
    "RecordStats",
    "RecorderError",
    "RecorderNode",
    "TopicSpec",
    "main",
    "message_class",
    "qos_from_rosbags",
    "qos_to_rosbags",
    "salvage_mcap",
]


class RecorderError(RuntimeError):
    """The bag cannot be created or written (the message names the bag and the cause)."""


class TopicSpec(NamedTuple):
    """A topic to record."""

    name: str
    """Topic name, e.g. ``/camera/color/image_raw``."""
    msgtype: str
    """Full message type, e.g. ``sensor_msgs/msg/Image``."""


DEFAULT_TOPICS: tuple[TopicSpec, ...] = tuple(
    TopicSpec(spec.name, spec.msg_type) for spec in TOPICS.values() if "/msg/" in spec.msg_type
)
"""Every topic of docs/INTERFACES.md (services are not recorded)."""


class RecordStats(NamedTuple):
    """Outcome of a recording."""

    path: Path
    """The bag directory (holds ``metadata.yaml`` and ``<name>.mcap``)."""
    counts: dict[str, int]
    """Messages written per topic."""
    dropped: int
    """Messages dropped because the write queue was full."""
    bytes_written: int
    """Serialized payload bytes written."""


def message_class(msgtype: str) -> type:
    """``'sensor_msgs/msg/Image'`` -> the rclpy message class ``sensor_msgs.msg.Image``.

    Raises:
        RecorderError: the type string is malformed or its package is not installed.
    """
    parts = msgtype.split("/")
    if len(parts) != 3 or parts[1] != "msg":
        raise RecorderError(f"message type {msgtype!r} is not of the form 'pkg/msg/Name'")
    try:
        return getattr(importlib.import_module(f"{parts[0]}.msg"), parts[2])
    except (ImportError, AttributeError) as err:
        raise RecorderError(
            f"message type {msgtype!r} is not installed (is ros-jazzy-common-interfaces in the "
            "environment?)"
        ) from err


def _ns_to_qostime(ns: int) -> QosTime:
    ns = max(0, int(ns))
    return QosTime(ns // 1_000_000_000, ns % 1_000_000_000)


def qos_to_rosbags(profile: QoSProfile) -> Qos:
    """An rclpy ``QoSProfile`` (e.g. a publisher's offered QoS) -> rosbags ``Qos``."""
    return Qos(
        history=QosHistory(int(profile.history)),
        depth=int(profile.depth),
        reliability=QosReliability(int(profile.reliability)),
        durability=QosDurability(int(profile.durability)),
        deadline=_ns_to_qostime(profile.deadline.nanoseconds),
        lifespan=_ns_to_qostime(profile.lifespan.nanoseconds),
        liveliness=QosLiveliness(int(profile.liveliness)),
        liveliness_lease_duration=_ns_to_qostime(profile.liveliness_lease_duration.nanoseconds),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


def qos_from_rosbags(offered: Sequence[Qos], depth: int) -> QoSProfile:
    """A publisher QoS compatible with every subscriber the original publishers matched.

    Always reliable (a reliable publisher matches reliable and best-effort subscribers);
    transient-local if any offered profile was (latched topics stay latched); keep-last
    ``depth``.
    """
    latched = any(q.durability == QosDurability.TRANSIENT_LOCAL for q in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def _adapted_qos(infos: Sequence[TopicEndpointInfo], depth: int) -> QoSProfile:
    """Subscription QoS that matches every discovered publisher (rosbag2's adaptation)."""
    profiles = [i.qos_profile for i in infos]
    reliable = all(p.reliability == ReliabilityPolicy.RELIABLE for p in profiles)
    latched = all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in profiles)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=max([depth, *(int(p.depth) for p in profiles)]),
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


RESERVE_BYTES = 64 * 1024
"""Space a bag keeps in a ``.reserve`` file to write its footer when the disk fills up."""

_MCAP_MAGIC = b"\x89MCAP0\r\n"


def salvage_mcap(path: str | Path) -> int:
    """Cut an MCAP file after its last complete top-level record and close it with a footer.

    For a file this recorder was writing when the disk failed: everything before the record
    that was being written stays readable (``read_bag(path)``; no summary, so readers scan).

    Returns:
        The bytes kept before the footer.

    Raises:
        OSError: the file cannot be read or rewritten.
    """
    path = Path(path)
    size = path.stat().st_size
    with path.open("r+b") as f:
        if f.read(8) != _MCAP_MAGIC:
            raise OSError(f"'{path}' does not start with the MCAP magic")
        pos = 8
        while pos + 9 <= size:
            f.seek(pos)
            head = f.read(9)
            op, length = head[0], int.from_bytes(head[1:], "little")
            if op in (0x00, 0x02) or pos + 9 + length > size:  # padding, footer, or cut off
                break
            pos += 9 + length
        f.truncate(pos)
        f.seek(pos)
        # Footer: opcode 0x02, length 20, summary start 0 (none), summary offsets 0, crc 0.
        f.write(b"\x02" + (20).to_bytes(8, "little") + bytes(20) + _MCAP_MAGIC)
    return pos


class BagRecorder:
    """A rosbag2 (MCAP) writer running in its own thread, fed through a bounded queue.

    No rclpy here: callers hand in serialized CDR bytes. ``add_topic`` and ``put`` are
    thread-safe and never block; ``close`` drains the queue and writes ``metadata.yaml``.

    Args:
        path: bag directory to create; must not exist or be empty.
        max_queue_bytes: queued payload bytes beyond which new messages are dropped (counted).

    Raises:
        RecorderError: the directory exists and is not empty, or cannot be created.
    """

    def __init__(
        self,
        path: str | Path,
        max_queue_bytes: int = 512 * 2**20,
        on_error: Callable[[str], None] | None = None,
    ) -> None:
        self.path = Path(path)
        self._on_error = on_error
        if self.path.is_dir() and not any(self.path.iterdir()):
            self.path.rmdir()  # rosbags refuses existing directories; an empty one is ours
        if self.path.exists():
            raise RecorderError(
                f"bag directory '{self.path}' already exists and is not empty; choose a new path"
            )
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._typestore = get_typestore(Stores.ROS2_JAZZY)
        self._writer = Writer(self.path, version=Writer.VERSION_LATEST,
                              storage_plugin=StoragePlugin.MCAP)
        try:
            self._writer.open()
        except (WriterError, OSError) as err:
            raise RecorderError(f"cannot create bag '{self.path}': {err}") from err
        self._reserve = self.path / ".reserve"
        try:  # room for the footer if the disk fills up (see _stop_on_error)
            self._reserve.write_bytes(bytes(RESERVE_BYTES))
        except OSError:
            self._reserve.unlink(missing_ok=True)
        self.salvaged: int | None = None
        """Messages readable in the bag after a write failure (None: no failure)."""
        self._queue: queue.SimpleQueue[tuple[Any, ...] | None] = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._queued_bytes = 0
        self._max_queue_bytes = int(max_queue_bytes)
        self._topics: dict[str, str] = {}
        self._counts: dict[str, int] = {}
        self._dropped = 0
        self._bytes_written = 0
        self._error: BaseException | None = None
        self._closed = False
        self._stats: RecordStats | None = None
        self._thread = threading.Thread(target=self._run, name=f"bag-writer:{self.path.name}",
                                        daemon=True)
        self._thread.start()

    @property
    def topics(self) -> dict[str, str]:
        """Registered topics -> message type."""
        with self._lock:
            return dict(self._topics)

    @property
    def counts(self) -> dict[str, int]:
        """Messages written so far, per topic."""
        with self._lock:
            return dict(self._counts)

    @property
    def dropped(self) -> int:
        """Messages dropped so far because the queue was full."""
        with self._lock:
            return self._dropped

    def add_topic(self, topic: str, msgtype: str, offered_qos: Sequence[Qos] = ()) -> None:
        """Register a topic (a bag connection) before its first message.

        Raises:
            RecorderError: unknown message type, topic already registered with another type,
                or the recorder is closed.
        """
        if msgtype not in self._typestore.fielddefs:
            raise RecorderError(
                f"cannot record topic '{topic}': message type {msgtype!r} is unknown to the "
                "rosbags Jazzy typestore"
            )
        with self._lock:
            if self._closed:
                raise RecorderError(f"bag '{self.path}' is closed; cannot add topic '{topic}'")
            known = self._topics.get(topic)
            if known is not None:
                if known != msgtype:
                    raise RecorderError(
                        f"topic '{topic}' is already recorded as {known}, not {msgtype}"
                    )
                return
            self._topics[topic] = msgtype
            self._counts[topic] = 0
        self._queue.put(("topic", topic, msgtype, tuple(offered_qos)))

    def put(self, topic: str, timestamp_ns: int, data: bytes) -> bool:
        """Queue one serialized message; never blocks.

        Returns:
            False if it was dropped (queue full, recorder closed or failed).

        Raises:
            RecorderError: the topic was never registered with :meth:`add_topic`.
        """
        size = len(data)
        with self._lock:
            if topic not in self._topics:
                raise RecorderError(f"topic '{topic}' was not added to bag '{self.path}'")
            if self._closed or self._error is not None or (
                self._queued_bytes + size > self._max_queue_bytes
            ):
                self._dropped += 1
                return False
            self._queued_bytes += size
        self._queue.put(("msg", topic, int(timestamp_ns), data))
        return True

    def _run(self) -> None:
        connections: dict[str, Any] = {}
        while True:
            item = self._queue.get()
            if item is None:
                break
            if item[0] == "msg":
                with self._lock:
                    self._queued_bytes -= len(item[3])
            if self._error is not None:
                continue
            try:
                if item[0] == "topic":
                    _, topic, msgtype, offered = item
                    connections[topic] = self._writer.add_connection(
                        topic, msgtype, typestore=self._typestore, serialization_format="cdr",
                        offered_qos_profiles=list(offered),
                    )
                else:
                    _, topic, stamp, data = item
                    self._writer.write(connections[topic], stamp, data)
                    with self._lock:
                        self._counts[topic] += 1
                        self._bytes_written += len(data)
            except (WriterError, OSError, KeyError) as err:
                with self._lock:
                    self._error = err
                self._stop_on_error(err)
        if self._error is not None:
            return
        try:
            self._reserve.unlink(missing_ok=True)
            self._writer.close()
        except (WriterError, OSError) as err:
            with self._lock:
                self._error = err
            self._stop_on_error(err)

    def _stop_on_error(self, err: BaseException) -> None:
        """Writing failed (disk full, read-only, removed): stop, keep what is on disk readable.

        The partial record at the end of the MCAP file is cut off and a footer written (into
        the space of the reserve file), so the file reads as a bag without a summary; the
        directory has no ``metadata.yaml``, so read the ``.mcap`` file itself.
        """
        storage = getattr(self._writer, "storage", None)
        mcap = getattr(storage, "path", None)
        bio = getattr(storage, "bio", None)
        if bio is not None:
            with contextlib.suppress(OSError, ValueError):
                bio.close()  # flushing the buffer fails again on a full disk: ignore it
        self._writer.storage = None  # abandon the writer: nothing more goes into the file
        self._reserve.unlink(missing_ok=True)
        how = "nothing could be kept"
        if mcap is not None:
            try:
                kept = salvage_mcap(mcap)
                from launch_scripts.bag_reader import BagReadError, read_bag

                try:
                    self.salvaged = sum(1 for _ in read_bag(mcap))
                    how = (f"the {self.salvaged} messages on disk ({kept} bytes) stay readable "
                           f"in '{mcap}'")
                except BagReadError as read_err:
                    how = f"the salvaged file does not read: {read_err}"
            except OSError as salvage_err:
                how = f"it could not be salvaged: {salvage_err}"
        text = (f"recorder stopped: writing bag '{self.path}' failed: {err}; {how}; "
                "the nodes keep running, further messages are dropped (counted)")
        if self._on_error is not None:
            self._on_error(text)
        else:
            print(text, file=sys.stderr, flush=True)

    def close(self, timeout_s: float = 60.0) -> RecordStats:
        """Write what is queued, close the bag, write ``metadata.yaml``. Idempotent.

        Raises:
            RecorderError: writing failed, or the queue did not drain within ``timeout_s``.
        """
        with self._lock:
            first = not self._closed
            self._closed = True
        if first:
            self._queue.put(None)
        self._thread.join(timeout_s)
        if self._thread.is_alive():
            raise RecorderError(
                f"bag '{self.path}' did not finish writing within {timeout_s} s "
                f"({self._queued_bytes} bytes still queued)"
            )
        if self._error is not None:
            kept = "" if self.salvaged is None else (
                f"; the {self.salvaged} messages written before it stay readable in the .mcap file"
            )
            raise RecorderError(f"writing bag '{self.path}' failed: {self._error}{kept}") from (
                self._error
            )
        if self._stats is None:
            self._stats = RecordStats(self.path, self.counts, self.dropped, self._bytes_written)
        return self._stats


class RecorderNode(Node):
    """Subscribes (raw CDR) to a list of topics and writes them to a rosbag2 MCAP bag.

    Topics without a publisher yet are polled for every ``poll_period_s`` and subscribed when
    one appears, with a QoS adapted to the publishers (see module docstring). Timestamps are
    the node clock's receive time, as with ``ros2 bag record``.

    Args:
        out_dir: bag directory to create (must not exist, or be empty).
        topics: what to record; default every topic of docs/INTERFACES.md.
        context: rclpy context (None: the default context).
        node_name: ROS node name.
        poll_period_s: seconds between checks for publishers of unsubscribed topics.
        qos_depth: minimum keep-last depth of the recorder's subscriptions.
        max_queue_bytes: bound on payload bytes waiting to be written.
        derive_tf: also write ``/tf`` (tf2_msgs/msg/TFMessage: map -> base_link ->
            camera_link -> camera_optical_frame) derived from /sim/odometry and /camera/pose
            (ap_msgs_py.frames; tf2_msgs is not among the PyPI wheels, so nothing publishes it).
    """

    def __init__(
        self,
        *,
        out_dir: str | Path,
        topics: Iterable[TopicSpec | tuple[str, str]] = DEFAULT_TOPICS,
        context: Context | None = None,
        node_name: str = "ap_recorder",
        poll_period_s: float = 0.2,
        qos_depth: int = 100,
        max_queue_bytes: int = 512 * 2**20,
        derive_tf: bool = True,
    ) -> None:
        specs = [TopicSpec(*t) for t in topics]
        classes = {s.name: message_class(s.msgtype) for s in specs}
        super().__init__(node_name, context=context)
        self._specs = specs
        self._classes = classes
        self._qos_depth = int(qos_depth)
        self._bag = BagRecorder(out_dir, max_queue_bytes=max_queue_bytes,
                                on_error=lambda text: self.get_logger().error(text))
        self._subs: dict[str, Any] = {}
        self._warned: set[str] = set()
        self._stats: RecordStats | None = None
        self._tf = TfFromPoses() if derive_tf else None
        self.tf_bad_input = 0
        """Pose messages that could not be turned into /tf (logged, counted, dropped)."""
        self._poll()
        self._timer = self.create_timer(poll_period_s, self._poll)

    @property
    def path(self) -> Path:
        """The bag directory."""
        return self._bag.path

    @property
    def subscribed(self) -> set[str]:
        """Topics subscribed so far (a publisher was seen)."""
        return set(self._subs)

    @property
    def counts(self) -> dict[str, int]:
        """Messages written so far, per subscribed topic."""
        return self._bag.counts

    def _callback(self, topic: str) -> Callable[[bytes], None]:
        bag = self._bag
        clock = self.get_clock()
        tf = self._tf if self._tf is not None and topic in self._tf.topics else None

        def on_message(data: bytes) -> None:
            now = clock.now().nanoseconds
            bag.put(topic, now, data)
            if tf is not None:
                self._derive_tf(tf, topic, data, now)

        return on_message

    def _derive_tf(self, tf: TfFromPoses, topic: str, data: bytes, now: int) -> None:
        try:
            out = tf.feed(topic, data)
        except MsgError as err:
            self.tf_bad_input += 1
            if self.tf_bad_input == 1 or self.tf_bad_input % 100 == 0:
                self.get_logger().warning(f"no /tf from a {topic} message "
                                          f"({self.tf_bad_input} so far): {err}")
            return
        if out is not None:
            try:
                self._bag.add_topic(TF_TOPIC, TF_TYPE)  # idempotent
                self._bag.put(TF_TOPIC, now, out)
            except RecorderError:  # closing: the bag takes no more topics
                pass

    def _poll(self) -> None:
        if self._stats is not None:
            return
        for spec in self._specs:
            if spec.name in self._subs:
                continue
            infos = self.get_publishers_info_by_topic(spec.name)
            matching = [i for i in infos if i.topic_type == spec.msgtype]
            if len(matching) != len(infos) and spec.name not in self._warned:
                self._warned.add(spec.name)
                other = sorted({i.topic_type for i in infos} - {spec.msgtype})
                self.get_logger().warning(
                    f"topic '{spec.name}' has publishers of type {other}; recording only "
                    f"{spec.msgtype}"
                )
            if not matching:
                continue
            self._bag.add_topic(spec.name, spec.msgtype,
                                [qos_to_rosbags(i.qos_profile) for i in matching])
            self._subs[spec.name] = self.create_subscription(
                self._classes[spec.name], spec.name, self._callback(spec.name),
                _adapted_qos(matching, self._qos_depth), raw=True,
            )

    def close(self) -> RecordStats:
        """Stop subscribing, flush and close the bag. Idempotent; call before destroy_node.

        Raises:
            RecorderError: the bag could not be written.
        """
        if self._stats is None:
            for sub in self._subs.values():
                self.destroy_subscription(sub)
            self.destroy_timer(self._timer)
            self._stats = self._bag.close()
        return self._stats


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: record until Ctrl-C (or ``--duration``), then print per-topic counts."""
    args_in = list(sys.argv[1:] if argv is None else argv)
    ros_args: list[str] = []
    if "--ros-args" in args_in:
        i = args_in.index("--ros-args")
        args_in, ros_args = args_in[:i], args_in[i:]
    parser = argparse.ArgumentParser(prog="recorder", description=__doc__.splitlines()[0])
    parser.add_argument("bag", type=Path, help="bag directory to create")
    parser.add_argument("--topics", nargs="+", metavar="TOPIC",
                        help="record only these topics of the default list")
    parser.add_argument("--duration", type=float, default=None,
                        help="stop after this many seconds (default: until Ctrl-C)")
    args = parser.parse_args(args_in)
    topics = list(DEFAULT_TOPICS)
    if args.topics:
        known = {t.name: t for t in DEFAULT_TOPICS}
        unknown = [t for t in args.topics if t not in known]
        if unknown:
            parser.error(f"unknown topics {unknown}; known: {sorted(known)}")
        topics = [known[t] for t in args.topics]

    context = Context()
    rclpy.init(args=["recorder", *ros_args], context=context,
               signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()

    def _on_signal(_signum: int, _frame: Any) -> None:
        stop.set()

    signal.signal(signal.SIGINT, _on_signal)
    signal.signal(signal.SIGTERM, _on_signal)
    executor = light_executor(context)  # one thread, as before; less CPU per message
    node = None
    code = 0
    try:
        node = RecorderNode(context=context, out_dir=args.bag, topics=topics)
        executor.add_node(node)
        deadline = None if args.duration is None else time.monotonic() + args.duration
        while not stop.is_set() and context.ok():
            if deadline is not None and time.monotonic() >= deadline:
                break
            executor.spin_once(timeout_sec=0.1)
    except ExternalShutdownException:
        pass
    except RecorderError as err:
        print(f"recorder: error: {err}", file=sys.stderr)
        code = 1
    finally:
        if node is not None:
            try:
                stats = node.close()
                total = sum(stats.counts.values())
                print(f"recorder: wrote {total} messages to {stats.path} "
                      f"({stats.dropped} dropped)")
                for topic, n in sorted(stats.counts.items()):
                    print(f"  {topic}: {n}")
            except RecorderError as err:
                print(f"recorder: error: {err}", file=sys.stderr)
                code = 1
            executor.remove_node(node)
            node.destroy_node()
        executor.shutdown(timeout_sec=1.0)
        context.try_shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
