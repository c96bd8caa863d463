# visualization_msgs/msg/MarkerArray, as rosbags 0.11.9's Jazzy typestore defines it (generate_msgdef)
visualization_msgs/Marker[] markers
