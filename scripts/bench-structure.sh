#!/usr/bin/env bash
# Game-ready output benchmark (not a test). For each file (default: plant-215 and plant-1435
# from ../shared), cold caches each time: draw calls, nodes, meshes and triangles the written
# .glb holds plain, with `--remove-hidden parts`, with `--merge by-material` (whole scene and
# per top-level group) and with both, the time each adds; and triangle budgets against the
# triangles the file really draws (the issue's target: within 5 %).
# Usage: scripts/bench-structure.sh [STEP...]
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
source "$here/prepare.sh"
cargo build --release --quiet -p cadmesh-cli
shared="${CADMESH_SHARED_FIXTURES:-$(cd .. && pwd)/shared/fixtures/step}"
if [ $# -eq 0 ]; then
  set -- "$shared/large/plant-215.step.gz" "$shared/large/plant-1435.step.gz"
fi
"$CADMESH_VENV/bin/python" "$here/bench/structure_bench.py" "$CARGO_TARGET_DIR/release/cadmesh" "$@"
