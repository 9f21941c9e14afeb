"""Process environment for ROS 2 in this project (no rclpy import).

``python -m ap_msgs_py.environment`` prints ``export`` lines for a shell::

    source <(.venv/bin/python -m ap_msgs_py.environment --domain-id 7)
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from importlib import resources

__all__ = ["ConfigError", "configure_environment", "fastdds_profile_path", "main"]

_PROFILE = "fastdds_shm.xml"


class ConfigError(ValueError):
    """A node's parameters or the process environment do not form a valid configuration."""


def fastdds_profile_path() -> str:
    """Path of the shipped Fast DDS profile with a 16 MB shared-memory segment."""
    return str(resources.files("ap_msgs_py") / "profiles" / _PROFILE)


def configure_environment(
    domain_id: int | None = None, *, shared_memory: bool = True, localhost: bool = True
) -> dict[str, str]:
    """Set the environment every process of this project runs ROS 2 with.

    Must be called before ``rclpy.init`` (the middleware reads these at start-up). Child
    processes started afterwards inherit the variables.

    Args:
        domain_id: ``ROS_DOMAIN_ID`` to use; None keeps the current one (default 0).
        shared_memory: select the shipped Fast DDS profile (16 MB shared-memory segment).
        localhost: keep discovery on this machine (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``).

    Returns:
        The variables that were set.
    """
    env = {"RMW_IMPLEMENTATION": "rmw_fastrtps_cpp"}
    if localhost:
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    if domain_id is not None:
        if not 0 <= int(domain_id) <= 232:
            raise ConfigError(f"ROS_DOMAIN_ID must be in 0..232, got {domain_id}")
        env["ROS_DOMAIN_ID"] = str(int(domain_id))
    if shared_memory:
        env["FASTRTPS_DEFAULT_PROFILES_FILE"] = fastdds_profile_path()
    else:
        os.environ.pop("FASTRTPS_DEFAULT_PROFILES_FILE", None)
    os.environ.update(env)
    return env


def main(argv: Sequence[str] | None = None) -> int:
    """Print the variables as shell ``export`` lines."""
    p = argparse.ArgumentParser(prog="python -m ap_msgs_py.environment", description=__doc__)
    p.add_argument("--domain-id", type=int, default=None)
    p.add_argument("--no-shm", action="store_true", help="do not select the SHM profile")
    p.add_argument("--subnet", action="store_true", help="discover peers on the subnet too")
    args = p.parse_args(argv)
    env = configure_environment(
        args.domain_id, shared_memory=not args.no_shm, localhost=not args.subnet
    )
    for key, value in sorted(env.items()):
        print(f"export {key}={value}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
