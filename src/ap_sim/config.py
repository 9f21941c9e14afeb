"""Parameters of the ``ap_sim`` node (every field is a ROS parameter of the same name)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from ap_sim.errors import SimError
from ap_sim.scene import DEFAULT_BODY_RADIUS, MAX_BODY_RADIUS


@dataclass(frozen=True)
class SimConfig:
    """Flat parameter set of the simulator node."""

    scene: str = "0"
    """Apartment seed (digits), generated scene ``family:seed`` (``office:3``; see
    ``ap_sim.families.FAMILIES``), Replica-format scene directory, or mesh file (PLY/OBJ/GLB)."""
    width: int = 160
    """Image width, pixels."""
    height: int = 120
    """Image height, pixels."""
    hfov_deg: float = 90.0
    """Horizontal field of view, degrees."""
    camera_rate_hz: float = 10.0
    """Frames per simulated second."""
    time_scale: float = 1.0
    """Simulated seconds per wall second (> 1: faster than real time)."""
    spawn: tuple[float, ...] = ()
    """Spawn pose (x, y, z, yaw) in map, metres and radians; empty: the free cell nearest
    the centre of the largest room at flight_height."""
    flight_height: float = 1.5
    """Height of the automatic spawn point, metres."""
    collision_radius: float = DEFAULT_BODY_RADIUS
    """Radius of the body's collision sphere, metres."""
    gimbal: bool = True
    """Gimbal-levelled camera (yaw only); false: rigidly mounted, tilting with the body."""
    spin_duration_s: float = 8.0
    """Duration of the initial full turn in place, simulated seconds (0: no spin)."""
    wait_for_subscribers_s: float = 60.0
    """Before the initial spin, wait up to this long (wall seconds) for the subscriber, and
    for every reader of the observation topics to be matched. A mapper restoring a checkpoint
    on a loaded machine can take tens of seconds to subscribe, and every frame published
    before its readers are matched is lost to it (the recorder still has it)."""
    wait_for_node: str = "ap_mapper"
    """The subscriber to wait for, on colour, depth, class and pose: a node name, or "" for
    any colour subscriber (a recorder or viewer that subscribes first would otherwise start
    the spin before the mapper is up)."""
    wait_for_topic: str = ""
    """The one topic on which to look for ``wait_for_node``'s subscription ("": all four
    observation topics). A mapper whose colour is remapped (behind a fault proxy) subscribes
    elsewhere."""
    publish_ground_truth: bool = True
    """Publish the ground-truth objects (latched MarkerArray)."""
    start_tolerance: float = 0.3
    """Largest distance between a trajectory's first sample and the body, metres."""
    diagnostics_period_s: float = 1.0
    """Wall seconds between /diagnostics messages."""

    def __post_init__(self) -> None:
        if not str(self.scene).strip():
            raise SimError(
                "scene must name a generator seed, family:seed, a directory or a mesh file"
            )
        if self.width < 1 or self.height < 1:
            raise SimError(f"width and height must be >= 1; got {self.width} x {self.height}")
        if not 0 < self.hfov_deg < 180:
            raise SimError(f"hfov_deg must lie in (0, 180); got {self.hfov_deg}")
        for name in ("camera_rate_hz", "time_scale", "diagnostics_period_s",
                     "start_tolerance"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise SimError(f"{name} must be a finite number > 0; got {value}")
        if self.spawn and (len(self.spawn) != 4 or not all(map(math.isfinite, self.spawn))):
            raise SimError(f"spawn must be empty or (x, y, z, yaw); got {self.spawn}")
        if not 0 < self.collision_radius <= MAX_BODY_RADIUS:
            raise SimError(
                f"collision_radius must lie in (0, {MAX_BODY_RADIUS}] m; got "
                f"{self.collision_radius}"
            )
        if self.spin_duration_s < 0 or self.wait_for_subscribers_s < 0:
            raise SimError(
                f"spin_duration_s and wait_for_subscribers_s must be >= 0; got "
                f"{self.spin_duration_s}, {self.wait_for_subscribers_s}"
            )


__all__ = [
    "SimConfig",
]
