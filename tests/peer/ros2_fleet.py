#!/usr/bin/env python3
"""An independent fake fleet of differential-drive ROS 2 robots, speaking rmw_zenoh's wire format
through zenoh-ros2-sdk (PyPI), not through the project's code.

Per robot i (namespace NS = --namespace with {i} replaced by i), one ROS 2 node `fake_robot` in NS:
- subscribes NS/cmd_vel (geometry_msgs/msg/Twist) with the sdk's ROS2Subscriber, which declares
  the node and subscription liveliness tokens; the samples themselves are read by a plain
  eclipse-zenoh subscriber on the same hashed key (the sdk's callback gets only the decoded
  message, never the sample's attachment), payload decoded by rosbags' own Jazzy typestore;
- publishes NS/odom (nav_msgs/msg/Odometry) with the sdk's ROS2Publisher at --rate-hz;
- integrates a unicycle x += v cos θ dt, y += v sin θ dt, θ += ω dt (v = linear.x, ω = angular.z
  of the latest command that had a valid rmw_zenoh attachment; rmw_zenoh drops samples without
  one, and so does this fleet).

The sdk opens one Zenoh session in peer mode (its bundled copy of rmw_zenoh's session config,
multicast scouting off) connected to --router. Publisher and subscriber of a robot share one node
id (the sdk would give each its own node), and node and entity ids come from one counter, as in
rmw_zenoh.

Log (--log, JSON lines): {"kind":"ready"} once all robots are declared (and `ready` on stdout);
{"kind":"cmd",...} for every cmd_vel sample; {"kind":"pose",...} at most 10 a second per robot;
{"kind":"final","poses":[[x,y,theta],...]} on exit. Exits 0 on SIGTERM/SIGINT or after
--duration-s.

--no-odom I: robot I's odometry never starts, as a robot whose driver failed to boot (its
command topic is still subscribed).

--latency-s L: a slow robot link, each way. A command is applied L seconds after it arrives,
and an odometry sample is published L seconds after it was measured, stamped with the time of
its measurement (as a robot behind a slow radio, whose clock is synced).
"""
import collections
import argparse
import os
import json
import math
import signal
import sys
import threading
import time

import ros2_common

ROBOT_NODE = "fake_robot"


def parse_starts(text):
    starts = []
    for part in text.split(";"):
        part = part.strip()
        if not part:
            continue
        vals = [float(v) for v in part.split(",")]
        if len(vals) != 3:
            raise argparse.ArgumentTypeError(f"start {part!r}: expected x,y,theta")
        starts.append(vals)
    if not starts:
        raise argparse.ArgumentTypeError("--start names no robot")
    return starts


def parse_silence(text):
    try:
        robot, a, b = text.split(":")
        return int(robot), float(a), float(b)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not ROBOT:FROM:TO")


def topic_in(ns, name):
    ns = ns.strip("/")
    return f"/{ns}/{name}" if ns else f"/{name}"


class Log:
    def __init__(self, path):
        self.lock = threading.Lock()
        self.f = open(path, "a", buffering=1) if path else None

    def write(self, obj):
        if self.f is None:
            return
        line = json.dumps(obj, separators=(",", ":"))
        with self.lock:
            self.f.write(line + "\n")

    def close(self):
        if self.f:
            self.f.close()


class Robot:
    def __init__(self, i, ns, start):
        self.i = i
        self.ns = ns
        self.x, self.y, self.theta = start
        self.v = 0.0
        self.w = 0.0
        self.cmd_at = None  # monotonic time of the latest applied command
        self.pending = collections.deque()  # --latency-s: (apply_at, v, w) of commands on their way
        self.outbox = collections.deque()  # --latency-s: (publish_at, stamp_ns, x, y, theta, v, w)
        self.last_pose_log = -math.inf
        self.silent = False
        self.pub = None
        self.sub = None
        self.raw_sub = None


def main():
    ap = argparse.ArgumentParser(description="independent fake fleet of ROS 2 diff-drive robots")
    ap.add_argument("--router", required=True, help="tcp/HOST:PORT (or tls/ with --tls) of the Zenoh router")
    ap.add_argument("--tls", metavar="DIR", help="mutual TLS as the identity in DIR (ca.pem cert.pem key.pem)")
    ap.add_argument("--domain", type=int, default=0)
    ap.add_argument("--namespace", default="/robot{i}", help="pattern; {i} is the robot id")
    ap.add_argument("--start", required=True, type=parse_starts, help="x,y,theta;x,y,theta;...")
    ap.add_argument("--rate-hz", type=float, default=50.0)
    ap.add_argument("--log", help="JSON lines file")
    ap.add_argument("--radius", type=float, default=0.0,
                    help="each robot's body radius around its axle (m): the fleet measures its own "
                         "smallest body-to-body gap at every integration step, in its final log line")
    ap.add_argument("--duration-s", type=float, help="default: until SIGTERM/SIGINT")
    ap.add_argument("--silence", type=parse_silence, action="append", default=[],
                    help="ROBOT:FROM:TO: that robot publishes no odom from FROM to TO seconds after "
                         "the fleet's first applied command (repeatable)")
    ap.add_argument("--no-odom", type=int, action="append", default=[], metavar="ROBOT",
                    help="that robot never publishes odom (its driver failed to boot): its cmd_vel "
                         "subscriber is declared, its pose never comes (repeatable)")
    stale = ap.add_mutually_exclusive_group()
    stale.add_argument("--hold-last", action="store_true", help="keep the last command forever (default)")
    stale.add_argument("--cmd-timeout-s", type=float, help="stop a robot whose last cmd_vel is older")
    ap.add_argument("--latency-s", type=float, default=0.0,
                    help="a slow link each way: commands applied, odometry published this much later")
    args = ap.parse_args()
    if args.rate_hz <= 0:
        ap.error("--rate-hz must be positive")
    if not args.latency_s >= 0:
        ap.error("--latency-s must be zero or positive")

    ros2_common.use_local_msgs()  # before the sdk's registry is first used
    from rosbags.typesys import Stores, get_typestore
    from zenoh_ros2_sdk import ROS2Publisher, ROS2Subscriber, ZenohSession

    router_ip, router_port = ros2_common.split_endpoint(args.router)
    if args.router.startswith("tls/") != (args.tls is not None):
        ap.error("a tls/ router needs --tls DIR, and --tls a tls/ router")
    if args.tls:
        # Before the sdk's session exists: it reads the override when it opens (rmw_zenoh's way).
        os.environ["ZENOH_CONFIG_OVERRIDE"] = ros2_common.secure_override(args.router, args.tls)
    log = Log(args.log)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())

    jazzy = get_typestore(Stores.ROS2_JAZZY)  # our own decoder of cmd_vel, not the sdk's store
    twist_type = "geometry_msgs/msg/Twist"
    odom_type = "nav_msgs/msg/Odometry"
    sm = ZenohSession.get_instance(router_ip, router_port)
    lock = threading.Lock()
    robots = [Robot(i, args.namespace.replace("{i}", str(i)), s) for i, s in enumerate(args.start)]

    first_cmd = [None]  # monotonic time of the first applied command, for --silence

    def on_cmd(robot, sample):
        t = time.time()
        att = sample.attachment
        parsed = ros2_common.parse_attachment(att.to_bytes() if att is not None else None)
        entry = {"kind": "cmd", "robot": robot.i, "t": t, "v": None, "w": None,
                 "seq": None, "ts_ns": None, "gid": None, "attachment_ok": parsed is not None}
        if parsed is not None:
            entry["seq"], entry["ts_ns"], gid = parsed
            entry["gid"] = gid.hex()
        try:
            msg = jazzy.deserialize_cdr(sample.payload.to_bytes(), twist_type)
            entry["v"], entry["w"] = float(msg.linear.x), float(msg.angular.z)
        except Exception as e:  # a malformed payload is logged, never applied
            entry["error"] = f"{type(e).__name__}: {e}"
        entry["applied"] = parsed is not None and entry["v"] is not None
        if entry["applied"]:
            with lock:
                if args.latency_s > 0:
                    robot.pending.append((time.monotonic() + args.latency_s, entry["v"], entry["w"]))
                else:
                    robot.v, robot.w, robot.cmd_at = entry["v"], entry["w"], time.monotonic()
                    if first_cmd[0] is None:
                        first_cmd[0] = robot.cmd_at
        log.write(entry)

    # One node per robot: the sdk gives each publisher/subscriber its own node id and NN token,
    # so both get the same id here and the subscriber's duplicate NN token is undeclared.
    counter = sm.get_next_node_id
    for r in robots:
        nid = counter()
        sm.get_next_node_id = lambda nid=nid: nid
        sm.get_next_entity_id = counter
        try:
            common = dict(node_name=ROBOT_NODE, namespace=r.ns, domain_id=args.domain,
                          router_ip=router_ip, router_port=router_port)
            r.pub = ROS2Publisher(topic=topic_in(r.ns, "odom"), msg_type=odom_type, **common)
            r.sub = ROS2Subscriber(topic=topic_in(r.ns, "cmd_vel"), msg_type=twist_type,
                                   callback=lambda _msg: None, **common)
        finally:
            del sm.get_next_node_id, sm.get_next_entity_id
        r.sub.node_token.undeclare()
        r.sub.node_token = None
        for ep, typ in ((r.pub, odom_type), (r.sub, twist_type)):
            want = (f"{args.domain}/{ep.topic.strip('/')}/{typ.split('/')[0]}::msg::dds_::"
                    f"{typ.split('/')[-1]}_/{ros2_common.EXPECTED_HASHES[typ]}")
            if ep.keyexpr != want:
                sys.exit(f"sdk key {ep.keyexpr} differs from rmw_zenoh's {want}")
        r.raw_sub = sm.session.declare_subscriber(r.sub.keyexpr, lambda s, r=r: on_cmd(r, s))

    T = r.pub.session_mgr.store.types
    Header, Time = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
    PoseWC, TwistWC = T["geometry_msgs/msg/PoseWithCovariance"], T["geometry_msgs/msg/TwistWithCovariance"]
    Pose, Point, Quat = T["geometry_msgs/msg/Pose"], T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Quaternion"]
    Twist, Vector3 = T["geometry_msgs/msg/Twist"], T["geometry_msgs/msg/Vector3"]
    import numpy as np

    zeros36 = np.zeros(36, dtype=np.float64)

    log.write({"kind": "ready"})
    print("ready", flush=True)

    # The fleet's own contact measurement, from its own integration (not from what deformo
    # records): the smallest distance between two axles, less two radii.
    min_gap = [math.inf]

    def measure():
        for a in range(len(robots)):
            for b in range(a + 1, len(robots)):
                d = math.hypot(robots[a].x - robots[b].x, robots[a].y - robots[b].y) - 2 * args.radius
                min_gap[0] = min(min_gap[0], d)

    period = 1.0 / args.rate_hz
    t0 = last = time.monotonic()
    next_tick = t0 + period
    while not stop.is_set():
        if args.duration_s is not None and time.monotonic() - t0 >= args.duration_s:
            break
        stop.wait(max(0.0, next_tick - time.monotonic()))
        if stop.is_set():
            break
        now = time.monotonic()
        dt, last = now - last, now
        next_tick = max(next_tick + period, now)
        stamp_ns = time.time_ns()
        with lock:
            measure()
        for r in robots:
            with lock:
                while r.pending and r.pending[0][0] <= now:
                    _, r.v, r.w = r.pending.popleft()
                    r.cmd_at = now
                    if first_cmd[0] is None:
                        first_cmd[0] = now
                v, w = r.v, r.w
                if args.cmd_timeout_s is not None and (r.cmd_at is None or now - r.cmd_at > args.cmd_timeout_s):
                    v = w = 0.0
                r.x += v * math.cos(r.theta) * dt
                r.y += v * math.sin(r.theta) * dt
                r.theta += w * dt
                x, y, th = r.x, r.y, r.theta
            with lock:
                since = None if first_cmd[0] is None else now - first_cmd[0]
            silent = r.i in args.no_odom or (
                since is not None and any(i == r.i and a <= since < b for i, a, b in args.silence))
            if silent != r.silent:
                r.silent = silent
                log.write({"kind": "silence" if silent else "speak", "robot": r.i, "t": stamp_ns / 1e9})
            if silent:
                continue
            r.outbox.append((now + args.latency_s, stamp_ns, x, y, th, v, w))
            while r.outbox and r.outbox[0][0] <= now:
                _, st, px, py, pth, pv, pw = r.outbox.popleft()
                r.pub.publish(
                    header=Header(stamp=Time(sec=st // 10**9, nanosec=st % 10**9), frame_id="odom"),
                    child_frame_id="base_footprint",
                    pose=PoseWC(pose=Pose(position=Point(x=px, y=py, z=0.0),
                                          orientation=Quat(x=0.0, y=0.0, z=math.sin(pth / 2), w=math.cos(pth / 2))),
                                covariance=zeros36),
                    twist=TwistWC(twist=Twist(linear=Vector3(x=pv, y=0.0, z=0.0), angular=Vector3(x=0.0, y=0.0, z=pw)),
                                  covariance=zeros36),
                )
            if now - r.last_pose_log >= 0.1:
                r.last_pose_log = now
                log.write({"kind": "pose", "robot": r.i, "t": stamp_ns / 1e9, "x": x, "y": y, "theta": th})

    with lock:
        poses = [[r.x, r.y, r.theta] for r in robots]
    log.write({"kind": "final", "poses": poses, "min_gap": min_gap[0] if robots else None})
    for r in robots:
        r.raw_sub.undeclare()
        r.sub.close()
        r.pub.close()
    sm.close()
    log.close()
    sys.exit(0)


if __name__ == "__main__":
    main()
