# visualization_msgs/msg/MeshFile, as rosbags 0.11.9's Jazzy typestore defines it (generate_msgdef)
string filename
uint8[] data
