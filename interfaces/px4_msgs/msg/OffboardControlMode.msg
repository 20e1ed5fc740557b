# Which setpoints offboard control streams, PX4 v1.16; also its proof of life.

uint64 timestamp  # [us] time since system start

bool position
bool velocity
bool acceleration
bool attitude
bool body_rate
bool thrust_and_torque
bool direct_actuator
