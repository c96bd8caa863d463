"""Reads a rosbag2 directory with the independent `rosbags` package (PyPI) and prints what a
test checks, as one JSON object:

- topics: name, type, message count and type hash, as rosbags' Reader lists the connections
  (metadata.yaml), and counted: messages read per topic from the MCAP file;
- msgdef_types: for each topic, the types rosbags parses from the bag's own `ros2msg` schema
  (get_types_from_msg), and whether they equal the Jazzy typestore's field for field;
- decoded: how many messages decoded with the Jazzy typestore (every one must);
- poses: per pose topic, [t_ns, x, y, z, yaw] of every message (header stamp, position, yaw);
- markers: per marker namespace, how many markers over all MarkerArrays, and the actions seen;
- status_last: the last DiagnosticArray, as {name: [level, message, {key: value}]};
- events: how many Log messages, and the set of their names;
- targets: the number of poses in each PoseArray (distinct values).

Usage: read_rosbag2.py DIR
"""

import json
import math
import sys
from pathlib import Path

from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore


def main(path):
    jazzy = get_typestore(Stores.ROS2_JAZZY)
    out = {"topics": [], "counted": {}, "msgdef_types": {}, "decoded": 0, "poses": {}, "markers": {},
           "status_last": None, "events": 0, "event_names": [], "targets": []}
    names = set()
    targets = set()
    with Reader(Path(path)) as reader:
        for c in reader.connections:
            out["topics"].append({"name": c.topic, "type": c.msgtype, "count": c.msgcount, "hash": c.digest})
            parsed = get_types_from_msg(c.msgdef.data, c.msgtype)
            same = all(jazzy.fielddefs.get(t) is not None and
                       [f[0] for f in jazzy.fielddefs[t][1]] == [f[0] for f in v[1]] for t, v in parsed.items())
            out["msgdef_types"][c.topic] = {"types": sorted(parsed), "same_as_jazzy": same,
                                            "format": str(c.msgdef.format)}
        for c, t, raw in reader.messages():
            out["counted"][c.topic] = out["counted"].get(c.topic, 0) + 1
            msg = jazzy.deserialize_cdr(raw, c.msgtype)
            out["decoded"] += 1
            if c.msgtype in ("nav_msgs/msg/Odometry", "geometry_msgs/msg/PoseStamped"):
                pose = msg.pose.pose if c.msgtype == "nav_msgs/msg/Odometry" else msg.pose
                q = pose.orientation
                yaw = math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))
                stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
                p = pose.position
                out["poses"].setdefault(c.topic, []).append([stamp, t, p.x, p.y, p.z, yaw])
            elif c.msgtype == "visualization_msgs/msg/MarkerArray":
                for m in msg.markers:
                    slot = out["markers"].setdefault(m.ns, {"count": 0, "actions": []})
                    slot["count"] += 1
                    if m.action not in slot["actions"]:
                        slot["actions"].append(m.action)
            elif c.msgtype == "diagnostic_msgs/msg/DiagnosticArray":
                out["status_last"] = {s.name: [int(s.level), s.message, {kv.key: kv.value for kv in s.values}]
                                      for s in msg.status}
            elif c.msgtype == "rcl_interfaces/msg/Log":
                out["events"] += 1
                names.add(msg.name)
                json.loads(msg.msg)  # each is a line of events.jsonl
            elif c.msgtype == "geometry_msgs/msg/PoseArray":
                targets.add(len(msg.poses))
    out["event_names"] = sorted(names)
    out["targets"] = sorted(targets)
    print(json.dumps(out))


if __name__ == "__main__":
    main(sys.argv[1])
