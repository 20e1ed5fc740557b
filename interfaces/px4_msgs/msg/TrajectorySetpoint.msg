# Trajectory setpoint in the local NED frame, PX4 v1.16; NaN: not controlled.

uint32 MESSAGE_VERSION = 0

uint64 timestamp  # [us] time since system start

float32[3] position      # [m]
float32[3] velocity      # [m/s]
float32[3] acceleration  # [m/s^2]
float32[3] jerk          # [m/s^3], logged only

float32 yaw       # [rad] from north, clockwise, -pi..pi
float32 yawspeed  # [rad/s]
