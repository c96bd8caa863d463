#!/usr/bin/env python3
"""Listens to a deformo team's own ROS 2 topics (issue 34) as RViz2 or Foxglove would, through
zenoh-ros2-sdk's ROS2Subscriber (its own key expressions, type hashes and CDR decoder from the
.msg files of tests/peer/ros2_msgs), and beside it a raw eclipse-zenoh subscriber on the same key
for rmw_zenoh's attachment and `rosbags`' own decoding of the same bytes:

  /<team>/markers  visualization_msgs/msg/MarkerArray
  /<team>/target   geometry_msgs/msg/PoseArray
  /<team>/status   diagnostic_msgs/msg/DiagnosticArray

Runs --duration-s, then prints one JSON object, per topic: "sdk" (messages the sdk decoded),
"raw" (samples on the key), "attachment_ok" (all carried a well-formed attachment),
"seq_ok" (numbered upwards by one per publisher, from 1), "rosbags_ok" (rosbags decoded every one), "times"
(arrival times, s since the epoch), "keyexpr" (the sdk's), and "last": markers → {ns: count},
target → [[x, y, z], …], status → {name: [level, message, {key: value}]}.
Usage: ros2_team_listener.py --router tcp/HOST:PORT --domain D --team-ns /NS --duration-s S
"""
import argparse
import json
import sys
import threading
import time

import ros2_common

TOPICS = {
    "markers": "visualization_msgs/msg/MarkerArray",
    "target": "geometry_msgs/msg/PoseArray",
    "status": "diagnostic_msgs/msg/DiagnosticArray",
}


def summary(kind, msg):
    if kind == "markers":
        out = {}
        for m in msg.markers:
            out[m.ns] = out.get(m.ns, 0) + 1
        return out
    if kind == "target":
        return [[p.position.x, p.position.y, p.position.z] for p in msg.poses]
    return {s.name: [int(s.level), s.message, {kv.key: kv.value for kv in s.values}] for s in msg.status}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--router", required=True)
    ap.add_argument("--domain", type=int, default=0)
    ap.add_argument("--team-ns", required=True, help="the team's namespace, /NAME")
    ap.add_argument("--duration-s", type=float, required=True)
    args = ap.parse_args()

    ros2_common.use_local_msgs()
    from rosbags.typesys import Stores, get_typestore
    from zenoh_ros2_sdk import ROS2Subscriber, ZenohSession

    jazzy = get_typestore(Stores.ROS2_JAZZY)
    router_ip, router_port = ros2_common.split_endpoint(args.router)
    sm = ZenohSession.get_instance(router_ip, router_port)
    lock = threading.Lock()
    out = {}
    subs = []
    for kind, typ in TOPICS.items():
        slot = {"sdk": 0, "raw": 0, "attachment_ok": True, "seq_ok": True, "rosbags_ok": True, "times": [],
                "last": None, "keyexpr": None, "_seq": {}}
        out[kind] = slot

        def on_msg(msg, kind=kind, slot=slot):
            with lock:
                slot["sdk"] += 1
                slot["last"] = summary(kind, msg)

        def on_raw(sample, typ=typ, slot=slot):
            parsed = ros2_common.parse_attachment(
                sample.attachment.to_bytes() if sample.attachment is not None else None)
            try:
                jazzy.deserialize_cdr(sample.payload.to_bytes(), typ)
                ok = True
            except Exception:  # counted, not raised: the test says which topic
                ok = False
            with lock:
                slot["raw"] += 1
                slot["times"].append(time.time())
                slot["rosbags_ok"] &= ok
                if parsed is None:
                    slot["attachment_ok"] = False
                    return
                seq, _ts, gid = parsed
                prev = slot["_seq"].get(gid)
                # Numbered 1, 2, … per publisher: a listener that joins later sees a run of it.
                if seq < 1 or (prev is not None and seq != prev + 1):
                    slot["seq_ok"] = False
                slot["_seq"][gid] = seq

        sub = ROS2Subscriber(topic=f"{args.team_ns}/{kind}", msg_type=typ, callback=on_msg,
                             node_name="team_listener", domain_id=args.domain,
                             router_ip=router_ip, router_port=router_port)
        slot["keyexpr"] = sub.keyexpr
        raw = sm.session.declare_subscriber(sub.keyexpr, on_raw)
        subs.append((sub, raw))
    print("ready", file=sys.stderr, flush=True)
    time.sleep(args.duration_s)
    with lock:
        for slot in out.values():
            slot.pop("_seq")
        text = json.dumps(out)
    for sub, raw in subs:
        raw.undeclare()
        sub.close()
    sm.close()
    print(text, flush=True)


if __name__ == "__main__":
    main()
