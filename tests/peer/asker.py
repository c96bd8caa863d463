#!/usr/bin/env python3
"""A crowd of mission fetches at once, through the independent `eclipse-zenoh` Python package:
what a large team's agents do when they start together.

It connects to a world, then sends `--queries` gets for the mission key (`deformo/<team>/mission`)
in one burst, each with Zenoh's default congestion control for a query (block), before reading
any reply, and waits for them all. It does this `--rounds` times and prints one JSON object:
per round how many queries were answered with a payload, the payload's size, and the seconds
the round took. An answer that does not come (the world's link closed, the world stuck) shows
as a shortfall, not a hang: each get has a `--timeout`.
"""
import argparse
import json
import sys
import time

from forger import open_client


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--connect", required=True)
    ap.add_argument("--team", required=True)
    ap.add_argument("--queries", type=int, default=100)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--timeout", type=float, default=10.0)
    args = ap.parse_args()

    s = open_client(args.connect, "asker")
    key = f"deformo/{args.team}/mission"

    # The world serves once it is up: wait for one answer first (a get with nobody serving ends
    # at once with no reply).
    deadline = time.time() + 30
    size = None
    while size is None:
        for r in s.get(key, timeout=2.0):
            if r.ok is not None:
                size = len(r.ok.payload.to_bytes())
        if size is None:
            if time.time() > deadline:
                print("the world never answered a single query", file=sys.stderr)
                sys.exit(1)
            time.sleep(0.2)

    rounds = []
    for _ in range(args.rounds):
        t0 = time.time()
        pending = [s.get(key, timeout=args.timeout) for _ in range(args.queries)]
        answered = 0
        for handler in pending:
            if any(r.ok is not None and len(r.ok.payload.to_bytes()) == size for r in handler):
                answered += 1
        rounds.append({"asked": args.queries, "answered": answered, "seconds": round(time.time() - t0, 3)})
    s.close()
    print(json.dumps({"bytes": size, "rounds": rounds}))


if __name__ == "__main__":
    main()
