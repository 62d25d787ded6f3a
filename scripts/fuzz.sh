#!/usr/bin/env bash
# The long mutation campaign (not part of the test command): thousands of hostile variants of
# the generated fixtures and the real files of ../shared (parts/ and assemblies/ under 4 MB),
# uploaded to a real daemon with two workers; prints the counts by outcome. Any case that
# takes the daemon down, hangs past its budget or fails without naming the file stops it.
#   bash scripts/fuzz.sh [SEED] [PER_KIND]     (default 1 and 20: about 3,000 cases)
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
source "$here/prepare.sh"
cargo build --release --quiet -p cadmesh-cli -p cadmesh-server
CADMESH_BIN="$CARGO_TARGET_DIR/release/cadmesh" CADMESH_FUZZ_SEED="${1:-1}" CADMESH_FUZZ_PER_KIND="${2:-20}" \
  cargo test --release --quiet -p cadmesh-tests --test hostile -- --ignored --nocapture fuzz_campaign 2>&1 |
  grep -E -A1 "mutation campaign|replayed|panicked|FAILED|error" || true
