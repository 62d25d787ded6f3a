#!/usr/bin/env bash
# Benchmark (not a test) of reading STEP files part by part (issue 15; not yet what import
# does): per file, the Rust index of its records and parts, OCCT's read of the whole file in
# one worker process, and its parts read one document each by 1 and by 2 worker processes,
# with the kernel's phases summed (on stderr). Prints Markdown.
# Usage: scripts/bench-split.sh [STEP...]   (default: trj6, as1_motor, plant-215, plant-1435)
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
source "$here/env.sh"
cd "$here/.."
cargo build --release --quiet -p cadmesh-cli -p cadmesh-workers --example split_read
shared="${CADMESH_SHARED_FIXTURES:-../shared/fixtures/step}"
if [ $# -eq 0 ]; then
  set -- "$shared/assemblies/trj6_pm4-ec-203.stp" "$shared/assemblies/as1_motor.step" \
    "$shared/large/plant-215.step.gz" "$shared/large/plant-1435.step.gz"
fi
"$CARGO_TARGET_DIR/release/examples/split_read" "$CARGO_TARGET_DIR/release/cadmesh" "$@"
