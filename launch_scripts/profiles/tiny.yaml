# Tests: a couple of iterations on the default apartment with 32x24 images and a few hundred
# training steps. Finishes in about a minute on two cores.
common:
  flight_height: 1.5  # m; the launcher gives it to sim, mapper and planner
sim:
  collision_radius: 0.12
  width: 32
  height: 24
  camera_rate_hz: 2.0
  time_scale: 8.0
  spin_duration_s: 4.0
  wait_for_subscribers_s: 60.0
mapper:
  train_width: 32
  train_height: 24
  render_width: 16
  render_height: 12
  max_views: 64
  view_batch: 16
  max_keyframes: 60
  train_rays: 256
  train_samples: 16
  render_samples: 16
  voxel_size: 0.2
  occ_warmup_steps: 32
  publish_period_s: 0.5
  num_threads: 1
  checkpoint_period_s: 2.0  # --resume restarts from the last one (test_faults.py)
planner:
  views_per_request: 64  # the mapper's max_views
  wait_train_steps: 20
  initial_train_steps: 40
  render_timeout_s: 20.0
  status_timeout_s: 4.0  # a dead simulator is noticed quickly (test_faults.py)
  max_iterations: 2
  grid:
    dilation_radius: 0.25
  sampling:
    n_candidates: 3
    n_views: 3
  timing:
    cruise_speed: 1.0
    acceleration: 2.0
    deceleration: 2.0
    yaw_rate: 2.0
    yaw_acceleration: 2.0
  information:
    choice: rate  # the default profile's choice
run:
  final_train_steps: 20
  max_wall_s: 180.0
  max_iterations: 2
  eval_width: 32
  eval_height: 24
  eval_views_per_room: 1
  mesh_resolution: 0.25
