# geometry_msgs/msg/PoseArray, as rosbags 0.11.9's Jazzy typestore defines it (generate_msgdef)
std_msgs/Header header
geometry_msgs/Pose[] poses
