#!/bin/sh
# The C firmware against a design header for ANOTHER parameter set (test/other_params.json:
# a 10 kg upper weight, r = 0.17 m, d = 0.8 m). Proves that the header carries everything
# design-dependent: for each observer choice it generates
#   wiprig design --params test/other_params.json --observer-gain CHOICE --emit c-header
# checks its bases against an independent linearization (tools/check_design_header.py), builds
# the core against it and runs test/test_header.c (the core's observer coefficients equal the
# header's design; the settings decode), and, for the default choice, runs the open-loop
# differential test against the Rust firmware designed for the same file
# (wiprig-firmware --params test/other_params.json). Skips (exit 0, with a note) without the
# wiprig binary; the differential part skips without the Rust firmware or python3.
#   usage: tools/check_other_params.sh [MAKE]
set -eu
here=$(cd "$(dirname "$0")/.." && pwd)
root=$(cd "$here/../.." && pwd)
make=${1:-make}
params=test/other_params.json
bin=${WIPRIG:-}
if [ -z "$bin" ]; then
    for b in "$root/target/release/wiprig" "$root/target/debug/wiprig"; do
        if [ -x "$b" ]; then bin=$b; break; fi
    done
fi
if [ -z "$bin" ] || [ ! -x "$bin" ]; then
    echo "== other-params check skipped: no wiprig binary (cargo build --release --bin wiprig; or set WIPRIG=path)"
    exit 0
fi
cd "$here"
have_py=no
if command -v python3 >/dev/null 2>&1; then have_py=yes; fi
for choice in moment min-norm wheel-row; do
    out=build/other/$choice
    mkdir -p "$out"
    "$bin" design --params "$params" --observer-gain "$choice" --emit c-header > "$out/wiprig_gains.h"
    if cmp -s "$out/wiprig_gains.h" generated/wiprig_gains.h; then
        echo "error: the header for $params equals the reference one"; exit 1
    fi
    if [ $have_py = yes ]; then python3 tools/check_design_header.py "$out/wiprig_gains.h"; fi
    "$make" --no-print-directory -s BUILD="$out" GAINS_HEADER="$out/wiprig_gains.h" \
        "$out/test/test_header" "$out/wiprig-fw-c"
    "$out/test/test_header" > "$out/test_header.out"
done
if [ $have_py = yes ]; then
    python3 tools/diff_vs_rust.py --c build/other/moment/wiprig-fw-c \
        --rust-arg=--params --rust-arg="$here/$params" --bound
else
    echo "== other-params differential test skipped: no python3"
fi
