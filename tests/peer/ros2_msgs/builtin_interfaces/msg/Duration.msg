# builtin_interfaces/msg/Duration, as rosbags 0.11.9's Jazzy typestore defines it (generate_msgdef)
int32 sec
uint32 nanosec
