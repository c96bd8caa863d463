#!/usr/bin/env python3
"""A hostile peer of a deformo team, written against the wire format (README, "Protocol";
mission/src/wire.rs), not through the project's encoder: it encodes bincode 2 (standard
configuration: little-endian, varint integers) by hand and speaks through the independent
`eclipse-zenoh` Python package.

It connects to a running team, learns the world's epoch and tick from the sensing it can read
(open mode: anyone can), and for `--seconds` sends well-formed forgeries of every message kind
and declares forged tokens of every kind:

  cmd     Command with an unsensed tick (u64::MAX), with another epoch, for another robot's key
  pose    Pose with a future tick (u64::MAX), with another epoch
  sense   Sensed with a tick far ahead, with another epoch
  event   a flood of well-formed events (past the world's rate limit), an oversized one
  stats   a report with too many refusal reasons
  other   another team's messages, another wire version, a 2 MiB payload
  tokens  alive/world/<zid>, alive/<i>/<zid> for live robots, claim/<i>/<zid>
  mission a queryable answering the mission query with a mission that fails validation and
          one of another name, both from a session holding a (forged) world token

On exit it prints one JSON object: how many of each forgery it sent.
"""
import argparse
import json
import struct
import sys
import threading
import time

import zenoh

WIRE_VERSION = 6


def varint(x):
    """bincode 2 unsigned varint."""
    if x < 251:
        return bytes([x])
    if x < 1 << 16:
        return b"\xfb" + struct.pack("<H", x)
    if x < 1 << 32:
        return b"\xfc" + struct.pack("<I", x)
    return b"\xfd" + struct.pack("<Q", x)


def string(s):
    b = s.encode()
    return varint(len(b)) + b


def f64s(*xs):
    return b"".join(struct.pack("<d", x) for x in xs)


def message(team, variant, fields, version=WIRE_VERSION):
    return varint(version) + string(team) + varint(variant) + fields


def goal(centroid=(0.0, 0.0, 0.0), theta=0.0, axis=(0.0, 0.0, 1.0), scale=1.0, hold_s=0.0):
    """A WireTarget: centroid, theta (rad), axis, scale, hold_s."""
    return f64s(*centroid) + f64s(theta) + f64s(*axis) + f64s(scale, hold_s)


def option(x):
    """bincode 2's Option<u64>: 0 for None, 1 then the value."""
    return b"\x00" if x is None else b"\x01" + varint(x)


def sensed(team, i, epoch, tick, pos=(0.0, 0.0, 0.0), members=(), held=None):
    body = varint(i) + varint(epoch) + varint(tick) + f64s(0.0) + f64s(*pos) + varint(0) + goal() + b"\x00"
    body += varint(len(members)) + b"".join(varint(m) for m in members)
    body += option(held)  # version 5: the tick of the robot's command the world held
    body += varint(0)  # version 6: the silent members (robots hung in lockstep): none
    return message(team, 0, body)


def pose(team, i, epoch, tick, pos=(0.0, 0.0, 0.0), vel=(0.0, 0.0, 0.0), ahead=0):
    # version 5: the robot's last command after its position, then how many ticks ahead of
    # `tick` the position is (its own prediction; 0: as sensed)
    body = varint(i) + varint(epoch) + varint(tick) + f64s(*pos) + f64s(*vel) + varint(ahead)
    return message(team, 1, body)


def command(team, i, epoch, tick, vel=(0.0, 0.0, 0.0)):
    return message(team, 2, varint(i) + varint(epoch) + varint(tick) + f64s(*vel))


def event(team, i, ev):
    return message(team, 3, varint(i) + varint(int(time.time() * 1000)) + string(json.dumps(ev)))


def stats(team, i, reasons):
    body = varint(i) + varint(1) + varint(2) + varint(3) + varint(4) + varint(len(reasons))
    body += b"".join(string(r) + varint(n) for r, n in sorted(reasons.items()))
    return message(team, 4, body)


def mission_reply(team, toml):
    return message(team, 5, string(toml))


def retarget(team, nonce, centroid=(0.0, 0.0, 0.0), scale=1.0):
    """Operator → world on `target`: switch to this target."""
    return message(team, 6, varint(nonce) + goal(centroid=centroid, scale=scale))


class Reader:
    """Decodes what a Sensed carries up to its tick: enough to learn the world's epoch."""

    def __init__(self, b):
        self.b, self.i = b, 0

    def varint(self):
        x = self.b[self.i]
        self.i += 1
        if x < 251:
            return x
        n, fmt = {251: (2, "<H"), 252: (4, "<I"), 253: (8, "<Q")}[x]
        v = struct.unpack(fmt, self.b[self.i:self.i + n])[0]
        self.i += n
        return v

    def string(self):
        n = self.varint()
        s = self.b[self.i:self.i + n].decode()
        self.i += n
        return s


def open_client(endpoint, who, patience_s=30.0):
    """A Zenoh client session on `endpoint`, no multicast; retried while the process it
    connects to is not up yet, and exit 1 naming `who` after `patience_s`."""
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    deadline = time.time() + patience_s
    while True:
        try:
            return zenoh.open(conf)
        except Exception as e:  # the router may not be up yet
            if time.time() > deadline:
                print(f"{who}: cannot connect: {e}", file=sys.stderr)
                sys.exit(1)
            time.sleep(0.2)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--connect", required=True)
    ap.add_argument("--team", required=True)
    ap.add_argument("--n", type=int, required=True)
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--spare", type=int, default=-1, help="a robot id whose holder token is not forged")
    args = ap.parse_args()
    team, n = args.team, args.n
    s = open_client(args.connect, "forger")
    k = lambda rest: f"deformo/{team}/{rest}"
    seen = {"epoch": None, "tick": 0}
    lock = threading.Lock()

    def on_sense(sample):
        r = Reader(bytes(sample.payload.to_bytes()))
        if r.varint() != WIRE_VERSION or r.string() != team or r.varint() != 0:
            return
        r.varint()  # id
        epoch, tick = r.varint(), r.varint()
        with lock:
            seen["epoch"], seen["tick"] = epoch, max(tick, seen["tick"])

    sub = s.declare_subscriber(k("sense/*"), on_sense)
    t0 = time.time()
    while seen["epoch"] is None and time.time() < t0 + 30:
        time.sleep(0.05)
    if seen["epoch"] is None:
        print("forger: never saw the world's sensing", file=sys.stderr)
        sys.exit(1)

    me = str(s.info.zid())
    tokens = [s.liveliness().declare_token(k(f"alive/world/{me}"))]
    tokens += [s.liveliness().declare_token(k(f"alive/{i}/{me}")) for i in range(n) if i != args.spare]
    tokens += [s.liveliness().declare_token(k(f"claim/{i}/0")) for i in range(n)]
    bad_mission = (
        f'name = "{team}"\n[shape]\npoints = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]\n'
        '[[target]]\ncentroid = [1.0, 0.0]\n[control]\nlaw = "decoupled"\nrate_hz = 1e10\n[world]\ndelay_ms = 1e22\n'
    )
    other_name = bad_mission.replace(f'name = "{team}"', 'name = "not-the-team"').replace("rate_hz = 1e10", "rate_hz = 50.0").replace("delay_ms = 1e22", "delay_ms = 0.0")
    sent = {}

    def count(kind, c=1):
        sent[kind] = sent.get(kind, 0) + c

    def on_query(q):
        q.reply(k("mission"), mission_reply(team, bad_mission))
        q.reply(k("mission"), mission_reply(team, other_name))
        count("mission-reply", 2)

    qbl = s.declare_queryable(k("mission"), on_query)
    count("token", len(tokens))
    put = lambda key, b, kind: (s.put(k(key), b), count(kind))
    huge = b"\x00" * (2 << 20)
    end = time.time() + args.seconds
    rounds = 0
    while time.time() < end:
        with lock:
            e, t = seen["epoch"], seen["tick"]
        for i in range(n):
            put(f"cmd/{i}", command(team, i, e, 2**64 - 1, (0.5, 0.0, 0.0)), "cmd-unsensed-tick")
            put(f"cmd/{i}", command(team, i, e + 1, t, (0.5, 0.0, 0.0)), "cmd-epoch")
            put(f"cmd/{i}", command(team, (i + 1) % n, e, t), "cmd-key-mismatch")
            put(f"pose/{i}", pose(team, i, e, 2**64 - 1, (9.0, 9.0, 0.0)), "pose-future-tick")
            put(f"pose/{i}", pose(team, i, e + 7, t, (9.0, 9.0, 0.0)), "pose-epoch")
            put(f"pose/{i}", pose("another-team", i, e, t), "pose-team")
            put(f"cmd/{i}", varint(9) + command(team, i, e, t)[1:], "cmd-version")
        if rounds % 20 == 0:
            # A sensing far ahead, and one of another epoch, for one robot now and then: each
            # holds that robot back only while fresh.
            put("sense/0", sensed(team, 0, e, t + 10**9), "sense-future-tick")
            put("sense/1", sensed(team, 1, e + 3, t), "sense-epoch")
            put("cmd/0", huge, "too-large")
            put("event/1", event(team, 1, {"kind": "moving", "detail": {"members": list(range(5000))}}), "event-too-large")
            put("stats/2", stats(team, 2, {f"r{j}": 1 for j in range(64)}), "stats-too-many-reasons")
        if rounds < 3:
            for _ in range(300):
                put("event/3", event(team, 3, {"kind": "world-down", "detail": {}}), "event-flood")
        rounds += 1
        time.sleep(0.01)
    for tk in tokens:
        tk.undeclare()
    qbl.undeclare()
    sub.undeclare()
    s.close()
    print(json.dumps(sent, sort_keys=True))


if __name__ == "__main__":
    main()
