# A vehicle command (MAVLink COMMAND_LONG semantics), PX4 v1.16; the constants the planner
# sends only.

uint32 MESSAGE_VERSION = 0

uint64 timestamp  # [us] time since system start

uint16 VEHICLE_CMD_DO_SET_MODE = 176           # param1 1 (custom), param2 main mode
uint16 VEHICLE_CMD_COMPONENT_ARM_DISARM = 400  # param1 1 arm, 0 disarm

float32 param1
float32 param2
float32 param3
float32 param4
float64 param5
float64 param6
float32 param7
uint32 command
uint8 target_system
uint8 target_component
uint8 source_system
uint16 source_component
uint8 confirmation
bool from_external
