# diagnostic_msgs/msg/DiagnosticStatus, as rosbags 0.11.9's Jazzy typestore defines it (generate_msgdef)
byte OK=0
byte WARN=1
byte ERROR=2
byte STALE=3
byte level
string name
string message
string hardware_id
diagnostic_msgs/KeyValue[] values
