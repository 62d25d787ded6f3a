#!/usr/bin/env bash
# Farm benchmark (not a test): jobs per minute with one and two nodes, submit to first output,
# the queue's overhead per job. Needs ../shared/fixtures (or CADMESH_SHARED_FIXTURES).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
source "$here/prepare.sh"
cargo build --release --quiet -p cadmesh-cli -p cadmesh-server
shared="${CADMESH_SHARED_FIXTURES:-$(cd .. && pwd)/shared/fixtures/step}"
PATH="$PATH:/usr/sbin" python3 "$here/bench/farm_bench.py" "$CARGO_TARGET_DIR/release" \
  "$shared/assemblies" fixtures/bracket_assembly.step "$shared/large/plant-215.step.gz"
