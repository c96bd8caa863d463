#!/usr/bin/env bash
# Headless Chromium for the browser suite (tests/tests/e2e/view.rs): Debian's `chromium` package,
# installed with apt-get where it is missing and we are root (CI runs as root; the package
# lists are refreshed only if the first try finds nothing to install). Prints the browser's
# path on its last line; exits 1, saying why on stderr, when there is none and none can be
# installed.
set -euo pipefail

find_browser() {
    local b
    for b in chromium chromium-browser; do
        if command -v "$b" >/dev/null 2>&1; then
            command -v "$b"
            return 0
        fi
    done
    return 1
}

if find_browser; then
    exit 0
fi
if [ "$(id -u)" != 0 ] || ! command -v apt-get >/dev/null 2>&1; then
    echo "no chromium on PATH, and it cannot be installed here (needs root and apt-get)" >&2
    exit 1
fi
export DEBIAN_FRONTEND=noninteractive
if ! apt-get install -y -qq chromium >&2; then
    apt-get update -qq >&2
    apt-get install -y -qq chromium >&2
fi
find_browser || { echo "apt-get install chromium left no chromium on PATH" >&2; exit 1; }
