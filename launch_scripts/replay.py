"""Play a rosbag2 (MCAP, as written by ``launch_scripts.recorder``) back on its original topics.

Messages are published as the recorded CDR bytes (rclpy's ``Publisher.publish`` accepts
serialized ``bytes``), with the recorded type of each topic, so header stamps and contents are
exactly what was recorded: a fresh mapper fed from a replay rebuilds the map offline.

Pacing: ``--rate R`` keeps the recorded inter-message timing scaled by ``R`` (2 = twice as
fast); ``--as-fast-as-possible`` publishes each message as soon as every matched subscriber
has acknowledged the previous one on that topic (reliable QoS, ``wait_for_all_acked``), so a
slow subscriber slows the replay rather than losing messages in a DDS queue; ``--max-rate HZ``
caps the message rate in either mode. Before the first message the player waits (bounded) for
a subscriber to appear.

A truncated or damaged bag raises :class:`BagReadError` naming the file, the byte offset of the
first damaged record and how many messages before it are intact.

Command line::

    python -m launch_scripts.replay runs/x/bag --as-fast-as-possible --topics /camera/pose ...
"""

from __future__ import annotations

import argparse
import mmap
import signal
import struct
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import rclpy
from rclpy.context import Context
from rclpy.duration import Duration
from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rosbags.interfaces import Qos
from rosbags.rosbag2 import Reader, ReaderError

from launch_scripts.recorder import RecorderError, message_class, qos_from_rosbags

__all__ = [
    "BagMessage",
    "BagReadError",
    "BagTopic",
    "Damage",
    "ReplayStats",
    "bag_topics",
    "locate_damage",
    "main",
    "read_bag",
    "replay",
]

_MAGIC = b"\x89MCAP0\r\n"
# MCAP opcodes (https://mcap.dev/spec): 0x01 header ... 0x0F data end; 0x80-0xFF user records.
_OP_HEADER, _OP_FOOTER, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 0x01, 0x02, 0x04, 0x05, 0x06
_OP_NAMES = {
    0x01: "header", 0x02: "footer", 0x03: "schema", 0x04: "channel", 0x05: "message",
    0x06: "chunk", 0x07: "message index", 0x08: "chunk index", 0x09: "attachment",
    0x0A: "attachment index", 0x0B: "statistics", 0x0C: "metadata", 0x0D: "metadata index",
    0x0E: "summary offset", 0x0F: "data end",
}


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


class Damage(NamedTuple):
    """Where an MCAP file stops being readable."""

    offset: int
    """Byte offset of the first bad record."""
    messages_before: int
    """Complete message records before it."""
    reason: str
    """What is wrong there."""


class ReplayStats(NamedTuple):
    """What a replay did."""

    messages: int
    """Messages published."""
    counts: dict[str, int]
    """Messages published per topic."""
    wall_s: float
    """Seconds from the first to the last publish."""
    loops: int
    """Complete passes through the bag."""
    ack_timeouts: int
    """Publishes after which a subscriber did not acknowledge within the timeout."""


# ---------------------------------------------------------------------------- reading
def _mcap_files(path: Path) -> list[Path]:
    if path.is_file():
        return [path]
    return sorted(path.glob("*.mcap"))


MAX_CHUNK_BYTES = 256 * 2**20
"""Largest decompressed MCAP chunk the structural check accepts (a zstd bomb of a few kB
could otherwise decompress to gigabytes)."""


def _zstd_decompress(data: bytes, size: int) -> bytes:
    """Decompress a chunk to at most its declared ``size`` bytes (more is damage)."""
    if sys.version_info >= (3, 14):  # pragma: no cover
        from compression import zstd
    else:
        from backports import zstd
    if size > MAX_CHUNK_BYTES:
        raise ValueError(f"declares {size} uncompressed bytes (at most {MAX_CHUNK_BYTES})")
    out = zstd.ZstdDecompressor().decompress(data, max_length=size + 1)
    if len(out) != size:
        raise ValueError(f"decompresses to {len(out)} bytes{'+' if len(out) > size else ''}, "
                         f"its header declares {size}")
    return out


def locate_damage(mcap_path: str | Path) -> Damage | None:
    """Walk an MCAP file record by record and report the first damaged or missing record.

    Checks record framing at top level and inside chunks (lengths within bounds, known
    opcodes, message records long enough and on a declared channel) and that the file ends
    with a footer and the closing magic.

    Returns:
        None if the file is structurally sound, else where and why it is not.
    """
    path = Path(mcap_path)
    with path.open("rb") as f:
        size = path.stat().st_size
        if size == 0:
            return Damage(0, 0, "the file is empty")
        with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as data:
            return _walk(data, size)


def _walk(data: Any, size: int) -> Damage | None:
    """:func:`locate_damage` on a buffer (bytes or mmap) of ``size`` bytes."""
    if data[:8] != _MAGIC:
        return Damage(0, 0, "the file does not start with the MCAP magic")
    pos, messages = 8, 0
    channels: set[int] = set()
    starts: dict[int, int] = {}  # top-level record offset -> opcode
    chunk_refs: list[int] = []  # chunk offsets named by chunk index records

    def walk_records(buf: bytes, start: int, end: int, base: int) -> Damage | None:
        """Check the records of one chunk; ``base`` maps buffer positions to file offsets."""
        nonlocal messages
        p = start
        while p < end:
            if p + 9 > end:
                return Damage(base + p, messages, "a record header is cut off")
            op, length = buf[p], struct.unpack_from("<Q", buf, p + 1)[0]
            if op == _OP_CHANNEL and p + 11 <= end:
                channels.add(struct.unpack_from("<H", buf, p + 9)[0])
            if op == _OP_MESSAGE:
                if length < 22 or p + 9 + length > end:
                    return Damage(base + p, messages,
                                  f"message record of length {length} does not fit its chunk")
                if struct.unpack_from("<H", buf, p + 9)[0] not in channels:
                    return Damage(base + p, messages, "message on an undeclared channel")
                messages += 1
            elif op not in (0x03, 0x04) or p + 9 + length > end:
                return Damage(base + p, messages,
                              f"unexpected record (opcode 0x{op:02x}, length {length}) in chunk")
            p += 9 + length
        return None

    while True:
        if pos + 9 > size:
            return Damage(pos, messages, "the file ends without a footer (truncated: the "
                          "recorder did not close the bag)")
        op, length = data[pos], struct.unpack_from("<Q", data, pos + 1)[0]
        name = _OP_NAMES.get(op)
        if name is None and op < 0x80:
            return Damage(pos, messages, f"unknown record opcode 0x{op:02x}")
        end = pos + 9 + length
        if end > size:
            return Damage(pos, messages, f"{name or 'user'} record of {length} bytes runs past "
                          f"the end of the file ({size} bytes): truncated")
        if op == _OP_CHANNEL and length >= 2:
            channels.add(struct.unpack_from("<H", data, pos + 9)[0])
        elif op == _OP_MESSAGE:
            if length < 22:
                return Damage(pos, messages, f"message record of length {length} < 22")
            messages += 1
        elif op == _OP_CHUNK:
            body = pos + 9
            if length < 40:
                return Damage(pos, messages, f"chunk record of length {length} < 40")
            (clen,) = struct.unpack_from("<I", data, body + 28)
            cname = data[body + 32: body + 32 + clen].decode("utf-8", "replace")
            rstart = body + 32 + clen + 8
            if rstart > end:
                return Damage(pos, messages, "chunk header runs past the chunk record")
            (rlen,) = struct.unpack_from("<Q", data, rstart - 8)
            if rstart + rlen > end:
                return Damage(pos, messages, "chunk records run past the chunk record")
            raw = data[rstart: rstart + rlen]
            if cname == "zstd":
                try:
                    raw = _zstd_decompress(raw, struct.unpack_from("<Q", data, body + 16)[0])
                except Exception as err:  # noqa: BLE001 - any decoder failure is damage
                    return Damage(pos, messages, f"zstd chunk does not decompress: {err}")
                damage = walk_records(raw, 0, len(raw), 0)
                if damage is not None:  # offsets inside a compressed chunk: report the chunk
                    damage = damage._replace(offset=pos, reason=f"in the chunk: {damage.reason}")
            elif cname == "":
                damage = walk_records(data, rstart, rstart + rlen, 0)
            else:
                return Damage(pos, messages, f"unsupported chunk compression {cname!r}")
            if damage is not None:
                return damage
        elif op == 0x08 and length >= 24:  # chunk index: chunk_start_offset at byte 16
            chunk_refs.append(struct.unpack_from("<Q", data, pos + 9 + 16)[0])
        elif op == _OP_FOOTER:
            if data[end:end + 8] != _MAGIC:
                return Damage(end, messages, "the footer is not followed by the closing magic")
            # Readers follow these offsets; each must be 0 (none) or a record seen above.
            refs = ([("summary", o) for o in struct.unpack_from("<QQ", data, pos + 9)]
                    if length >= 16 else [])
            refs += [("chunk", o) for o in chunk_refs]
            for what, off in refs:
                if off and (off not in starts or (what == "chunk" and starts[off] != _OP_CHUNK)):
                    return Damage(pos, messages, f"the {what} offset {off} in the summary does "
                                  "not point at a record")
            return None
        starts[pos] = op
        pos = end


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


# ---------------------------------------------------------------------------- playing
class _Spinner:
    """Spins an executor in a background thread while the replay publishes."""

    def __init__(self, executor: Executor | None) -> None:
        self._executor = executor
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def __enter__(self) -> _Spinner:
        if self._executor is not None:
            self._thread = threading.Thread(target=self._run, name="replay-spin", daemon=True)
            self._thread.start()
        return self

    def _run(self) -> None:
        assert self._executor is not None
        while not self._stop.is_set():
            self._executor.spin_once(timeout_sec=0.02)

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)


def _sleep_until(deadline: float, stop: threading.Event) -> None:
    while not stop.is_set():
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            return
        stop.wait(min(remaining, 0.1))


def replay(
    bag: str | Path,
    *,
    context: Context | None = None,
    executor: Executor | None = None,
    rate: float | None = 1.0,
    topics: Sequence[str] | None = None,
    max_rate: float | None = None,
    loops: int = 1,
    wait_for_subscribers_s: float = 10.0,
    queue_depth: int = 100,
    ack_timeout_s: float = 5.0,
    stop: threading.Event | None = None,
    node_name: str = "ap_replay",
    on_message: Callable[[BagMessage], None] | None = None,
) -> ReplayStats:
    """Publish a bag's messages on their recorded topics and types.

    Args:
        bag: bag directory or ``.mcap`` file.
        context: rclpy context (initialised) to create the player node in; None = default.
        executor: if given, the player node is added to it and it is spun in a background
            thread during the replay (so in-process subscribers on it receive messages); the
            caller must not spin it concurrently.
        rate: time scale of the recorded timing; None = as fast as subscribers acknowledge.
        topics: play only these topics (each must be in the bag).
        max_rate: cap on messages per second (None = no cap).
        loops: passes through the bag; 0 = until ``stop`` is set.
        wait_for_subscribers_s: wait this long at most for a first subscriber (0 = don't).
        queue_depth: keep-last depth of the reliable publishers.
        ack_timeout_s: as-fast mode: how long to wait for acknowledgements per message.
        stop: set it (another thread, a signal handler) to end the replay early.
        node_name: name of the player node.
        on_message: called after each publish (progress reporting).

    Returns:
        Counts and timing of what was published.

    Raises:
        BagReadError: the bag is missing, truncated or damaged (detected before the first
            publish), or a requested topic is not in it.
        ValueError: invalid pacing arguments.
    """
    if rate is not None and not rate > 0:
        raise ValueError(f"rate must be > 0 (or None for as fast as possible), got {rate}")
    if max_rate is not None and not max_rate > 0:
        raise ValueError(f"max_rate must be > 0 messages/s, got {max_rate}")
    if loops < 0:
        raise ValueError(f"loops must be >= 0 (0 = forever), got {loops}")
    path = Path(bag)
    stop = stop or threading.Event()
    info = {t.name: t for t in bag_topics(path)}
    if topics is not None:
        missing = sorted(set(topics) - set(info))
        if missing:
            raise BagReadError(f"bag '{path}' has no topics {missing}; it has {sorted(info)}",
                               file=path)
        info = {k: v for k, v in info.items() if k in set(topics)}
    try:
        classes = {name: message_class(t.msgtype) for name, t in info.items()}
    except RecorderError as err:
        raise BagReadError(f"bag '{path}': {err}", file=path) from err

    node = Node(node_name, context=context)
    pubs = {
        name: node.create_publisher(classes[name], name,
                                    qos_from_rosbags(t.offered_qos, queue_depth))
        for name, t in info.items()
    }
    if executor is not None:
        executor.add_node(node)
    counts = dict.fromkeys(pubs, 0)
    ack_timeouts = 0
    done_loops = 0
    first_pub = last_pub = 0.0
    try:
        with _Spinner(executor):
            _wait_for_subscribers(pubs, wait_for_subscribers_s, stop, node)
            min_dt = 0.0 if max_rate is None else 1.0 / max_rate
            ack = Duration(seconds=ack_timeout_s)
            last = -float("inf")
            while not stop.is_set() and (loops == 0 or done_loops < loops):
                t0_wall = t0_bag = None
                published_before = sum(counts.values())
                for msg in read_bag(path, list(pubs)):
                    if stop.is_set():
                        break
                    if rate is not None:
                        if t0_bag is None:
                            t0_wall, t0_bag = time.monotonic(), msg.timestamp_ns
                        _sleep_until(t0_wall + (msg.timestamp_ns - t0_bag) * 1e-9 / rate, stop)
                    if min_dt:
                        _sleep_until(last + min_dt, stop)
                    if stop.is_set():
                        break
                    pub = pubs[msg.topic]
                    pub.publish(msg.data)
                    last = time.monotonic()
                    if not first_pub:
                        first_pub = last
                    last_pub = last
                    counts[msg.topic] += 1
                    if rate is None and pub.get_subscription_count() > 0:
                        if not pub.wait_for_all_acked(ack):
                            ack_timeouts += 1
                    if on_message is not None:
                        on_message(msg)
                else:
                    done_loops += 1
                    if sum(counts.values()) == published_before:
                        break  # nothing to play: do not loop forever on an empty selection
            # Let subscribers take the last messages before the publishers go away.
            for pub in pubs.values():
                if pub.get_subscription_count() > 0:
                    pub.wait_for_all_acked(ack)
    finally:
        if executor is not None:
            executor.remove_node(node)
        node.destroy_node()
    return ReplayStats(sum(counts.values()), counts, last_pub - first_pub, done_loops,
                       ack_timeouts)


def _wait_for_subscribers(pubs: dict[str, Any], timeout_s: float, stop: threading.Event,
                          node: Node) -> None:
    """Wait for a first subscriber, then until the matched set is stable for 0.3 s."""
    if timeout_s <= 0 or not pubs:
        return
    deadline = time.monotonic() + timeout_s
    matched: frozenset[str] = frozenset()
    stable_since = time.monotonic()
    while not stop.is_set() and time.monotonic() < deadline:
        now_matched = frozenset(n for n, p in pubs.items() if p.get_subscription_count() > 0)
        if now_matched != matched:
            matched, stable_since = now_matched, time.monotonic()
        elif matched and time.monotonic() - stable_since >= 0.3:
            return
        stop.wait(0.02)
    if not matched:
        node.get_logger().warning(
            f"no subscriber on any of {len(pubs)} topics after {timeout_s:.1f} s; playing anyway"
        )


def main(argv: Sequence[str] | None = None) -> int:
    """Command line entry point; returns the exit code (2 for an unreadable bag)."""
    args_in = list(sys.argv[1:] if argv is None else argv)
    ros_args: list[str] = []
    if "--ros-args" in args_in:
        i = args_in.index("--ros-args")
        args_in, ros_args = args_in[:i], args_in[i:]
    parser = argparse.ArgumentParser(prog="replay", description=__doc__.splitlines()[0])
    parser.add_argument("bag", type=Path, help="bag directory or .mcap file")
    pace = parser.add_mutually_exclusive_group()
    pace.add_argument("--rate", type=float, default=1.0,
                      help="time scale of the recorded timing (default 1.0)")
    pace.add_argument("--as-fast-as-possible", action="store_true",
                      help="publish as fast as subscribers acknowledge")
    parser.add_argument("--max-rate", type=float, default=None, metavar="HZ",
                        help="at most this many messages per second")
    parser.add_argument("--topics", nargs="+", metavar="TOPIC", help="play only these topics")
    parser.add_argument("--loop", action="store_true", help="repeat until Ctrl-C")
    parser.add_argument("--wait-subscribers", type=float, default=10.0, metavar="S",
                        help="wait at most S seconds for a first subscriber (default 10)")
    parser.add_argument("--list", action="store_true", help="print the bag's topics and exit")
    args = parser.parse_args(args_in)
    if args.rate is not None and args.rate <= 0:
        parser.error("--rate must be > 0")
    try:
        if args.list:
            for t in bag_topics(args.bag):
                print(f"{t.name}  {t.msgtype}  {t.count}")
            return 0
        bag_topics(args.bag)  # fail on an unreadable bag before starting ROS
    except BagReadError as err:
        print(f"replay: error: {err}", file=sys.stderr)
        return 2

    context = Context()
    rclpy.init(args=["replay", *ros_args], context=context,
               signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()

    def _on_signal(_signum: int, _frame: Any) -> None:
        stop.set()

    signal.signal(signal.SIGINT, _on_signal)
    signal.signal(signal.SIGTERM, _on_signal)
    try:
        stats = replay(
            args.bag, context=context,
            rate=None if args.as_fast_as_possible else args.rate,
            topics=args.topics, max_rate=args.max_rate, loops=0 if args.loop else 1,
            wait_for_subscribers_s=args.wait_subscribers, stop=stop,
        )
    except BagReadError as err:
        print(f"replay: error: {err}", file=sys.stderr)
        return 2
    finally:
        context.try_shutdown()
    print(f"replay: published {stats.messages} messages in {stats.wall_s:.2f} s "
          f"({stats.loops} complete passes, {stats.ack_timeouts} acknowledgement timeouts)")
    for topic, n in sorted(stats.counts.items()):
        print(f"  {topic}: {n}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
