#!/usr/bin/env bash
# Load benchmark (not a test): CLIENTS clients for SECONDS seconds on one cadmeshd (2 workers,
# loopback), mixing cached imports, one-part and same-type re-tessellations, stats and FBX
# exports of two shared scenes. Prints latency per call kind, errors and memory.
# Usage: scripts/bench-load.sh [CLIENTS [SECONDS [STEP...]]]   (default 16, 60, trj6 + as1_motor)
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
source "$here/env.sh"
cd "$here/.."
cargo build --release --quiet -p cadmesh-cli -p cadmesh-server
clients="${1:-16}"
seconds="${2:-60}"
shift $(( $# > 2 ? 2 : $# ))
shared="${CADMESH_SHARED_FIXTURES:-../shared/fixtures/step}"
if [ $# -eq 0 ]; then
  set -- "$shared/assemblies/trj6_pm4-ec-203.stp" "$shared/assemblies/as1_motor.step"
fi
python3 "$here/bench/load_bench.py" "${CADMESH_BENCH_BIN:-$CARGO_TARGET_DIR/release}" "$clients" "$seconds" "$@"
