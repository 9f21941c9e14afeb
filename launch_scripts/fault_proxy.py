r"""A proxy node that forwards topics with faults: drops, delays and reorders a fraction.

Usage::

    python -m launch_scripts.fault_proxy [--fraction 0.1] [--delay-s 0.3] [--seed 0]
        [--drop-first N] [--prefix /faulty] [--topics T ...] [--duration S] [--stats FILE]
        [--domain-id N]

Each message of the given topics (default the four observation topics: colour, depth, class
image, camera pose) is received as raw CDR and republished unchanged on ``<prefix><topic>``.
With probability ``fraction`` a message gets one fault, drawn uniformly: *drop* (never
forwarded), *delay* (forwarded ``delay_s`` later) or *reorder* (held until the next message
of its topic has been forwarded, i.e. the two swap; released after 1 s if none comes).
``--drop-first N`` also drops the first N messages of each topic, before any fault is drawn:
a link that comes up late (with the simulator's initial spin lost whole, the planner has to
fly it again).
Point a node at the proxy's output by remapping, e.g. the mapper::

    python -m launch_scripts.explore --profile tiny \\
        --remap ap_mapper /camera/color/image_raw:=/faulty/camera/color/image_raw ...

Counters (per topic and in total: received, forwarded, dropped, delayed, reordered, held,
blackout) satisfy ``received = forwarded + dropped + held + blackout``; they are printed as
JSON on exit (Ctrl-C, SIGTERM or ``--duration``) and written to ``--stats FILE`` every
second.
"""

from __future__ import annotations

import argparse
import heapq
import json
import signal
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["FaultCounters", "FaultProxyNode", "main"]

FAULTS = ("drop", "delay", "reorder")
_REORDER_RELEASE_S = 1.0


@dataclass
class FaultCounters:
    """Messages of one topic (or all) through the proxy."""

    received: int = 0
    forwarded: int = 0
    dropped: int = 0
    delayed: int = 0
    reordered: int = 0
    held: int = 0
    """Delayed or reordered messages not yet forwarded."""
    blackout: int = 0
    """Messages dropped by ``drop_first`` (not faults: the link was not up yet)."""


class FaultProxyNode:
    """Forward ``topics`` to ``prefix + topic`` with seeded drop / delay / reorder faults.

    Built on a plain rclpy node (composition: :attr:`node`), so it can share an executor.
    """

    def __init__(
        self,
        *,
        context: Any = None,
        topics: Sequence[tuple[str, str]] | None = None,
        prefix: str = "/faulty",
        fraction: float = 0.1,
        delay_s: float = 0.3,
        seed: int = 0,
        drop_first: int = 0,
    ) -> None:
        import rclpy

        from ap_msgs_py import topics as t
        from ap_msgs_py.runtime import qos
        from launch_scripts.recorder import message_class

        if not 0.0 <= fraction <= 1.0 or delay_s < 0 or drop_first < 0:
            raise ValueError(f"fraction must be in [0, 1], delay_s >= 0 and drop_first >= 0, "
                             f"got {fraction}, {delay_s}, {drop_first}")
        if topics is None:
            topics = [(n, _type_of(t, n)) for n in t.OBSERVATION_TOPICS]
        self.node = rclpy.create_node("ap_fault_proxy", context=context)
        self.fraction, self.delay_s = float(fraction), float(delay_s)
        self.drop_first = int(drop_first)
        self._rng = np.random.default_rng(seed)
        self._lock = threading.Lock()
        self.counters = {name: FaultCounters() for name, _ in topics}
        self._pubs: dict[str, Any] = {}
        self._held_reorder: dict[str, tuple[float, bytes]] = {}
        self._delayed: list[tuple[float, int, str, bytes]] = []
        self._seq = 0
        for name, msgtype in topics:
            cls = message_class(msgtype)
            self._pubs[name] = self.node.create_publisher(cls, prefix + name, qos("sensor"))
            self.node.create_subscription(cls, name, self._callback(name), qos("sensor"),
                                          raw=True)
        self.node.create_timer(0.01, self._release)

    def _callback(self, topic: str):
        def on_message(data: bytes) -> None:
            self._on_message(topic, data)

        return on_message

    def _on_message(self, topic: str, data: bytes) -> None:
        now = time.monotonic()
        with self._lock:
            c = self.counters[topic]
            c.received += 1
            if c.received <= self.drop_first:
                c.blackout += 1
                return
            fault = None
            if self._rng.random() < self.fraction:
                fault = FAULTS[int(self._rng.integers(len(FAULTS)))]
            if fault == "drop":
                c.dropped += 1
                return
            if fault == "delay":
                c.delayed += 1
                c.held += 1
                self._seq += 1
                heapq.heappush(self._delayed, (now + self.delay_s, self._seq, topic, data))
                return
            held = self._held_reorder.pop(topic, None)
            if fault == "reorder":
                c.reordered += 1
                c.held += 1
                self._held_reorder[topic] = (now, data)
                if held is not None:  # two in a row: the earlier one goes now
                    self._forward(topic, held[1], was_held=True)
                return
            self._forward(topic, data)
            if held is not None:  # the held one goes after its successor: swapped
                self._forward(topic, held[1], was_held=True)

    def _forward(self, topic: str, data: bytes, was_held: bool = False) -> None:
        c = self.counters[topic]
        self._pubs[topic].publish(data)
        c.forwarded += 1
        if was_held:
            c.held -= 1

    def _release(self) -> None:
        now = time.monotonic()
        with self._lock:
            while self._delayed and self._delayed[0][0] <= now:
                _, _, topic, data = heapq.heappop(self._delayed)
                self._forward(topic, data, was_held=True)
            for topic, (t0, data) in list(self._held_reorder.items()):
                if now - t0 > _REORDER_RELEASE_S:
                    del self._held_reorder[topic]
                    self._forward(topic, data, was_held=True)

    def totals(self) -> FaultCounters:
        """All topics together."""
        with self._lock:
            total = FaultCounters()
            for c in self.counters.values():
                for k, v in asdict(c).items():
                    setattr(total, k, getattr(total, k) + v)
            return total

    def report(self) -> dict[str, Any]:
        """Counters as a JSON-able dict: ``{"total": {...}, "topics": {topic: {...}}}``."""
        total = asdict(self.totals())
        with self._lock:
            per = {k: asdict(v) for k, v in self.counters.items()}
        return {"total": total, "topics": per}


def _type_of(t: Any, name: str) -> str:
    for spec in t.TOPICS.values():
        if spec.name == name:
            return spec.msg_type
    raise ValueError(f"topic {name!r} is not in docs/INTERFACES.md; give --types")


def main(argv: Sequence[str] | None = None) -> int:
    """Command line; see the module docstring."""
    p = argparse.ArgumentParser(prog="python -m launch_scripts.fault_proxy",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("--fraction", type=float, default=0.1, help="share of faulty messages")
    p.add_argument("--delay-s", type=float, default=0.3, help="delay of a delayed message")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--drop-first", type=int, default=0, metavar="N",
                   help="drop the first N messages of each topic (a link that comes up late)")
    p.add_argument("--prefix", default="/faulty", help="output topic = prefix + input topic")
    p.add_argument("--topics", nargs="+", default=None,
                   help="input topics of docs/INTERFACES.md (default: the observations)")
    p.add_argument("--duration", type=float, default=None, help="stop after S seconds")
    p.add_argument("--stats", type=Path, default=None, help="JSON counters, every second")
    p.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID (the run's)")
    args = p.parse_args(argv)
    from ap_msgs_py.runtime import configure_environment, light_executor

    if args.domain_id is not None:
        configure_environment(domain_id=args.domain_id)

    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from ap_msgs_py import topics as t

    context = rclpy.Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    names = args.topics or list(t.OBSERVATION_TOPICS)
    try:
        specs = [(n, _type_of(t, n)) for n in names]
    except ValueError as err:
        p.error(str(err))
    try:
        proxy = FaultProxyNode(context=context, topics=specs, prefix=args.prefix,
                               fraction=args.fraction, delay_s=args.delay_s, seed=args.seed,
                               drop_first=args.drop_first)
    except ValueError as err:
        context.try_shutdown()
        p.error(str(err))
    executor = light_executor(context)  # one thread, as before; less CPU per message
    executor.add_node(proxy.node)
    end = None if args.duration is None else time.monotonic() + args.duration
    next_stats = 0.0
    try:
        while not stop.is_set() and context.ok() and (end is None or time.monotonic() < end):
            executor.spin_once(timeout_sec=0.05)
            if args.stats is not None and time.monotonic() >= next_stats:
                args.stats.write_text(json.dumps(proxy.report()))
                next_stats = time.monotonic() + 1.0
    finally:
        report = proxy.report()
        if args.stats is not None:
            args.stats.write_text(json.dumps(report))
        print(json.dumps(report), flush=True)
        executor.shutdown(timeout_sec=1.0)
        proxy.node.destroy_node()
        context.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
