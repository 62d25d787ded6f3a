#!/usr/bin/env bash
# Benchmark (not a test) of what UVs cost: cold conversions with and without UVs side by side
# (best of 3), the UV step's profile, whole-scene re-tessellation from the daemon's cache vs
# the cold import, then the xatlas comparison of scripts/uv-compare.sh. Prints Markdown.
# Usage: scripts/bench-uv.sh [STEP...]   (default: plant-215 and plant-1435 from ../shared)
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
source "$here/env.sh"
cd "$here/.."
cargo build --release --quiet -p cadmesh-cli -p cadmesh-server
shared="${CADMESH_SHARED_FIXTURES:-../shared/fixtures/step}"
if [ $# -eq 0 ]; then
  set -- "$shared/large/plant-215.step.gz" "$shared/large/plant-1435.step.gz"
fi
python3 "$here/bench/uv_bench.py" "$CARGO_TARGET_DIR/release" "${CADMESH_BENCH_REPEAT:-3}" "$@"
echo
bash "$here/uv-compare.sh"
