from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
import textwrap
import time

import pytest

from ap_msgs_py import runtime


@dataclasses.dataclass(frozen=True)
class _Cfg:
    width: int = 32
    """Image width, pixels."""
    rate: float = 2.0
    """Camera rate, Hz."""
    name: str = "x"
    """A name."""
    flag: bool = False
    """A switch."""
    bounds: tuple[float, ...] = (0.0, 1.0)
    """Two numbers."""

    def __post_init__(self) -> None:
        if self.width <= 0:
            raise ValueError(f"width must be > 0, got {self.width}")


def test_field_docs_reads_docstrings_under_fields() -> None:
    docs = runtime.field_docs(_Cfg)
    assert docs["width"] == "Image width, pixels."
    assert docs["bounds"] == "Two numbers."


def test_configure_environment_sets_localhost_profile_and_domain(monkeypatch) -> None:
    for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "FASTRTPS_DEFAULT_PROFILES_FILE"):
        monkeypatch.delenv(k, raising=False)
    env = runtime.configure_environment(domain_id=17)
    assert os.environ["ROS_DOMAIN_ID"] == "17"
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    profile = env["FASTRTPS_DEFAULT_PROFILES_FILE"]
    assert os.path.isfile(profile)
    assert "16777216" in open(profile).read()
    with pytest.raises(runtime.ConfigError, match="ROS_DOMAIN_ID"):
        runtime.configure_environment(domain_id=999)


def test_claimed_domains_are_never_shared_between_runs(tmp_path) -> None:
    import subprocess
    import sys

    from ap_msgs_py.environment import claim_domain

    # Another process holds 3 of the 4 ids of a range: this one gets the fourth, and then
    # none is left (its own claim counts too).
    holder = subprocess.Popen(
        [sys.executable, "-c",
         "import sys; from ap_msgs_py.environment import claim_domain as c; "
         f"ids = [c(110, 113, {str(tmp_path)!r}) for _ in range(3)]; "
         "print(*ids, flush=True); sys.stdin.read()"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
    )
    try:
        held = {int(x) for x in holder.stdout.readline().split()}
        assert len(held) == 3 and held <= {110, 111, 112, 113}
        mine = claim_domain(110, 113, str(tmp_path))
        assert mine not in held
        with pytest.raises(runtime.ConfigError, match="every ROS_DOMAIN_ID"):
            claim_domain(110, 113, str(tmp_path))
    finally:
        holder.communicate("")
    # the holder's locks went with it
    assert claim_domain(110, 113, str(tmp_path)) in held
    with pytest.raises(runtime.ConfigError, match="0..232"):
        claim_domain(200, 300)


def test_stamp_round_trip() -> None:
    ns = 1_234_567_890_123
    assert runtime.stamp_to_ns(runtime.ns_to_stamp(ns)) == ns


def test_qos_kinds() -> None:
    from rclpy.qos import DurabilityPolicy

    assert runtime.qos("latched").durability == DurabilityPolicy.TRANSIENT_LOCAL
    with pytest.raises(runtime.ConfigError, match="unknown QoS kind"):
        runtime.qos("nope")


def test_declare_config_defaults_overrides_and_validation(ros_ctx) -> None:
    import rclpy
    from rclpy.parameter import Parameter

    context, _ = ros_ctx
    node = rclpy.create_node(
        "cfg_test",
        context=context,
        parameter_overrides=[Parameter("width", value=64), Parameter("rate", value=5)],
    )
    try:
        cfg = runtime.declare_config(node, _Cfg)
        assert cfg.width == 64 and cfg.rate == 5.0 and isinstance(cfg.rate, float)
        assert cfg.bounds == (0.0, 1.0)
        desc = node.describe_parameter("width")
        assert desc.description == "Image width, pixels."
    finally:
        node.destroy_node()
    bad = rclpy.create_node(
        "cfg_bad", context=context, parameter_overrides=[Parameter("width", value=-1)]
    )
    try:
        with pytest.raises(runtime.ConfigError, match="width must be > 0"):
            runtime.declare_config(bad, _Cfg)
    finally:
        bad.destroy_node()
    wrong = rclpy.create_node(
        "cfg_wrong", context=context, parameter_overrides=[Parameter("width", value="abc")]
    )
    try:
        with pytest.raises(runtime.ConfigError, match="parameter 'width' expects int"):
            runtime.declare_config(wrong, _Cfg)
    finally:
        wrong.destroy_node()


@dataclasses.dataclass(frozen=True)
class _Inner:
    speed: float = 0.5
    """Speed, m/s."""
    count: int = 2
    """A count."""

    def __post_init__(self) -> None:
        if self.speed <= 0:
            raise ValueError(f"_Inner.speed must be > 0, got {self.speed}")


@dataclasses.dataclass(frozen=True)
class _Outer:
    name: str = "x"
    """A name."""
    inner: _Inner = dataclasses.field(default_factory=lambda: _Inner(count=3))
    """The nested part."""


def test_declare_config_nested_fields_are_dotted_parameters(ros_ctx) -> None:
    import rclpy
    from rclpy.parameter import Parameter

    context, _ = ros_ctx
    node = rclpy.create_node(
        "cfg_nested", context=context, parameter_overrides=[Parameter("inner.speed", value=2)]
    )
    try:
        cfg = runtime.declare_config(node, _Outer)
        assert cfg == _Outer(inner=_Inner(speed=2.0, count=3))  # the factory's default count
        assert isinstance(cfg.inner.speed, float)
        assert node.get_parameter("inner.count").value == 3
        assert node.describe_parameter("inner.speed").description == "Speed, m/s."
        assert not node.has_parameter("inner")
    finally:
        node.destroy_node()
    for params, match in (
        ([Parameter("inner.speed", value=-1.0)], "_Inner.speed must be > 0"),
        ([Parameter("inner.count", value="many")], "parameter 'inner.count' expects int"),
        ([Parameter("speed", value=1.0)], "'speed' is now 'inner.speed'"),
    ):
        bad = rclpy.create_node("cfg_nested_bad", context=context, parameter_overrides=params)
        try:
            with pytest.raises(runtime.ConfigError, match=match):
                runtime.declare_config(bad, _Outer)
        finally:
            bad.destroy_node()


def test_spin_until_times_out_and_succeeds(ros_ctx) -> None:
    _, executor = ros_ctx
    t0 = time.monotonic()
    assert runtime.spin_until(executor, lambda: False, 0.2) is False
    assert time.monotonic() - t0 >= 0.19
    assert runtime.spin_until(executor, lambda: True, 5.0) is True


@pytest.mark.parametrize("light", [False, True])
def test_run_nodes_stops_cleanly_on_sigint(ros_env, tmp_path, light) -> None:
    script = tmp_path / "n.py"
    script.write_text(
        textwrap.dedent(
            """
            import sys, rclpy
            from ap_msgs_py.runtime import run_nodes
            def make(ctx):
                n = rclpy.create_node("sig_test", context=ctx)
                # busy timers: callbacks are in flight on the executor's threads at the stop
                n.create_timer(0.001, lambda: None)
                n.create_timer(0.002, lambda: sum(range(2000)))
                print("up", flush=True)
                return n
            sys.exit(run_nodes([make], sys.argv, num_threads=4, light=LIGHT))
            """
        ).replace("LIGHT", str(light))
    )
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "up"
        time.sleep(0.5)
        proc.send_signal(2)
        assert proc.wait(timeout=15) == 0
        # no callback left to run into destroyed handles ("exception was never retrieved")
        err = proc.stderr.read()
        assert "never retrieved" not in err and "Destroyable" not in err, err
    finally:
        if proc.poll() is None:
            proc.kill()


@pytest.mark.ros
def test_light_executor_runs_subscriptions_timers_and_service_calls(ros_ctx) -> None:
    """What the launcher's monitor and recorder need of it: messages, timers, a service call
    answered while it spins, and entities added after the node was."""
    from std_msgs.msg import String
    from std_srvs.srv import Trigger

    context, _ = ros_ctx
    executor = runtime.light_executor(context)
    server = runtime.rclpy.create_node("light_server", context=context)
    client_node = runtime.rclpy.create_node("light_client", context=context)
    got: list[str] = []
    ticks = [0]
    server.create_service(Trigger, "/light/save",
                          lambda _req, res: setattr(res, "success", True) or res)
    pub = server.create_publisher(String, "/light/text", runtime.qos("reliable"))
    client = client_node.create_client(Trigger, "/light/save")
    client_node.create_timer(0.05, lambda: ticks.__setitem__(0, ticks[0] + 1))
    try:
        executor.add_node(server)
        executor.add_node(client_node)
        # Subscribed after the node was added (the recorder subscribes as topics appear).
        client_node.create_subscription(String, "/light/text", lambda m: got.append(m.data),
                                        runtime.qos("reliable"))

        def spin(seconds: float, until) -> bool:
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                if until():
                    return True
                executor.spin_once(timeout_sec=0.05)
            return until()

        assert spin(5.0, lambda: pub.get_subscription_count() > 0 and client.service_is_ready())
        pub.publish(String(data="hello"))
        assert spin(5.0, lambda: got == ["hello"])
        future = client.call_async(Trigger.Request())
        assert spin(5.0, future.done) and future.result().success
        assert spin(5.0, lambda: ticks[0] >= 3)
    finally:
        executor.remove_node(server)
        executor.remove_node(client_node)
        executor.shutdown(timeout_sec=1.0)
        server.destroy_node()
        client_node.destroy_node()
