#!/usr/bin/env python3
"""Reads the ROS 2 graph the way `ros2 node list` / `ros2 topic list` do under rmw_zenoh: from the
liveliness tokens `@ros2_lv/<domain>/**`, queried with eclipse-zenoh (a client session connected
to --router, multicast scouting off), not through the project's code.

Endpoint tokens (13 parts) are parsed by zenoh-ros2-sdk's own parser
(zenoh_ros2_sdk.discovery._parse_liveliness_keyexpr); the sdk has none for node tokens (9 parts),
which are parsed here, after rmw_zenoh's design (shared/ROS2-NOTES.md):

  node      @ros2_lv/<domain>/<zid>/<nid>/<nid>/NN/<enclave>/<namespace>/<node>
  endpoint  @ros2_lv/<domain>/<zid>/<nid>/<eid>/<MP|MS|SS|SC>/<enclave>/<namespace>/<node>/<topic>/<dds type>/<hash>/<qos>

Prints one JSON object:
  {"nodes":[{"namespace","name"}], "publishers":[{"node","topic","type","hash","qos"}],
   "subscriptions":[...], "invalid":[keys not of either form, or with an empty part]}
Services and clients (SS/SC) are left out. Exits 1 with a message if no token answers within
--timeout-s.
"""
import argparse
import json
import sys

import zenoh

ADMIN = "@ros2_lv"


def demangle(field):
    return "/" if field == "%" else field.replace("%", "/")


def full_node(namespace, name):
    return f"{namespace.rstrip('/')}/{name}"


def main():
    ap = argparse.ArgumentParser(description="the ROS 2 graph from rmw_zenoh liveliness tokens")
    ap.add_argument("--router", required=True, help="tcp/HOST:PORT")
    ap.add_argument("--domain", type=int, default=0)
    ap.add_argument("--timeout-s", type=float, default=3.0)
    args = ap.parse_args()

    from zenoh_ros2_sdk.discovery import _parse_liveliness_keyexpr
    from zenoh_ros2_sdk.utils import dds_to_ros_type

    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([args.router]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    try:
        session = zenoh.open(conf)
    except Exception as e:
        sys.exit(f"ros2_graph: cannot connect to {args.router}: {e}")

    keys = []
    try:
        for reply in session.liveliness().get(f"{ADMIN}/{args.domain}/**", timeout=args.timeout_s):
            if reply.ok is not None:
                keys.append(str(reply.ok.key_expr))
    finally:
        session.close()
    if not keys:
        sys.exit(f"ros2_graph: no liveliness token under {ADMIN}/{args.domain}/** answered "
                 f"within {args.timeout_s} s at {args.router}")

    graph = {"nodes": [], "publishers": [], "subscriptions": [], "invalid": []}
    for key in sorted(set(keys)):
        parts = key.split("/")
        if any(p == "" for p in parts) or len(parts) < 6:
            graph["invalid"].append(key)
            continue
        kind = parts[5]
        if kind == "NN":
            if len(parts) != 9 or parts[3] != parts[4]:
                graph["invalid"].append(key)
                continue
            graph["nodes"].append({"namespace": demangle(parts[7]), "name": demangle(parts[8])})
        elif kind in ("MP", "MS"):
            ep = _parse_liveliness_keyexpr(key) if len(parts) == 13 else None
            if ep is None:
                graph["invalid"].append(key)
                continue
            graph["publishers" if kind == "MP" else "subscriptions"].append({
                "node": full_node(ep["namespace"], ep["node_name"]),
                "topic": ep["qualified_name"],
                "type": dds_to_ros_type(ep["dds_type"]),
                "hash": ep["type_hash"],
                "qos": ep["qos"],
            })
        elif kind not in ("SS", "SC"):
            graph["invalid"].append(key)
    print(json.dumps(graph, indent=1))


if __name__ == "__main__":
    main()
