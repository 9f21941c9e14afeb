"""Shared fixtures: ROS environment per test run, a fresh Context + executor per test."""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest

# A distinct domain per test run (and per xdist worker) so parallel runs never cross-talk.
_DOMAIN = 1 + (os.getpid() % 100)


@pytest.fixture(scope="session")
def ros_env() -> dict[str, str]:
    """Environment for ROS 2: localhost discovery, Fast DDS SHM profile, own domain id."""
    from ap_msgs_py.runtime import configure_environment

    return configure_environment(domain_id=_DOMAIN)


@pytest.fixture()
def ros_ctx(ros_env: dict[str, str]) -> Iterator[tuple[object, object]]:
    """A fresh rclpy ``Context`` and ``SingleThreadedExecutor``; both torn down in finally."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    context = rclpy.Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    try:
        yield context, executor
    finally:
        for node in list(executor.get_nodes()):
            executor.remove_node(node)
            close = getattr(node, "close", None)
            if callable(close):
                close()
            node.destroy_node()
        executor.shutdown(timeout_sec=1.0)
        context.try_shutdown()
