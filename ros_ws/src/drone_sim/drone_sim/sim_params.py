"""The `sim` node's ROS parameters as plain data (name -> default, meaning), without rclpy:
``sim --help`` prints them and the node declares them (drone_sim.sim_node)."""

from __future__ import annotations

from drone_sim.arena import DEFAULT_N_HEADINGS

_NAN = float('nan')
#: The node's parameters: name -> (default, meaning). NaN = not given.
PARAMETERS = {
    'goal_x': (_NAN, 'goal centre x (m); with goal_y, obstacle_x, obstacle_y, else sampled'),
    'goal_y': (_NAN, 'goal centre y (m)'),
    'obstacle_x': (_NAN, "obstacle's lower-left corner x (m)"),
    'obstacle_y': (_NAN, "obstacle's lower-left corner y (m)"),
    'layout_seed': (0, 'seed of the sampled layout when the goal is not given'),
    'start_x': (_NAN, 'start x (m); with start_y, else drawn from the start distribution'),
    'start_y': (_NAN, 'start y (m)'),
    'mode': ('kinematic', 'kinematic (exact 0.1 m moves) or dynamic (PyBullet physics)'),
    'rate': (20.0, 'pose timer and path-following steps (Hz, >= 20)'),
    'gust_prob': (0.0, 'chance per step of a lateral gust (0.1-0.3 m push), in [0, 1]'),
    'seed': (0, 'seed of the starts and the gusts (episode k: seeds.node_episode_seed)'),
    'n_headings': (DEFAULT_N_HEADINGS, 'size of the heading set (8 or 16)'),
    'odom_frame': (False, 'true: /tf map → odom (identity) → base_link, drone/odom in odom'),
}
