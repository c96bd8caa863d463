# visualization_msgs/msg/UVCoordinate, as rosbags 0.11.9's Jazzy typestore defines it (generate_msgdef)
float32 u
float32 v
