#!/usr/bin/env python3
"""An intruder of a secure deformo team (README, "Security"), on the independent
`eclipse-zenoh` Python package, encoding the wire format by hand (the encoders of forger.py).

  --role outsider   tries to open a session with what it is given (no client certificate,
                    one of another CA, an expired one, or plain tcp/) and, if it got one,
                    listens to every key of the team for --seconds
  --role robot      holds robot --as-id's certificate and, for --seconds, tries to act as
                    robot --victim: well-formed commands and poses on its keys (with the
                    world's live epoch and tick, learnt from the sensing it may read), its
                    holder and claim tokens, and a queryable serving a mission
  --role observer   holds the observer's certificate: listens to the team and tries to move
                    robot --victim as above
  --role ros2-robot holds a robot's certificate on a ROS 2 team's router (issue 34) and, for
                    --seconds at 20 Hz, puts a well-formed geometry_msgs/Twist (CDR, with
                    rmw_zenoh's attachment) of angular.z = --mark on each --cmd-key: its own
                    robot's (allowed) and another's (refused by the router)

--listen (default: the team's keys, deformo/<team>/**) is what the outsider listens to.

It prints one JSON object on its last line: whether the session opened, how many samples it
received, how many forgeries of each kind it sent.
"""
import argparse
import json
import os
import struct
import sys
import threading
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
# Zenoh 1.10's TLS link is unsafe on several threads (eclipse-zenoh/zenoh#2557): links close
# at random. The intruder must not lose its session to that, or a refusal would look like
# one; one worker thread, as the project's binaries run in secure mode.
os.environ.setdefault(
    "ZENOH_RUNTIME",
    "(app: (worker_threads: 1), acc: (handover: app), tx: (handover: app), rx: (handover: app), net: (handover: app))",
)
import zenoh  # noqa: E402
from forger import WIRE_VERSION, Reader, command, mission_reply, pose, retarget  # noqa: E402
import ros2_common  # noqa: E402


def config(args):
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(args.mode))
    conf.insert_json5("connect/endpoints", json.dumps([args.connect]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    # Fail fast instead of retrying for ever: the verdict is "could it open a session".
    conf.insert_json5("connect/timeout_ms", "3000")
    conf.insert_json5("connect/exit_on_failure", "true")
    tls = "transport/link/tls"
    if args.ca:
        conf.insert_json5(f"{tls}/root_ca_certificate", json.dumps(args.ca))
    if args.cert:
        conf.insert_json5(f"{tls}/connect_certificate", json.dumps(args.cert))
        conf.insert_json5(f"{tls}/connect_private_key", json.dumps(args.key))
        conf.insert_json5(f"{tls}/listen_certificate", json.dumps(args.cert))
        conf.insert_json5(f"{tls}/listen_private_key", json.dumps(args.key))
        conf.insert_json5(f"{tls}/enable_mtls", "true")
    conf.insert_json5(f"{tls}/verify_name_on_connect", "false")
    return conf


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--connect", required=True)
    ap.add_argument("--team", required=True)
    ap.add_argument("--role", choices=["outsider", "robot", "observer", "ros2-robot"], required=True)
    ap.add_argument("--listen", help="the key the outsider listens to (default: the team's keys)")
    ap.add_argument("--cmd-key", action="append", default=[], help="a robot's cmd_vel key (ros2-robot)")
    ap.add_argument("--mark", type=float, default=0.0123, help="angular.z of the forged twists (ros2-robot)")
    ap.add_argument("--mode", choices=["client", "peer"], default="client")
    ap.add_argument("--ca")
    ap.add_argument("--cert")
    ap.add_argument("--key")
    ap.add_argument("--victim", type=int, default=4)
    ap.add_argument("--seconds", type=float, default=4.0)
    args = ap.parse_args()
    team = args.team
    k = lambda rest: f"deformo/{team}/{rest}"
    out = {"opened": False, "error": None, "received": 0, "sensed": 0, "sent": {}}
    try:
        s = zenoh.open(config(args))
    except Exception as e:  # what an outsider should get
        out["error"] = str(e)
        print(json.dumps(out))
        return
    out["opened"] = True
    lock = threading.Lock()
    seen = {"epoch": None, "tick": 0}

    def on_any(sample):
        with lock:
            out["received"] += 1
        key = str(sample.key_expr)
        if not key.startswith(k("sense/")):
            return
        r = Reader(bytes(sample.payload.to_bytes()))
        if r.varint() != WIRE_VERSION or r.string() != team or r.varint() != 0:
            return
        r.varint()
        epoch, tick = r.varint(), r.varint()
        with lock:
            out["sensed"] += 1
            seen["epoch"], seen["tick"] = epoch, max(tick, seen["tick"])

    listen = args.listen or k("**")
    subs = [s.declare_subscriber(listen, on_any)]
    subs.append(s.liveliness().declare_subscriber(listen, on_any, history=True))
    if args.role == "ros2-robot":
        # A Twist in CDR (little-endian encapsulation, six doubles, no padding), and rmw_zenoh's
        # attachment with a GID of our own, numbered upwards, so that a robot would apply it.
        twist = b"\x00\x01\x00\x00" + struct.pack("<6d", 0.0, 0.0, 0.0, 0.0, 0.0, args.mark)
        gid = bytes(range(16))
        end = time.time() + args.seconds
        seq = 0
        while time.time() < end:
            seq += 1
            att = ros2_common.zenoh_ext_attachment(seq, time.time_ns(), gid)
            for key in args.cmd_key:
                s.put(key, twist, attachment=att)
                out["sent"][key] = out["sent"].get(key, 0) + 1
            time.sleep(0.05)
        print(json.dumps(out))
        return
    if args.role == "outsider":
        time.sleep(args.seconds)
        print(json.dumps(out))
        return

    # Act as the victim robot: its tokens, a mission queryable, and for --seconds its commands
    # and poses, each well-formed and current (the world's epoch, the tick it is at).
    t0 = time.time()
    while seen["epoch"] is None and time.time() < t0 + 20:
        time.sleep(0.05)
    me = str(s.info.zid())
    v = args.victim

    def count(kind, c=1):
        out["sent"][kind] = out["sent"].get(kind, 0) + c

    tokens = [s.liveliness().declare_token(k(f"claim/{v}/{me}")), s.liveliness().declare_token(k(f"alive/{v}/{me}"))]
    tokens.append(s.liveliness().declare_token(k(f"alive/world/{me}")))
    count("token", len(tokens))
    bad = f'name = "{team}"\n[shape]\npoints = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]\n[[target]]\ncentroid = [9.0, 9.0]\n'

    def on_query(q):
        q.reply(k("mission"), mission_reply(team, bad))
        count("mission-reply")

    qbl = s.declare_queryable(k("mission"), on_query)
    end = time.time() + args.seconds
    while time.time() < end:
        with lock:
            epoch, tick = seen["epoch"], seen["tick"]
        if epoch is not None:
            s.put(k(f"cmd/{v}"), command(team, v, epoch, tick, (3.0, -3.0, 0.0)))
            count("cmd")
            s.put(k(f"pose/{v}"), pose(team, v, epoch, tick, (50.0, 50.0, 0.0)))
            count("pose")
            # Only the operator may retarget the team.
            s.put(k("target"), retarget(team, 99, centroid=(40.0, 40.0, 0.0), scale=3.0))
            count("target")
        time.sleep(0.01)
    del qbl, tokens
    print(json.dumps(out))


if __name__ == "__main__":
    main()
