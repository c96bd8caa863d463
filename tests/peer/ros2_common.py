"""Shared helpers of the ROS 2 (rmw_zenoh) test peers: ros2_fleet.py, ros2_graph.py,
make_ros2_fixtures.py. Written from rmw_zenoh's design (shared/ROS2-NOTES.md), not from the
project's Rust code.

- MSGS_DIR: the upstream ROS 2 Jazzy .msg files (tests/peer/ros2_msgs) that zenoh-ros2-sdk reads
  instead of cloning ros2/common_interfaces (no internet here);
- use_local_msgs(): points the sdk's message registry at them (before any publisher/subscriber);
- the rmw_zenoh attachment (33 bytes in the zenoh-ext serializer's layout): parse and build;
- router endpoints `tcp/HOST:PORT` split into the sdk's (router_ip, router_port).
"""
import json
import os
import pathlib
import struct

MSGS_DIR = pathlib.Path(__file__).resolve().parent / "ros2_msgs"

TYPES = {
    "Twist": "geometry_msgs/msg/Twist",
    "TwistStamped": "geometry_msgs/msg/TwistStamped",
    "PoseStamped": "geometry_msgs/msg/PoseStamped",
    "Odometry": "nav_msgs/msg/Odometry",
}

# The RIHS01 hashes of ROS 2 Jazzy (REP 2011), as rmw_zenoh puts them in keys and tokens.
EXPECTED_HASHES = {
    "geometry_msgs/msg/Twist": "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a",
    "geometry_msgs/msg/TwistStamped": "RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64",
    "geometry_msgs/msg/PoseStamped": "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8",
    "nav_msgs/msg/Odometry": "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0",
}

ATTACHMENT_LEN = 33


def use_local_msgs():
    """Makes zenoh-ros2-sdk's global message registry read MSGS_DIR. Must run before the sdk's
    first get_registry() (any ROS2Publisher/ROS2Subscriber), which would else fix its default."""
    from zenoh_ros2_sdk import message_registry

    registry = message_registry.get_registry(messages_dir=str(MSGS_DIR))
    if registry.messages_dir != MSGS_DIR:
        raise RuntimeError(f"sdk registry already set to {registry.messages_dir}")
    return registry


def sdk_type_hash(msg_type):
    """The RIHS01 hash zenoh-ros2-sdk computes (its own code, utils.get_type_hash) from the .msg
    files of MSGS_DIR, as its ROS2Publisher/ROS2Subscriber do."""
    from zenoh_ros2_sdk.utils import get_type_hash, load_dependencies_recursive

    registry = use_local_msgs()
    definition = registry.get_msg_file_path(msg_type).read_text()
    deps = load_dependencies_recursive(msg_type, definition, registry)
    return get_type_hash(msg_type, msg_definition=definition, dependencies=deps)


def split_endpoint(endpoint):
    """`tcp/127.0.0.1:7447` -> ("127.0.0.1", 7447): the sdk takes only an IP and a port, and
    builds `tcp/<ip>:<port>` itself (a `tls/` endpoint goes in through `secure_override`)."""
    proto, sep, addr = endpoint.partition("/")
    if not sep or proto not in ("tcp", "tls"):
        raise ValueError(f"expected tcp/HOST:PORT or tls/HOST:PORT, got {endpoint!r}")
    host, sep, port = addr.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise ValueError(f"expected tcp/HOST:PORT, got {endpoint!r}")
    return host.strip("[]"), int(port)


def secure_override(endpoint, identity_dir):
    """rmw_zenoh's (and the sdk's) `ZENOH_CONFIG_OVERRIDE` for a session that reaches
    `endpoint` (tls/HOST:PORT) with mutual TLS, as the identity whose ca.pem, cert.pem and
    key.pem are in `identity_dir` (one of `mission certs`' directories)."""
    f = lambda name: json.dumps(os.path.join(os.path.abspath(identity_dir), name))
    tls = "transport/link/tls"
    return ";".join([
        f"connect/endpoints={json.dumps([endpoint])}",
        f"{tls}/root_ca_certificate={f('ca.pem')}",
        f"{tls}/connect_certificate={f('cert.pem')}",
        f"{tls}/connect_private_key={f('key.pem')}",
        f"{tls}/enable_mtls=true",
        f"{tls}/verify_name_on_connect=false",
    ])


def parse_attachment(raw):
    """Parses an rmw_zenoh attachment: i64 LE sequence number, i64 LE source timestamp (ns),
    the varint 0x10, the 16-byte GID. Returns (seq, ts_ns, gid) or None if it is not exactly
    that."""
    if raw is None:
        return None
    raw = bytes(raw)
    if len(raw) != ATTACHMENT_LEN or raw[16] != 0x10:
        return None
    seq, ts_ns = struct.unpack_from("<qq", raw, 0)
    return seq, ts_ns, raw[17:]


def zenoh_ext_attachment(seq, ts_ns, gid):
    """The attachment as rmw_zenoh's serializer makes it: zenoh-ext serialization of the tuple
    (int64, int64, bytes), here through eclipse-zenoh's zenoh.ext.z_serialize."""
    from zenoh.ext import Int64, z_serialize

    return z_serialize((Int64(seq), Int64(ts_ns), bytes(gid))).to_bytes()
