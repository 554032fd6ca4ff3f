#!/bin/sh
# The CI regression gate, as the GitHub Actions and GitLab CI examples of docs/ci.md run it (and
# server/tests/suite/gate.rs runs it too, so the documented commands are the tested ones):
#
#   1. build the fixed-point C firmware (the campaign tests it, a process on a pseudo-terminal
#      as the TMS320 sits on its UART);
#   2. run the Monte Carlo campaign on the pty link: candidate.json and run.xml (JUnit);
#   3. gate candidate.json against the committed baseline: gate.xml (JUnit) and gate.json.
#
# Exit 0 when every run passed and no metric regressed; 1 when a run failed a criterion or a
# metric regressed (the gate names it on stderr); 2 on an error (a build, bad input).
#
# Environment: WIPRIG (the binary; default target/release/wiprig), CAMPAIGN (default
# ci/gate-campaign.json), BASELINE (default ci/baseline.json), OUT (where the reports go;
# default ci/out), LINK (default pty). Run from the repository's root.
set -u
WIPRIG=${WIPRIG:-target/release/wiprig}
CAMPAIGN=${CAMPAIGN:-ci/gate-campaign.json}
BASELINE=${BASELINE:-ci/baseline.json}
OUT=${OUT:-ci/out}
LINK=${LINK:-pty}

make -C firmware/c >&2 || exit 2
mkdir -p "$OUT" || exit 2

"$WIPRIG" run "$CAMPAIGN" --link "$LINK" --json "$OUT/candidate.json" --junit "$OUT/run.xml"
run=$?
# A failed criterion (1) still goes through the gate, which says which metric moved and by how
# much; an error (2) or a run the rig could not judge (3) leaves nothing to gate.
case $run in
  0 | 1) ;;
  *) echo "ci/gate.sh: wiprig run exited $run: not gated" >&2; exit "$run" ;;
esac

"$WIPRIG" gate --baseline "$BASELINE" --candidate "$OUT/candidate.json" \
  --junit "$OUT/gate.xml" --json "$OUT/gate.json"
gate=$?
if [ "$gate" -ne 0 ]; then
  exit "$gate"
fi
exit "$run"
