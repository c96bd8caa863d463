#!/usr/bin/env bash
# Builds the deformo container image FROM scratch, with what this machine has: the release
# binaries plus the shared libraries they link (as ldd lists them) and the dynamic loader.
#
#   docker/build.sh                          # cargo build --release, then the image deformo:latest
#   docker/build.sh --tag NAME:TAG           # another tag
#   docker/build.sh --bin-dir target/debug   # reuse binaries already built (the tests do this)
#
# Prints the image's tag and size on its last line.
set -euo pipefail
here=$PWD
cd "$(dirname "$0")/.."

tag=deformo:latest
bin_dir=
while [ $# -gt 0 ]; do
    case "$1" in
        --tag) tag=$2; shift 2 ;;
        --bin-dir) bin_dir=$2; shift 2 ;;
        -h|--help) sed -n '2,9p' "$0"; exit 0 ;;
        *) echo "build.sh: unknown argument $1" >&2; exit 2 ;;
    esac
done
case "$bin_dir" in ''|/*) ;; *) bin_dir=$here/$bin_dir ;; esac
bins=(agent sim-world mission deformo-router)
if [ -z "$bin_dir" ]; then
    cargo build --release --bins -p agent-process -p sim-world-process -p mission-cli -p deformo-router
    bin_dir=${CARGO_TARGET_DIR:-target}/release
fi
for b in "${bins[@]}"; do
    [ -x "$bin_dir/$b" ] || { echo "build.sh: no binary $bin_dir/$b" >&2; exit 1; }
done

ctx=$(mktemp -d "${TMPDIR:-/tmp}/deformo-image.XXXXXX")
trap 'rm -rf "$ctx"' EXIT
root=$ctx/rootfs
mkdir -p "$root/usr/local/bin" "$root/etc" "$root/records" "$root/missions"
for b in "${bins[@]}"; do
    # Debug info is most of a binary's size and nothing in a container reads it.
    if command -v strip >/dev/null; then
        strip -o "$root/usr/local/bin/$b" "$bin_dir/$b"
    else
        cp "$bin_dir/$b" "$root/usr/local/bin/$b"
    fi
    # The libraries and the loader, at the paths the binary was linked against: lines are
    # "name => /path (addr)" or "/path (addr)" for the loader; a static binary has none.
    { ldd "$bin_dir/$b" 2>/dev/null || true; } | awk '/=> \// { print $3 } /^[[:space:]]*\// { print $1 }' |
        while read -r lib; do
            [ -e "$root$lib" ] || cp -L --parents "$lib" "$root/"
        done
done
# Names resolve through /etc/hosts (Docker writes it) and then Docker's DNS (service names).
printf 'hosts: files dns\n' > "$root/etc/nsswitch.conf"
cp docker/Dockerfile "$ctx/Dockerfile"
docker build --quiet -t "$tag" "$ctx" >/dev/null
size=$(docker image inspect --format '{{.Size}}' "$tag")
echo "built $tag: $((size / 1000000)) MB ($size bytes)"
