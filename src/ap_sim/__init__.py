"""ap_sim: procedural scenes, Embree ray casting, flight and ground truth for the simulator.

Core modules (no rclpy) are imported explicitly (``ap_sim.scene``, ``ap_sim.camera``, ...);
the ROS node is ap_sim.node (run with ``python -m ap_sim``).
"""

__all__: list[str] = []
