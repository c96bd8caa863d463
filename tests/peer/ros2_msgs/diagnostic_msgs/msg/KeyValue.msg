# diagnostic_msgs/msg/KeyValue, as rosbags 0.11.9's Jazzy typestore defines it (generate_msgdef)
string key
string value
