#!/usr/bin/env bash
# Levels-of-detail benchmark (not a test). For each file (default: plant-215 from ../shared),
# cold caches each time: `convert` with one level and with `--lods 3` side by side, what the
# levels cost against LOD0's meshing, triangles per level, each level's measured chord error
# against the B-rep (`cadmesh check` at the level's parameters: the level meshes are those
# meshes), how far the levels' UVs are from LOD0's at the nodes they share, in texels; then
# levels given as triangle counts and merged levels' dropped parts.
# Usage: scripts/bench-lods.sh [STEP...]
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
source "$here/prepare.sh"
cargo build --release --quiet -p cadmesh-cli
shared="${CADMESH_SHARED_FIXTURES:-$(cd .. && pwd)/shared/fixtures/step}"
if [ $# -eq 0 ]; then
  set -- "$shared/large/plant-215.step.gz"
fi
"$CADMESH_VENV/bin/python" "$here/bench/lod_bench.py" "$CARGO_TARGET_DIR/release/cadmesh" "$@"
