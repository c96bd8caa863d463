#!/usr/bin/env python3
"""Publishes goals as RViz2's "2D Goal Pose" tool does (issue 34): a geometry_msgs/msg/PoseStamped
on a goal topic, through zenoh-ros2-sdk's ROS2Publisher (its own key expression, type hash, CDR
encoder and attachment), stamped with the clock at publication. Written from the sdk's API and
rmw_zenoh's design, not from deformo's code.

Each --goal X,Y,YAW_DEG is published --repeat times, --every-s apart (a person clicking once
sends one: --repeat 1), in frame --frame. Prints one JSON line per sample: its stamp (ns) and the
sdk's key expression.

Usage: ros2_goal.py --router tcp/HOST:PORT --domain D --topic /NS/goal_pose --goal 1,2,90
"""
import argparse
import json
import math
import time

import ros2_common


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--router", required=True)
    ap.add_argument("--domain", type=int, default=0)
    ap.add_argument("--topic", required=True, help="fully qualified, /NS/goal_pose")
    ap.add_argument("--goal", required=True, help="X,Y,YAW_DEG")
    ap.add_argument("--frame", default="world")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--every-s", type=float, default=0.6)
    args = ap.parse_args()
    x, y, yaw_deg = (float(v) for v in args.goal.split(","))
    yaw = math.radians(yaw_deg)

    ros2_common.use_local_msgs()
    from zenoh_ros2_sdk import ROS2Publisher

    router_ip, router_port = ros2_common.split_endpoint(args.router)
    typ = "geometry_msgs/msg/PoseStamped"
    pub = ROS2Publisher(topic=args.topic, msg_type=typ, node_name="rviz2", namespace="/",
                        domain_id=args.domain, router_ip=router_ip, router_port=router_port)
    want = f"{args.domain}/{args.topic.strip('/')}/geometry_msgs::msg::dds_::PoseStamped_/" \
           f"{ros2_common.EXPECTED_HASHES[typ]}"
    if pub.keyexpr != want:
        raise SystemExit(f"sdk key {pub.keyexpr} differs from rmw_zenoh's {want}")
    T = pub.session_mgr.store.types
    Header, Time = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
    Pose, Point, Quat = T["geometry_msgs/msg/Pose"], T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Quaternion"]
    # A sample put before the router has the subscribers' interest is lost: wait until Zenoh
    # says the key has a subscriber (the agents' and the recorder's), with a deadline.
    deadline = time.monotonic() + 10.0
    while not pub.pub.matching_status.matching:
        if time.monotonic() > deadline:
            raise SystemExit(f"nobody subscribes {pub.keyexpr} within 10 s")
        time.sleep(0.05)
    for k in range(args.repeat):
        if k:
            time.sleep(args.every_s)
        st = time.time_ns()
        pub.publish(
            header=Header(stamp=Time(sec=st // 10**9, nanosec=st % 10**9), frame_id=args.frame),
            pose=Pose(position=Point(x=x, y=y, z=0.0),
                      orientation=Quat(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))),
        )
        print(json.dumps({"stamp_ns": st, "keyexpr": pub.keyexpr}), flush=True)
    time.sleep(0.3)  # let the last sample leave before the session closes
    pub.close()


if __name__ == "__main__":
    main()
