# diagnostic_msgs/msg/DiagnosticArray, as rosbags 0.11.9's Jazzy typestore defines it (generate_msgdef)
std_msgs/Header header
diagnostic_msgs/DiagnosticStatus[] status
