# Sized so a full exploration of the default apartment finishes in minutes on two CPU cores:
# fewer candidates and views than the paper, smaller training images, the simulator running
# faster than real time while the planner waits for a fixed number of training steps.
common:
  flight_height: 1.5  # m; the launcher gives it to sim, mapper and planner
sim:
  collision_radius: 0.12
  width: 160
  height: 120
  hfov_deg: 90.0
  camera_rate_hz: 2.0
  time_scale: 6.0
  spin_duration_s: 8.0
mapper:
  checkpoint_period_s: 30.0  # explore --resume restarts from the last one
  train_width: 80
  train_height: 60
  render_width: 32
  render_height: 24
  max_views: 400
  max_keyframes: 400
  train_rays: 512
  voxel_size: 0.2
  num_threads: 2
planner:
  views_per_request: 400  # the mapper's max_views: a round is one request, one snapshot
  wait_train_steps: 60
  initial_train_steps: 250
  render_timeout_s: 30.0
  max_iterations: 40
  grid:
    dilation_radius: 0.25
  sampling:
    n_candidates: 10
    n_views: 8
    # 4 of the 8 views at the goal spin, a quarter turn apart (all around the goal), 4 along
    # the path; the paper's equal time steps gave a long path's spin 1-2 views.
    spin_views: 4
    min_goal_distance: 1.0
    # Half the goals near unknown space, all away from earlier goals; the choice is by
    # information above the flown views per second of flight (information.choice below).
    goal_sampling: mixed
  timing:
    cruise_speed: 0.5
    acceleration: 1.0
    deceleration: 1.0
    yaw_rate: 1.5
    yaw_acceleration: 2.0
  information:
    w_rgb: 1.0
    w_depth: 1.0
    w_semantic: 3.0
    w_occupancy: 2.0
    # Termination: the best candidate's information in excess of the best of 10 windows of
    # already-flown views (the members' disagreement on observed views is a floor no flight
    # reduces) is below 0.30 nats on 8 of the last 10 iterations. Chosen from the rule
    # replayed on 27 runs (3 scenes of 3 families x 4 seeds x 2 variants, and 3 demo runs;
    # docs/benchmarks.md "Session 14"): 8 in a row below 0.25 (sessions 4-13) fired after
    # >= 95 % of the objects on 16 of them and never on 8, where one iteration just above
    # the threshold started the count again; 8 of 10 below 0.30 on 21 (the 4 early ones
    # include 3 runs that never found 95 %). The frontier baseline ends after `patience`
    # iterations without a reachable frontier.
    threshold: 0.30
    patience: 8
    window: 10
    reference_views: 80  # 10 flown groups of n_views, compared best against best
    distance_discount: 0.0
    # The choice: information above the flown views' median per second of flight (`rate`;
    # the cost below serves rounds with nothing above it). Over 12 runs (3 families x seeds
    # 4-7, docs/benchmarks.md "Session 15") AUC½ 0.749 against 0.705 for 0.02 nats/m alone,
    # the ring 0.756 against 0.629, the other scenes level.
    choice: rate
    distance_cost: 0.02
run:
  final_train_steps: 300
  max_wall_s: 470.0
  max_iterations: 40
  eval_width: 64
  eval_height: 48
  eval_views_per_room: 4
  mesh_resolution: 0.1
