# Parameters of the `sim` node (drone_sim.sim_node). Leave goal/obstacle out to sample the
# layout from layout_seed; leave start out to draw it from the start distribution.
sim:
  ros__parameters:
    layout_seed: 0
    mode: kinematic        # kinematic | dynamic
    rate: 20.0             # Hz, pose timer and path-following steps (>= 20)
    gust_prob: 0.0         # chance per step of a lateral gust (0.1-0.3 m push)
    seed: 0
    n_headings: 8          # 8 | 16
    odom_frame: false      # true: /tf map → odom (identity) → base_link, drone/odom in odom
