#!/usr/bin/env python3
"""A Foxglove WebSocket client written to Foxglove's published protocol
(github.com/foxglove/ws-protocol, docs/spec.md), on PyPI's `websockets`, not on deformo's code
nor on Foxglove's SDK: what Foxglove's app does when it opens a live connection.

It connects (subprotocol `foxglove.sdk.v1`, or the spec's older name `foxglove.websocket.v1`),
reads `serverInfo` and `advertise`, subscribes to every channel, and for --duration-s decodes
each binary MessageData (opcode 0x01, u32 LE subscription id, u64 LE log time ns, payload) as
its channel's encoding says (JSON here). Prints one JSON object: "subprotocol", "server" (its
name), "channels" ({topic: {encoding, schemaName, schemaEncoding, schema_ok}}: schema_ok when
the schema is a JSON Schema object), "counts" ({topic: messages}), "bad" (messages that did not
decode), and "poses": [[t_s, [[x, y, z], ...]], ...] from /robots/poses (the message's own
timestamp, simulated time).

Usage: foxglove_client.py --url ws://127.0.0.1:8765 --duration-s 3
"""
import argparse
import json
import struct
import time

from websockets.sync.client import connect

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
MESSAGE_DATA = 0x01


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--url", required=True)
    ap.add_argument("--duration-s", type=float, required=True)
    ap.add_argument("--connect-timeout-s", type=float, default=20.0)
    args = ap.parse_args()

    deadline = time.monotonic() + args.connect_timeout_s
    while True:
        try:
            ws = connect(args.url, subprotocols=SUBPROTOCOLS, open_timeout=5, max_size=None)
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)
    out = {"subprotocol": ws.subprotocol, "server": None, "channels": {}, "counts": {}, "bad": 0, "poses": []}
    by_id, subs = {}, {}
    end = time.monotonic() + args.duration_s
    with ws:
        while time.monotonic() < end:
            try:
                msg = ws.recv(timeout=max(0.01, end - time.monotonic()))
            except TimeoutError:
                break
            if isinstance(msg, str):
                m = json.loads(msg)
                if m.get("op") == "serverInfo":
                    out["server"] = m.get("name")
                elif m.get("op") == "advertise":
                    new = []
                    for c in m["channels"]:
                        by_id[c["id"]] = c
                        try:
                            schema_ok = json.loads(c.get("schema", "")).get("type") == "object"
                        except (ValueError, AttributeError):
                            schema_ok = False
                        out["channels"][c["topic"]] = {
                            "encoding": c.get("encoding"),
                            "schemaName": c.get("schemaName"),
                            "schemaEncoding": c.get("schemaEncoding"),
                            "schema_ok": schema_ok,
                        }
                        sid = len(subs) + 1
                        subs[sid] = c["id"]
                        new.append({"id": sid, "channelId": c["id"]})
                    if new:
                        ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
                continue
            if not msg or msg[0] != MESSAGE_DATA or len(msg) < 13:
                continue
            sid, _log_ns = struct.unpack_from("<IQ", msg, 1)
            chan = by_id.get(subs.get(sid))
            if chan is None:
                out["bad"] += 1
                continue
            topic = chan["topic"]
            try:
                body = json.loads(msg[13:].decode("utf-8")) if chan.get("encoding") == "json" else None
            except ValueError:
                out["bad"] += 1
                continue
            out["counts"][topic] = out["counts"].get(topic, 0) + 1
            if topic == "/robots/poses" and body is not None:
                ts = body["timestamp"]
                t = ts["sec"] + ts["nsec"] * 1e-9
                out["poses"].append([t, [[p["position"]["x"], p["position"]["y"], p["position"]["z"]]
                                         for p in body["poses"]]])
    print(json.dumps(out))


if __name__ == "__main__":
    main()
