# std_msgs/msg/ColorRGBA, as rosbags 0.11.9's Jazzy typestore defines it (generate_msgdef)
float32 r
float32 g
float32 b
float32 a
