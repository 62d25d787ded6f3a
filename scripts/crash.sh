#!/usr/bin/env bash
# The long kill -9 campaign (not part of the test command): a daemon importing, re-tessellating,
# exporting, evicting and deleting from three clients is killed with SIGKILL at random moments,
# ROUNDS times, and restarted on the same cache; after each restart every listed scene must
# export. Prints the figures.      bash scripts/crash.sh [ROUNDS] [SEED]   (default 50 and 1)
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
source "$here/prepare.sh"
cargo build --quiet -p cadmesh-cli -p cadmesh-server
CADMESH_CRASH_ROUNDS="${1:-50}" CADMESH_CRASH_SEED="${2:-1}" \
  cargo test --quiet -p cadmesh-tests --test crash -- --ignored --nocapture crash_campaign 2>&1 |
  grep -E "kill -9 campaign|panicked|FAILED|error" || true
