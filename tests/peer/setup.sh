#!/usr/bin/env bash
# Makes the Python environment of the independent test peer (tests/peer/forger.py): a venv
# under target/ with the pinned eclipse-zenoh, matching the Rust crate's 1.10 protocol.
# Idempotent; prints the venv's python on its last line. Needs PyPI on first use.
set -euo pipefail
cd "$(dirname "$0")/../.."
venv=${CARGO_TARGET_DIR:-target}/peer-venv
if ! "$venv/bin/python" -c 'import zenoh' >/dev/null 2>&1; then
    python3 -m venv "$venv" >&2
    "$venv/bin/pip" install --quiet --disable-pip-version-check 'eclipse-zenoh==1.10.2' >&2
fi
echo "$(cd "$venv" && pwd)/bin/python"
