"""ap_mapper: semantic NeRF ensemble trained online, render requests, free space.

Core modules (no rclpy): config, errors, hashgrid, field, occupancy, rendering, ensemble,
keyframes, trainer, information, freespace, evaluation, checkpoint, mesh, synthetic.
The ROS node is ap_mapper.node (run with `python -m ap_mapper`).
"""

from ap_mapper.config import MapperConfig
from ap_mapper.errors import MapperError

__all__ = ["MapperConfig", "MapperError"]
