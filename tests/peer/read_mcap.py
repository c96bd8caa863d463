"""Reads an MCAP recording with the independent `mcap` package (PyPI) and prints what a test
checks, as one JSON object:

- channels: topic, message_encoding, schema name, schema encoding, and the schema's own
  "title" (it must parse as JSON), from the summary section (what Foxglove reads first);
- counts: messages per topic, read record by record in file order (CRCs checked), and
  indexed: the same through the summary's index (how Foxglove seeks);
- digest: sha256 over every message (topic, log time, publish time, data) in file order;
- time_ok: every log time equals its publish time and never decreases in file order;
- first/last: the first and last decoded message of each topic;
- log_levels: how many /events messages of each level;
- live_counts: how many /metrics messages of each `live` count;
- min_gaps: each /metrics message's `min_gap` in file order (null where there is none);
- contacts: each /robots message's `contact` metadata in file order (null where there is none).

Usage: read_mcap.py FILE.mcap
"""

import hashlib
import json
import sys

from mcap.reader import NonSeekingReader, SeekingReader


def main(path):
    out = {"channels": [], "counts": {}, "indexed": {}, "first": {}, "last": {}, "log_levels": {}, "live_counts": {},
           "min_gaps": [], "contacts": []}
    digest = hashlib.sha256()
    time_ok = True
    prev = -1
    with open(path, "rb") as f:
        for _schema, channel, message in NonSeekingReader(f, validate_crcs=True).iter_messages(
            log_time_order=False
        ):
            topic = channel.topic
            out["counts"][topic] = out["counts"].get(topic, 0) + 1
            for part in (topic.encode(), message.log_time.to_bytes(8, "little"),
                         message.publish_time.to_bytes(8, "little"), message.data):
                digest.update(len(part).to_bytes(8, "little"))
                digest.update(part)
            if message.log_time != message.publish_time or message.log_time < prev:
                time_ok = False
            prev = message.log_time
            decoded = json.loads(message.data)
            out["first"].setdefault(topic, decoded)
            out["last"][topic] = decoded
            if topic == "/events":
                level = str(decoded["level"])
                out["log_levels"][level] = out["log_levels"].get(level, 0) + 1
            if topic == "/metrics":
                live = str(decoded["live"])
                out["live_counts"][live] = out["live_counts"].get(live, 0) + 1
                out["min_gaps"].append(decoded.get("min_gap"))
            if topic == "/robots":
                meta = {kv["key"]: kv["value"] for e in decoded["entities"] for kv in e["metadata"]}
                out["contacts"].append(meta.get("contact"))
    with open(path, "rb") as f:
        reader = SeekingReader(f, validate_crcs=True)
        summary = reader.get_summary()
        for cid in sorted(summary.channels):
            ch = summary.channels[cid]
            schema = summary.schemas[ch.schema_id]
            out["channels"].append({
                "topic": ch.topic,
                "message_encoding": ch.message_encoding,
                "schema_name": schema.name,
                "schema_encoding": schema.encoding,
                "schema_title": json.loads(schema.data).get("title"),
            })
        for _schema, channel, _message in reader.iter_messages():
            out["indexed"][channel.topic] = out["indexed"].get(channel.topic, 0) + 1
        # A channel without messages counts 0 (rather than missing).
        for ch in summary.channels.values():
            out["counts"].setdefault(ch.topic, 0)
            out["indexed"].setdefault(ch.topic, 0)
    out["digest"] = digest.hexdigest()
    out["time_ok"] = time_ok
    json.dump(out, sys.stdout)
    print()


if __name__ == "__main__":
    main(sys.argv[1])
