# sensor_msgs/msg/CompressedImage, as rosbags 0.11.9's Jazzy typestore defines it (generate_msgdef)
std_msgs/Header header
string format
uint8[] data
