#!/usr/bin/env bash
# Makes the Python environment of the independent test peers (tests/peer/forger.py, intruder.py,
# asker.py, read_mcap.py, ros2_fleet.py, ros2_graph.py, make_ros2_fixtures.py, foxglove_client.py): a venv under target/ with
# the pinned eclipse-zenoh, matching the Rust crate's 1.10 protocol, the pinned mcap reader, and
# the ROS 2 side's two independent packages: rosbags (CDR and RIHS01 hashes from its own Jazzy
# typestore) and zenoh-ros2-sdk (an rmw_zenoh-style peer, fed the .msg files of
# tests/peer/ros2_msgs), and PyPI's `websockets` for the Foxglove client. Idempotent: a venv that lacks a pin (one made before a pin was added)
# gets it installed; prints the venv's python on its last line. Needs PyPI on first use.
set -euo pipefail
cd "$(dirname "$0")/../.."
venv=${CARGO_TARGET_DIR:-target}/peer-venv
pins=('eclipse-zenoh==1.10.2' 'mcap==1.6.0' 'rosbags==0.11.9' 'zenoh-ros2-sdk==0.1.8' 'websockets==15.0.1')
[ -x "$venv/bin/python" ] || python3 -m venv "$venv" >&2
# Exits non-zero unless every pin is installed at its version.
check='
import sys
from importlib.metadata import version
sys.exit(any(version(n) != v for n, v in (p.split("==") for p in sys.argv[1:])))
'
if ! "$venv/bin/python" -c "$check" "${pins[@]}" >/dev/null 2>&1; then
    "$venv/bin/pip" install --quiet --disable-pip-version-check "${pins[@]}" >&2
fi
echo "$(cd "$venv" && pwd)/bin/python"
