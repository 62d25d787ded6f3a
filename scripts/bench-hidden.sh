#!/usr/bin/env bash
# Hidden-geometry removal benchmark (not a test). For each file (default: plant-215 and
# plant-1435 from ../shared), cold caches each time: `convert` without removal and with
# `--remove-hidden parts` and `faces`; the occurrences, faces and triangles removed, the time
# the step takes against the whole cold conversion, and trimesh's depth images from 26
# directions compared (rays whose first hit moved: must be 0).
# Usage: scripts/bench-hidden.sh [STEP...]
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
source "$here/prepare.sh"
cargo build --release --quiet -p cadmesh-cli
shared="${CADMESH_SHARED_FIXTURES:-$(cd .. && pwd)/shared/fixtures/step}"
if [ $# -eq 0 ]; then
  set -- "$shared/large/plant-215.step.gz" "$shared/large/plant-1435.step.gz"
fi
"$CADMESH_VENV/bin/python" "$here/bench/hidden_bench.py" "$CARGO_TARGET_DIR/release/cadmesh" "$@"
