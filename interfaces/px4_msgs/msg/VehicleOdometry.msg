# Vehicle odometry (REP 147), PX4 v1.16. Local frame: NED about the EKF origin.

uint32 MESSAGE_VERSION = 0

uint64 timestamp         # [us] time since system start
uint64 timestamp_sample  # [us]

uint8 pose_frame
uint8 POSE_FRAME_UNKNOWN = 0
uint8 POSE_FRAME_NED     = 1  # north-east-down, aligned with true north
uint8 POSE_FRAME_FRD     = 2  # forward-right-down, a constant heading offset from north

float32[3] position  # [m] NaN if invalid
float32[4] q         # (w, x, y, z), body to world; NaN first value if invalid

uint8 velocity_frame
uint8 VELOCITY_FRAME_UNKNOWN  = 0
uint8 VELOCITY_FRAME_NED      = 1
uint8 VELOCITY_FRAME_FRD      = 2
uint8 VELOCITY_FRAME_BODY_FRD = 3

float32[3] velocity          # [m/s]
float32[3] angular_velocity  # [rad/s], body FRD

float32[3] position_variance     # [m^2]
float32[3] orientation_variance  # [rad^2]
float32[3] velocity_variance     # [m^2/s^2]

uint8 reset_counter
int8 quality
