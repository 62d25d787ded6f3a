#!/usr/bin/env bash
# Editor benchmark (not a test): a release cadmeshd with a warm cache and the page in Chromium
# (software WebGL on this machine). Prints load-to-drawn time, draw calls, bytes against the
# .glb, one-part update latency and orbit frame times per file.
# Usage: scripts/bench-web.sh [STEP...]   (default plant-215 and plant-1435 from ../shared)
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
source "$here/prepare.sh"
cargo build --release --quiet -p cadmesh-cli -p cadmesh-server
shared="${CADMESH_SHARED_FIXTURES:-$(cd .. && pwd)/shared/fixtures/step}"
if [ $# -eq 0 ]; then
  set -- "$shared/large/plant-215.step.gz" "$shared/large/plant-1435.step.gz"
fi
files=()
for f in "$@"; do files+=("$(realpath "$f")"); done
cd client-web
CADMESH_PROFILE=release node bench/editor-bench.mjs "${files[@]}"
