#!/usr/bin/env bash
# The long load campaign (not part of the test command): CLIENTS clients for SECONDS seconds on
# one cadmeshd (2 workers, loopback) through the gRPC API, mixing cached and new imports,
# one-part re-tessellations, mesh fetches, exports, chart edits and deletes on shared scenes.
# Prints per call kind the count, expected refusals, unexpected errors, p50 and p95, and the
# daemon's and workers' memory.   bash scripts/soak.sh [CLIENTS] [SECONDS]   (default 32, 300)
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
source "$here/prepare.sh"
cargo build --quiet -p cadmesh-cli -p cadmesh-server
CADMESH_SOAK_CLIENTS="${1:-32}" CADMESH_SOAK_SECONDS="${2:-300}" \
  cargo test --quiet -p cadmesh-tests --test soak -- --ignored --nocapture soak_campaign 2>&1 |
  grep -E "^\||soak:|memory|panicked|FAILED|error" || true
