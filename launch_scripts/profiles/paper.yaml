# The paper's values (He et al., arXiv 2310.09892): two ensemble members, 20 candidates x 20
# views, 4000 initial and 2000 per-iteration training steps, 0.2 m voxels, 1.5 m flight height,
# 0.5 m/s cruise with 1 m/s^2 ramps, PI weights 1/1/3/2, threshold 0.15. Real time. Slow on a
# CPU: meant for a GPU machine.
common:
  flight_height: 1.5  # m; the launcher gives it to sim, mapper and planner
sim:
  collision_radius: 0.12
  width: 320
  height: 240
  hfov_deg: 90.0
  camera_rate_hz: 5.0
  time_scale: 1.0
  spin_duration_s: 8.0
mapper:
  checkpoint_period_s: 30.0  # explore --resume restarts from the last one
  member_widths: [1.0, 0.5]
  train_width: 160
  train_height: 120
  render_width: 32
  render_height: 24
  max_views: 400
  max_keyframes: 500
  train_rays: 1024
  voxel_size: 0.2
planner:
  views_per_request: 400  # the mapper's max_views: a round is one request, one snapshot
  wait_train_steps: 2000
  initial_train_steps: 4000
  # 2000 steps per iteration, those trained while the trajectory's frames arrive included:
  # the planner waits only for the rest (the default profile waits 60 steps after the last
  # frame instead).
  wait_counts_flight: true
  render_timeout_s: 120.0
  max_iterations: 100
  grid:
    dilation_radius: 0.25
  sampling:
    n_candidates: 20
    n_views: 20
    # The paper's candidates: goals uniform over known free space, chosen by information
    # alone (information.distance_cost 0).
    goal_sampling: uniform
  timing:
    cruise_speed: 0.5
    acceleration: 1.0
    deceleration: 1.0
  information:
    w_rgb: 1.0
    w_depth: 1.0
    w_semantic: 3.0
    w_occupancy: 2.0
    threshold: 0.15
    patience: 5
    reference_views: 0
    distance_discount: 0.0
    distance_cost: 0.0
run:
  final_train_steps: 2000
  max_wall_s: 14400.0
  max_iterations: 100
  eval_width: 160
  eval_height: 120
  eval_views_per_room: 4
  mesh_resolution: 0.05
