"""Process environment for ROS 2 in this project (no rclpy import).

``python -m ap_msgs_py.environment`` prints ``export`` lines for a shell::

    source <(.venv/bin/python -m ap_msgs_py.environment --domain-id 7)
"""

from __future__ import annotations

import argparse
import fcntl
import os
import random
import sys
import tempfile
from collections.abc import Sequence
from importlib import resources

__all__ = [
    "ConfigError",
    "claim_domain",
    "configure_environment",
    "fastdds_profile_path",
    "main",
]

_PROFILE = "fastdds_shm.xml"


class ConfigError(ValueError):
    """A node's parameters or the process environment do not form a valid configuration."""


def fastdds_profile_path() -> str:
    """Path of the shipped Fast DDS profile with a 16 MB shared-memory segment."""
    return str(resources.files("ap_msgs_py") / "profiles" / _PROFILE)


_CLAIMS: dict[str, int] = {}
"""Lock file path -> its open descriptor, the claim (held for the life of the process)."""


def claim_domain(low: int = 101, high: int = 232, lock_dir: str | None = None) -> int:
    """A ``ROS_DOMAIN_ID`` in [low, high] that no other run on this machine holds.

    Each id is claimed by an exclusive ``flock`` on ``ap_ros_domain_<id>.lock`` in the
    temporary directory, held until this process exits (the kernel drops it then, even on
    a crash). Runs started at the same time (a benchmark's two explorations, say) used to
    draw their ids at random and could draw the same one; their nodes then talked to each
    other's.

    Raises:
        ConfigError: every id in the range is held, or the range is not within 0..232.
    """
    if not 0 <= low <= high <= 232:
        raise ConfigError(f"domain range must lie within 0..232, got {low}..{high}")
    folder = lock_dir or tempfile.gettempdir()
    ids = list(range(low, high + 1))
    random.SystemRandom().shuffle(ids)
    for domain in ids:
        path = os.path.join(folder, f"ap_ros_domain_{domain}.lock")
        if path in _CLAIMS:
            continue
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue
        _CLAIMS[path] = fd
        return domain
    raise ConfigError(f"every ROS_DOMAIN_ID in {low}..{high} is held by another run here")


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
