"""Live Foxglove view of the node graph: a Foxglove WebSocket server fed by raw ROS messages.

Usage::

    python -m launch_scripts.foxglove_bridge --port 8765 [--topics /camera/* ...] \
        [--domain-id N] [--host 127.0.0.1]

Then open Foxglove, "Open connection", ``ws://127.0.0.1:8765`` (and docs/foxglove_layout.json).

- Every topic of the graph (or those matching ``--topics``) is advertised as a channel with
  its ``ros2msg`` schema and ``cdr`` encoding. Messages are forwarded as the serialized bytes
  the ROS subscription receives (``raw=True``): no decode / encode round trip.
- A ROS topic is subscribed only while a client watches its channel, so an idle bridge only
  polls the graph.
- ``/tf`` (``tf2_msgs/msg/TFMessage``: map -> base_link -> camera_link ->
  camera_optical_frame) is derived from ``/sim/odometry`` and ``/camera/pose``
  (:class:`ap_msgs_py.frames.TfFromPoses`); tf2_msgs is not among the PyPI ROS wheels, so no
  node publishes it on the graph.
- Between the ROS callbacks and the server there is one slot per channel: a client that cannot
  keep up gets the newest frame, not a growing queue. Overwritten messages, undecodable
  pose messages and failed sends are counted in ``/diagnostics`` (status ``foxglove_bridge``).
  The server's own per-client queue is bounded too (``--backlog`` messages, oldest dropped).
- It binds 127.0.0.1 by default. ``--host 0.0.0.0`` opens it to the network: the Foxglove
  WebSocket protocol has **no authentication**, anyone who can reach the port sees every
  topic. Use it only on a trusted network (or through an SSH tunnel).
- SIGINT / SIGTERM stop it cleanly (the launcher's supervisor sends SIGINT).
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

from launch_scripts.bridge_core import (
    BridgeError,
    ChannelSpec,
    LatestSlots,
    TopicFilter,
    channel_spec,
)

__all__ = ["DEFAULT_PORT", "FoxgloveBridge", "main"]

DEFAULT_PORT = 8765
"""Foxglove's usual WebSocket port."""
DEFAULT_HOST = "127.0.0.1"
"""Loopback only, unless ``--host`` says otherwise."""
STATUS_NAME = "foxglove_bridge"
"""Name of the bridge's status in /diagnostics."""


class _Listener:
    """foxglove ServerListener: forwards (un)subscriptions, never raises into the server."""

    def __init__(self, on_change: Callable[[int, str, bool], None], log: Callable[[str], None]):
        self._on_change = on_change
        self._log = log

    def on_subscribe(self, client: Any, channel: Any) -> None:
        try:
            self._on_change(int(client.id), str(channel.topic), True)
        except Exception as err:  # noqa: BLE001 - a client must never break the server
            self._log(f"subscribe from client {getattr(client, 'id', '?')} ignored: {err}")

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        try:
            self._on_change(int(client.id), str(channel.topic), False)
        except Exception as err:  # noqa: BLE001
            self._log(f"unsubscribe from client {getattr(client, 'id', '?')} ignored: {err}")


def start_server(host: str, port: int, listener: Any, backlog: int) -> tuple[Any, Any]:
    """Start a Foxglove WebSocket server on its own context.

    Returns:
        ``(server, foxglove_context)``.

    Raises:
        BridgeError: the port is in use or cannot be bound (the message names host and port).
    """
    import foxglove

    ctx = foxglove.Context()
    try:
        server = foxglove.start_server(
            name="active-perception", host=host, port=port, server_listener=listener,
            supported_encodings=["cdr"], context=ctx, message_backlog_size=backlog,
        )
    except RuntimeError as err:
        why = "is in use" if "in use" in str(err) else "cannot be bound"
        raise BridgeError(
            f"port {port} on {host} {why} ({err}); choose another with --port "
            "(is another bridge or Foxglove server running?)"
        ) from err
    return server, ctx


class FoxgloveBridge:
    """The ROS side of the bridge: discovery, on-demand raw subscriptions, TF, diagnostics.

    Args:
        node: an rclpy node to create subscriptions, timers and the diagnostics publisher on.
        fox_context: the foxglove ``Context`` the server serves (channels are created on it).
        topic_filter: which topics to bridge.
        poll_period_s: seconds between graph discoveries.
        filter_grace_s: after this long, filter patterns that matched nothing are reported.
        ros_tf: also publish the derived ``/tf`` on the ROS graph, for RViz (needs tf2_msgs,
            i.e. a ROS install; the PyPI wheels lack it).
        render_period_s: while a client watches one of the mapper's rendered images
            (``/mapper/render/image/*``), ask the mapper every this many seconds to render
            the newest ``/camera/pose`` (``/mapper/render/image_request``), so those panels
            show the NeRF's view of what the camera sees; nothing is requested while no one
            watches them (0: never).

    Raises:
        BridgeError: ``ros_tf`` without tf2_msgs.
    """

    def __init__(
        self,
        node: Any,
        fox_context: Any,
        topic_filter: TopicFilter | None = None,
        *,
        poll_period_s: float = 1.0,
        filter_grace_s: float = 10.0,
        diagnostics_period_s: float = 1.0,
        ros_tf: bool = False,
        render_period_s: float = 2.0,
    ) -> None:
        from diagnostic_msgs.msg import DiagnosticArray

        from ap_msgs_py import topics
        from ap_msgs_py.frames import TF_TOPIC, TF_TYPE, TfFromPoses
        from ap_msgs_py.runtime import qos

        self.node = node
        self._fox = fox_context
        self.filter = topic_filter or TopicFilter()
        self._lock = threading.Lock()
        self._watchers: dict[str, set[int]] = {}
        self._new_watch: set[str] = set()
        self.channels: dict[str, Any] = {}
        """Advertised channels, topic -> foxglove Channel."""
        self._types: dict[str, str] = {}
        self._subs: dict[str, Any] = {}
        self._rejected: set[str] = set()
        self.slots = LatestSlots()
        self.forwarded: dict[str, int] = {}
        """Messages handed to the server, per channel."""
        self.bad_input = 0
        """Messages that could not be used (undecodable poses for /tf), dropped."""
        self.send_errors = 0
        """Messages the server refused, dropped."""
        self._tf = TfFromPoses(topics.ODOMETRY, topics.CAMERA_POSE)
        self._tf_topic, self._tf_type = TF_TOPIC, TF_TYPE
        self._t0 = time.monotonic()
        self._reported_unmatched = False
        self._log_times: dict[str, float] = {}
        self._pub_diag = node.create_publisher(
            DiagnosticArray, topics.DIAGNOSTICS, qos(topics.topic_spec(topics.DIAGNOSTICS).qos)
        )
        self._grace = filter_grace_s
        self._tf_pub = None
        if ros_tf:
            try:
                from tf2_msgs.msg import TFMessage
            except ImportError as err:
                raise BridgeError(
                    "--ros-tf needs tf2_msgs (source a ROS 2 Jazzy install); the PyPI wheels "
                    "do not have it"
                ) from err
            self._tf_pub = node.create_publisher(TFMessage, TF_TOPIC, 100)
        self.render_requests = 0
        """Render requests sent to the mapper for the rendered-image channels."""
        self._render_topics = (topics.RENDER_IMAGE_COLOR, topics.RENDER_IMAGE_DEPTH,
                               topics.RENDER_IMAGE_SEMANTIC, topics.RENDER_IMAGE_UNCERTAINTY)
        self._camera_pose_topic = topics.CAMERA_POSE
        self._request_topic = topics.RENDER_IMAGE_REQUEST
        self._pose_sub: Any = None
        self._request_pub: Any = None
        self._last_pose: Any = None
        self._stop = threading.Event()
        self._sender = threading.Thread(target=self._send_loop, name="foxglove-send",
                                        daemon=True)
        self._sender.start()
        self._discover()
        self._timers = [
            node.create_timer(poll_period_s, self._discover),
            node.create_timer(0.1, self._reconcile),
            node.create_timer(diagnostics_period_s, self._publish_diagnostics),
        ]
        if render_period_s > 0:
            self._timers.append(node.create_timer(render_period_s, self._request_render))

    # ------------------------------------------------------------------ logging
    def _warn_throttled(self, key: str, text: str, period_s: float = 5.0) -> None:
        now = time.monotonic()
        if now - self._log_times.get(key, -1e9) >= period_s:
            self._log_times[key] = now
            self.node.get_logger().warning(text)

    # ------------------------------------------------------------------ clients
    def on_client(self, client_id: int, topic: str, subscribed: bool) -> None:
        """A client (un)subscribed ``topic`` (called from the server's thread)."""
        with self._lock:
            watchers = self._watchers.setdefault(topic, set())
            if subscribed:
                if client_id not in watchers:
                    self._new_watch.add(topic)
                watchers.add(client_id)
            else:
                watchers.discard(client_id)

    def watched(self, topic: str) -> bool:
        """Whether some client watches ``topic``."""
        with self._lock:
            return bool(self._watchers.get(topic))

    @property
    def clients(self) -> int:
        """Clients that watch at least one channel."""
        with self._lock:
            return len(set().union(*self._watchers.values())) if self._watchers else 0

    # ------------------------------------------------------------------ discovery
    def _advertise(self, spec: ChannelSpec) -> None:
        from foxglove import Channel, Schema

        self.channels[spec.topic] = Channel(
            spec.topic,
            schema=Schema(name=spec.schema_name, encoding=spec.schema_encoding,
                          data=spec.schema),
            message_encoding=spec.message_encoding,
            context=self._fox,
        )
        self._types[spec.topic] = spec.schema_name

    def _discover(self) -> None:
        try:
            graph = dict(self.node.get_topic_names_and_types())
        except Exception as err:  # noqa: BLE001 - the graph query must not end the bridge
            self._warn_throttled("graph", f"cannot list the graph's topics: {err}")
            return
        wanted: dict[str, str] = {}
        for name, types in graph.items():
            if name == self._tf_topic or not self.filter.matches(name):
                continue
            if len(types) != 1:
                if name not in self._rejected:
                    self._rejected.add(name)
                    self.node.get_logger().warning(
                        f"topic '{name}' has several types {types}; not bridged")
                continue
            wanted[name] = types[0]
        from ap_msgs_py import topics

        if topics.ODOMETRY in graph and self.filter.matches(self._tf_topic):
            wanted[self._tf_topic] = self._tf_type
        for name, msgtype in wanted.items():
            if self._types.get(name) == msgtype or name in self._rejected:
                continue
            if name in self.channels:  # the type changed: re-advertise
                self._close_channel(name)
            try:
                self._advertise(channel_spec(name, msgtype))
            except BridgeError as err:
                self._rejected.add(name)
                self.node.get_logger().warning(f"not bridging '{name}': {err}")
        for name in [n for n in self.channels if n not in wanted]:
            self._close_channel(name)
        if (
            not self._reported_unmatched
            and self.filter.unmatched()
            and time.monotonic() - self._t0 > self._grace
        ):
            self._reported_unmatched = True
            self.node.get_logger().warning(
                f"topic filter {self.filter.unmatched()} matched no topic of the graph "
                f"within {self._grace:.0f} s (topics seen: {sorted(graph)})"
            )

    def _close_channel(self, name: str) -> None:
        ch = self.channels.pop(name, None)
        self._types.pop(name, None)
        self.slots.discard([name])
        if ch is not None:
            try:
                ch.close()
            except Exception as err:  # noqa: BLE001
                self._warn_throttled("close", f"closing channel '{name}' failed: {err}")

    # ------------------------------------------------------------------ subscriptions
    def _sources(self) -> tuple[dict[str, str], set[str]]:
        """ROS topics that must be subscribed now, and the latched ones newly watched."""
        with self._lock:
            watched = {t for t, w in self._watchers.items() if w}
            fresh = set(self._new_watch)
            self._new_watch.clear()
        need: dict[str, str] = dict(self._tf.topics) if self._tf_pub is not None else {}
        for t in watched:
            if t == self._tf_topic:
                for src, msgtype in self._tf.topics.items():
                    need[src] = msgtype
            elif t in self._types:
                need[t] = self._types[t]
        return need, fresh

    def _reconcile(self) -> None:
        from rclpy.qos import DurabilityPolicy

        need, fresh = self._sources()
        for name in [n for n in self._subs if n not in need]:
            self.node.destroy_subscription(self._subs.pop(name))
        for name, msgtype in need.items():
            sub = self._subs.get(name)
            if sub is not None:
                latched = sub.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
                if not (latched and name in fresh):
                    continue
                # A new client of a latched topic: resubscribe so it gets the last message.
                self.node.destroy_subscription(self._subs.pop(name))
            try:
                self._subs[name] = self._subscribe(name, msgtype)
            except Exception as err:  # noqa: BLE001 - e.g. the type's package is missing
                self._rejected.add(name)
                self._close_channel(name)
                self.node.get_logger().warning(f"cannot subscribe '{name}': {err}")

    def _subscribe(self, name: str, msgtype: str) -> Any:
        from launch_scripts.recorder import message_class

        return self.node.create_subscription(
            message_class(msgtype), name, self._callback(name),
            _adapted_qos(self.node.get_publishers_info_by_topic(name)), raw=True,
        )

    def _callback(self, topic: str) -> Callable[[bytes], None]:
        clock = self.node.get_clock()
        tf_input = topic in self._tf.topics

        def on_message(data: bytes) -> None:
            now = clock.now().nanoseconds
            if self.watched(topic):
                self.slots.put(topic, data, now)
            if tf_input and (self._tf_pub is not None or self.watched(self._tf_topic)):
                self._feed_tf(topic, data, now)

        return on_message

    def _feed_tf(self, topic: str, data: bytes, now: int) -> None:
        from ap_msgs_py.errors import MsgError

        try:
            tf = self._tf.feed(topic, data)
        except MsgError as err:
            self.bad_input += 1
            self._warn_throttled("tf", f"dropped a {topic} message for /tf: {err}")
            return
        if tf is None:
            return
        if self.watched(self._tf_topic):
            self.slots.put(self._tf_topic, tf, now)
        if self._tf_pub is not None:
            self._tf_pub.publish(tf)

    # ------------------------------------------------------------------ rendered images
    def _request_render(self) -> None:
        """Ask the mapper to render the newest camera pose while its images are watched."""
        from geometry_msgs.msg import PoseStamped

        from ap_msgs_py.runtime import qos

        if not any(self.watched(t) for t in self._render_topics):
            if self._pose_sub is not None:  # no one watches: cost nothing
                self.node.destroy_subscription(self._pose_sub)
                self._pose_sub, self._last_pose = None, None
            return
        if self._pose_sub is None:
            self._pose_sub = self.node.create_subscription(
                PoseStamped, self._camera_pose_topic, self._on_pose, 10)
            self._request_pub = self._request_pub or self.node.create_publisher(
                PoseStamped, self._request_topic, qos("reliable"))
        pose = self._last_pose
        if pose is None:
            return
        req = PoseStamped()
        req.header.stamp = self.node.get_clock().now().to_msg()  # the request id
        req.header.frame_id = pose.header.frame_id or "map"
        req.pose = pose.pose
        self._request_pub.publish(req)
        self.render_requests += 1

    def _on_pose(self, msg: Any) -> None:
        self._last_pose = msg

    # ------------------------------------------------------------------ sending
    def _send_loop(self) -> None:
        while not self._stop.is_set():
            for item in self.slots.take(timeout_s=0.2):
                ch = self.channels.get(item.key)
                if ch is None:
                    continue
                try:
                    ch.log(item.data, log_time=item.log_time_ns)
                    self.forwarded[item.key] = self.forwarded.get(item.key, 0) + 1
                except Exception as err:  # noqa: BLE001 - one bad send must not stop the rest
                    self.send_errors += 1
                    self._warn_throttled("send", f"sending on '{item.key}' failed: {err}")

    # ------------------------------------------------------------------ diagnostics
    def figures(self) -> dict[str, object]:
        """Counters of the bridge (also published on /diagnostics)."""
        out: dict[str, object] = {
            "clients": self.clients,
            "channels": len(self.channels),
            "subscribed": len(self._subs),
            "forwarded": sum(self.forwarded.values()),
            "dropped": self.slots.total_dropped(),
            "bad_input": self.bad_input,
            "send_errors": self.send_errors,
            "render_requests": self.render_requests,
            "unmatched_filters": " ".join(self.filter.unmatched()),
        }
        for topic, n in sorted(dict(self.slots.dropped).items()):
            out[f"dropped {topic}"] = n
        return out

    def _publish_diagnostics(self) -> None:
        from ap_msgs_py.diagnostics import OK, WARN, figures_to_diagnostics

        figs = self.figures()
        unmatched = self._reported_unmatched and bool(self.filter.unmatched())
        level = WARN if unmatched else OK
        message = "topic filter matches nothing" if unmatched else "serving"
        self._pub_diag.publish(figures_to_diagnostics(
            STATUS_NAME, figs, self.node.get_clock().now().to_msg(), level, message))

    def close(self) -> None:
        """Stop sending and unsubscribe (the node and server are closed by their owner)."""
        self._stop.set()
        self.slots.close()
        self._sender.join(timeout=2.0)
        for timer in self._timers:
            timer.cancel()
        for sub in self._subs.values():
            self.node.destroy_subscription(sub)
        self._subs.clear()
        if self._pose_sub is not None:
            self.node.destroy_subscription(self._pose_sub)
            self._pose_sub = None
        for name in list(self.channels):
            self._close_channel(name)


def _adapted_qos(infos: Sequence[Any]) -> Any:
    """Subscription QoS that matches every publisher: reliable / latched only if all are."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    profiles = [i.qos_profile for i in infos]
    reliable = bool(profiles) and all(
        p.reliability == ReliabilityPolicy.RELIABLE for p in profiles)
    latched = bool(profiles) and all(
        p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in profiles)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=1 if latched else 2,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m launch_scripts.foxglove_bridge",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("--port", type=int, default=DEFAULT_PORT, help="WebSocket port (8765)")
    p.add_argument(
        "--host", default=DEFAULT_HOST,
        help="address to bind (default 127.0.0.1). WARNING: the Foxglove protocol has no "
        "authentication; another address exposes every topic to whoever can reach it",
    )
    p.add_argument("--topics", nargs="+", metavar="TOPIC",
                   help="bridge only these topics (names or globs such as '/camera/*')")
    p.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID to join")
    p.add_argument("--poll-period", type=float, default=1.0,
                   help="seconds between graph discoveries")
    p.add_argument("--ros-tf", action="store_true",
                   help="also publish the derived /tf on the ROS graph for RViz (needs a ROS "
                   "install with tf2_msgs)")
    p.add_argument("--filter-grace", type=float, default=10.0,
                   help="seconds after which --topics patterns that matched nothing are reported")
    p.add_argument("--backlog", type=int, default=32,
                   help="messages queued per client before the oldest is dropped")
    p.add_argument("--render-period", type=float, default=2.0,
                   help="seconds between render requests for the newest camera pose while a "
                   "client watches /mapper/render/image/* (0: never)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns 0 after a clean stop, 2 on a bad argument or a port in use."""
    args = _parser().parse_args(argv)
    if (not 0 <= args.port <= 65535 or args.backlog < 1 or args.poll_period <= 0
            or not args.render_period >= 0):
        print("foxglove_bridge: error: --port must be 0..65535, --backlog >= 1, "
              "--poll-period > 0, --render-period >= 0", file=sys.stderr)
        return 2
    try:
        topic_filter = TopicFilter(args.topics)
    except BridgeError as err:
        print(f"foxglove_bridge: error: {err}", file=sys.stderr)
        return 2
    from ap_msgs_py.environment import ConfigError, configure_environment

    try:
        configure_environment(domain_id=args.domain_id)
    except ConfigError as err:
        print(f"foxglove_bridge: error: {err}", file=sys.stderr)
        return 2
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions

    from ap_msgs_py.runtime import light_executor

    holder: list[FoxgloveBridge] = []
    pending: list[tuple[int, str, bool]] = []

    def on_change(client: int, topic: str, subscribed: bool) -> None:
        if holder:
            holder[0].on_client(client, topic, subscribed)
        else:
            pending.append((client, topic, subscribed))

    def log(text: str) -> None:
        print(f"foxglove_bridge: {text}", file=sys.stderr, flush=True)

    try:
        server, fox_ctx = start_server(args.host, args.port, _Listener(on_change, log),
                                       args.backlog)
    except BridgeError as err:
        print(f"foxglove_bridge: error: {err}", file=sys.stderr)
        return 2
    if args.host not in ("127.0.0.1", "localhost", "::1"):
        log(f"WARNING: listening on {args.host}: the Foxglove WebSocket protocol has no "
            "authentication; anyone who can reach this port sees every topic")
    stop = threading.Event()

    def _on_signal(_signum: int, _frame: Any) -> None:
        stop.set()

    signal.signal(signal.SIGINT, _on_signal)
    signal.signal(signal.SIGTERM, _on_signal)
    context = Context()
    rclpy.init(args=["foxglove_bridge"], context=context,
               signal_handler_options=SignalHandlerOptions.NO)
    executor = light_executor(context)  # one thread, as before; less CPU per message
    node = Node("foxglove_bridge", context=context)
    bridge = None
    try:
        bridge = FoxgloveBridge(node, fox_ctx, topic_filter, poll_period_s=args.poll_period,
                                filter_grace_s=args.filter_grace, ros_tf=args.ros_tf,
                                render_period_s=args.render_period)
        holder.append(bridge)
        for change in pending:
            bridge.on_client(*change)
        executor.add_node(node)
        print(f"foxglove_bridge: serving ws://{args.host}:{server.port}", flush=True)
        while not stop.is_set() and context.ok():
            executor.spin_once(timeout_sec=0.1)
    except BridgeError as err:
        print(f"foxglove_bridge: error: {err}", file=sys.stderr)
        return 2
    finally:
        if bridge is not None:
            bridge.close()
        server.stop()
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        context.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
