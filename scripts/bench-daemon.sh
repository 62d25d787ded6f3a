#!/usr/bin/env bash
# Benchmark (not a test) of the daemon: cold vs cached import, one-part re-tessellation, and
# latency under 8 concurrent clients, on the files named in the issue (or those given).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
source "$here/env.sh"
cd "$here/.."
cargo build --release --quiet -p cadmesh-cli -p cadmesh-server
shared="${CADMESH_SHARED_FIXTURES:-../shared/fixtures/step}"
if [ $# -eq 0 ]; then
  set -- "$shared/assemblies/trj6_pm4-ec-203.stp" "$shared/large/plant-215.step.gz"
fi
python3 "$here/bench/daemon_bench.py" "$CARGO_TARGET_DIR/release" "$@"
