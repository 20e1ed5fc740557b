# Parameters of the `adapt` node (micrl_planner.cli.adapt_config.AdaptConfig), at their defaults; one left
# out keeps its default (`adapt --help` and AdaptConfig list them all).
# Installed as share/micrl_planner/config/adapt.yaml; copy it, edit, and pass it with
#   adapt BAG --ros-args --params-file adapt.yaml
# The config is read once, at the node's start (read-only after it), but for replan_distance,
# replan_period_s and tolerance, which `ros2 param set` changes live. An option given on the command line
# (--method, --start, --mavlink, --origin-lat, ...) wins over the same parameter here.
# `/**/adapt` matches the node in any namespace (-r __ns:=/uav1 included).
/**/adapt:
  ros__parameters:
    # -- adaptation
    method: micrl            # a registered method (adapt --help lists them)
    prior: ''                # checkpoint path; '' = the method's shipped prior
    bag_topic: ''            # the bag's pose topic (PoseStamped or Odometry); '' = find it
    budget: 0                # adaptation solver calls; 0 = the method's default
    first_budget: 0          # solver calls of a first plan, then refined to budget; 0 = none
    seed: 0                  # seed of the adaptation
    n_headings: 8            # heading set of the lattice: 8 or 16
    # -- planning
    start: ''                # 'X,Y' in map metres; '' = latest /drone/pose, else demo start
    pose_timeout_s: 2.0      # wait this long for a /drone/pose to plan from
    tolerance: 0.05          # waypoint thinning of the 0.1 m path (m)
    margin: -1.0             # plan this far (m) clear of the learned cost and the walls; -1 = the method's
    replan_distance: 0.5     # re-plan when the drone is this far off the plan (m)
    replan_period_s: 1.0     # ... at most once per this many seconds
    once: false              # publish one plan, linger, exit
    lifecycle: false         # true: a managed node (configure: adapt; activate: plan, send;
                             #   deactivate: stop commanding; shutdown: exit); not with once
    linger_s: 2.0            # --once: keep the latched plan up this long (s)
    # -- MAVLink (only with mavlink set)
    mavlink: ''              # udpin:/udpout:/tcp:/tcpin:HOST:PORT or DEVICE[,BAUD]; '' = none
    mavlink_mode: mission    # mission (global frame + fence) | setpoints (LOCAL_NED stream)
    mavlink_timeout_s: 5.0   # deadline for the autopilot's first HEARTBEAT (s)
    mavlink_exchange_s: 30.0 # deadline of each whole mission or fence upload (s)
    mavlink_takeoff: true    # mission mode: a take-off to the first waypoint's height first
    mavlink_speed: 1.0       # mission mode: ground speed asked of the autopilot (m/s; 0 = its own)
    mavlink_end: land        # mission mode: land | rtl | loiter | none after the last waypoint
    mavlink_start: false     # mission mode: arm and fly the mission once uploaded (AUTO)
    mavlink_rate_hz: 10.0    # setpoint rate; 10 Hz x 0.1 m steps = 1 m/s
    fence: true              # mission mode: upload the free arena as an inclusion fence
    mavlink_set_origin: true # SET_GPS_GLOBAL_ORIGIN to the arena origin where the vehicle has none
    # -- geodetic origin: the arena's lower-left floor corner on Earth (WGS-84)
    origin_lat: 47.3977      # degrees north (default: ArduPilot SITL's home)
    origin_lon: 8.5456       # degrees east
    origin_alt: 488.0        # metres AMSL of the arena floor = the vehicle's home altitude
    origin_yaw: 0.0          # arena x axis, degrees counter-clockwise from east (0: x east)
    # -- PX4 over uXRCE-DDS (only with px4 true): pose from fmu/out, setpoints to fmu/in
    px4: false               # plan from PX4's pose and stream each plan as offboard setpoints
    px4_pose: odometry       # odometry (VehicleOdometry) | local_position (VehicleLocalPosition)
    px4_offboard: false      # switch PX4 to offboard and arm it once the setpoints stream
    px4_rate_hz: 10.0        # setpoint rate, over 2 Hz (PX4's offboard loss); x 0.1 m = 1 m/s
    # -- the arena in the vehicle's local NED frame, with origin_yaw: the arena corner about
    #    the vehicle's EKF origin, in metres (PX4 over uXRCE-DDS; MAVLink LOCAL_NED setpoints
    #    only where the vehicle reports no GPS_GLOBAL_ORIGIN, which places it otherwise)
    arena_north: 0.0
    arena_east: 0.0
    arena_down: 0.0
    local_frame: ''          # frame_id of poses in that local frame, as ENU (MAVROS's); '' = none
