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
first damaged record and how many messages before it are intact. Reading the bag is
:mod:`launch_scripts.bag_reader`'s job (its structural check, :mod:`launch_scripts.mcap_check`);
this module paces and publishes, and holds the command line. The reading names
(``BagReadError``, ``read_bag``, ``bag_topics``, ...) are importable from here too.

Command line::

    python -m launch_scripts.replay runs/x/bag --as-fast-as-possible --topics /camera/pose ...
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import rclpy
from rclpy.context import Context
from rclpy.duration import Duration
from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

# Reading and checking bags lives in bag_reader / mcap_check; re-exported for importers.
from launch_scripts.bag_reader import (
    BagMessage,
    BagReadError,
    BagTopic,
    bag_topics,
    read_bag,
)
from launch_scripts.mcap_check import Damage, locate_damage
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
