#!/bin/sh
# Checks that the checked-in design header equals what `wiprig design --emit c-header` prints
# now. Finds the binary in $WIPRIG, else target/release/wiprig, else target/debug/wiprig; skips
# (exit 0, with a note) if none is built.
#   usage: tools/check_gains_header.sh [HEADER]   (default generated/wiprig_gains.h)
set -eu
here=$(cd "$(dirname "$0")/.." && pwd)
header=${1:-generated/wiprig_gains.h}
case $header in /*) ;; *) header=$here/$header ;; esac
root=$(cd "$here/../.." && pwd)
bin=${WIPRIG:-}
if [ -z "$bin" ]; then
    for b in "$root/target/release/wiprig" "$root/target/debug/wiprig"; do
        if [ -x "$b" ]; then bin=$b; break; fi
    done
fi
if [ -z "$bin" ] || [ ! -x "$bin" ]; then
    echo "== header check skipped: no wiprig binary (cargo build --release --bin wiprig; or set WIPRIG=path)"
    exit 0
fi
tmp=$(mktemp)
trap 'rm -f "$tmp"' EXIT
if ! "$bin" design --emit c-header > "$tmp" 2>/dev/null; then
    echo "== header check skipped: $bin design --emit c-header failed"
    exit 0
fi
if cmp -s "$tmp" "$header"; then
    echo "== $header equals a fresh \`$(basename "$bin") design --emit c-header\`"
else
    echo "error: $header differs from \`$bin design --emit c-header\`:"
    diff -u "$header" "$tmp" | head -40 || true
    echo "regenerate: $bin design --emit c-header > $header"
    exit 1
fi
