#!/usr/bin/env python3
"""Regenerates the ROS 2 byte fixtures of mission/src/ros2/fixtures/ with independent Python
packages, and checks the type hashes they go with:

- CDR payloads (XCDR1 little-endian, with the 4-byte encapsulation header) by `rosbags`'
  serialize_cdr on its built-in ROS 2 Jazzy typestore;
- the rmw_zenoh attachment by zenoh-ros2-sdk's own builder (zenoh_ros2_sdk.attachment), checked
  equal to eclipse-zenoh's zenoh.ext.z_serialize of (Int64, Int64, bytes), rmw_zenoh's layout;
- the RIHS01 hashes of Twist, TwistStamped, PoseStamped and Odometry: rosbags' hash_rihs01
  (Jazzy typestore) and zenoh-ros2-sdk's own computation from tests/peer/ros2_msgs must both
  equal the expected values;
- the `ros2msg` schemas a rosbag2 recording carries (`mission export --rosbag2`, issue 34): rosbags'
  generate_msgdef on the same typestore, one file per type in fixtures/msgdefs/, with each type's
  RIHS01 hash printed as "ok TYPE: rosbags HASH" for the Rust constants to be compared with.

Each fixture is one line of lowercase hex with no trailing newline.
Run: python tests/peer/make_ros2_fixtures.py [--check]  (--check: compare, write nothing;
exit 1 on any difference).
"""
import argparse
import math
import pathlib
import sys

import numpy as np
from rosbags.typesys import Stores, get_typestore

import ros2_common

FIXTURES = pathlib.Path(__file__).resolve().parents[2] / "mission" / "src" / "ros2" / "fixtures"


def payloads():
    ts = get_typestore(Stores.ROS2_JAZZY)
    T = ts.types
    Vector3 = T["geometry_msgs/msg/Vector3"]
    Twist = T["geometry_msgs/msg/Twist"]
    Header = T["std_msgs/msg/Header"]
    Time = T["builtin_interfaces/msg/Time"]
    Point = T["geometry_msgs/msg/Point"]
    Quaternion = T["geometry_msgs/msg/Quaternion"]
    Pose = T["geometry_msgs/msg/Pose"]

    twist = Twist(linear=Vector3(x=0.1, y=-0.2, z=0.0), angular=Vector3(x=0.0, y=0.0, z=1.5))
    twist_stamped = T["geometry_msgs/msg/TwistStamped"](
        header=Header(stamp=Time(sec=12, nanosec=345000000), frame_id="base_link"), twist=twist
    )
    odometry = T["nav_msgs/msg/Odometry"](
        header=Header(stamp=Time(sec=1765000000, nanosec=5), frame_id="odom"),
        child_frame_id="base_footprint",
        pose=T["geometry_msgs/msg/PoseWithCovariance"](
            pose=Pose(
                position=Point(x=1.25, y=-0.5, z=0.0),
                orientation=Quaternion(x=0.0, y=0.0, z=math.sin(0.35), w=math.cos(0.35)),
            ),
            covariance=np.array([0.5 * k for k in range(36)], dtype=np.float64),
        ),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](
            twist=Twist(linear=Vector3(x=0.2, y=0.0, z=0.0), angular=Vector3(x=0.0, y=0.0, z=-0.3)),
            covariance=np.zeros(36, dtype=np.float64),
        ),
    )
    pose_stamped = T["geometry_msgs/msg/PoseStamped"](
        header=Header(stamp=Time(sec=3, nanosec=4), frame_id="map"),
        pose=Pose(position=Point(x=2.0, y=3.0, z=0.0), orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)),
    )
    out = {}
    for name, typ, msg in (
        ("twist", "geometry_msgs/msg/Twist", twist),
        ("twist_stamped", "geometry_msgs/msg/TwistStamped", twist_stamped),
        ("odometry", "nav_msgs/msg/Odometry", odometry),
        ("pose_stamped", "geometry_msgs/msg/PoseStamped", pose_stamped),
    ):
        raw = bytes(ts.serialize_cdr(msg, typ))
        back = ts.deserialize_cdr(raw, typ)
        if bytes(ts.serialize_cdr(back, typ)) != raw:
            sys.exit(f"{name}: rosbags round trip differs")
        out[name] = raw
    if len(out["twist"]) != 52 or out["twist"][:4] != b"\x00\x01\x00\x00":
        sys.exit("twist: not the 52-byte XCDR1 LE payload")
    return ts, out


def attachment():
    from zenoh_ros2_sdk.attachment import Attachment

    seq, ts_ns, gid = 7, 1765000000123456789, bytes(range(16))
    sdk = Attachment(sequence_id=seq, timestamp_ns=ts_ns, gid=gid).to_bytes()
    ext = ros2_common.zenoh_ext_attachment(seq, ts_ns, gid)
    if sdk != ext or len(sdk) != ros2_common.ATTACHMENT_LEN:
        sys.exit(f"attachment: sdk {sdk.hex()} != zenoh.ext {ext.hex()}")
    if ros2_common.parse_attachment(sdk) != (seq, ts_ns, gid):
        sys.exit("attachment: does not parse back")
    return sdk


def check_hashes(ts):
    bad = 0
    for typ, want in ros2_common.EXPECTED_HASHES.items():
        rb = ts.hash_rihs01(typ)
        sdk = ros2_common.sdk_type_hash(typ)
        ok = rb == want and sdk == want
        bad += not ok
        print(f"{'ok ' if ok else 'BAD'} {typ}: rosbags {rb} sdk {sdk}")
    return bad == 0


# The types of a rosbag2 recording, and their schema files.
BAG_TYPES = [
    "nav_msgs/msg/Odometry",
    "geometry_msgs/msg/PoseStamped",
    "geometry_msgs/msg/PoseArray",
    "visualization_msgs/msg/MarkerArray",
    "diagnostic_msgs/msg/DiagnosticArray",
    "rcl_interfaces/msg/Log",
]


def msgdefs(ts):
    out = {}
    for typ in BAG_TYPES:
        text, _md5 = ts.generate_msgdef(typ, ros_version=2)
        out[typ.replace("/msg/", "__").replace("/", "__")] = text
        print(f"ok {typ}: rosbags {ts.hash_rihs01(typ)}")
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="compare with the checked-in files only")
    args = ap.parse_args()
    ts, files = payloads()
    files["attachment"] = attachment()
    ok = check_hashes(ts)
    FIXTURES.mkdir(parents=True, exist_ok=True)
    (FIXTURES / "msgdefs").mkdir(exist_ok=True)
    wanted = [(f"{name}.hex", raw.hex(), len(raw)) for name, raw in files.items()]
    wanted += [(f"msgdefs/{name}.msg", text, len(text)) for name, text in msgdefs(ts).items()]
    for rel, text, size in wanted:
        path = FIXTURES / rel
        if args.check:
            same = path.exists() and path.read_text() == text
            ok &= same
            print(f"{'ok ' if same else 'BAD'} {rel} ({size} bytes)")
        else:
            path.write_text(text)
            print(f"wrote {rel} ({size} bytes)")
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
