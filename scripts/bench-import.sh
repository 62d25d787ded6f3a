#!/usr/bin/env bash
# Benchmark (not a test) of import by parts (issue 15): the two large plants of ../shared
# against the OCP yardstick, read whole and by parts, with 1 and 2 workers; and a generated
# plant of about GEN_MB MB (default 1000; 0 to skip), written first with OCCT's STEP writer
# (daemon/occt/examples/generate_large.rs) into a temporary directory and deleted after.
# Prints a Markdown table.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
source "$here/env.sh"
cd "$here/.."
bash "$here/setup.sh"
"$CADMESH_PYTHON" -c "import OCP" 2>/dev/null || "$CADMESH_VENV/bin/pip" install -q 'cadquery-ocp==7.8.1.1.post1'
cargo build --release --quiet -p cadmesh-cli
cargo build --release --quiet -p cadmesh-occt --example generate_large
shared="${CADMESH_SHARED_FIXTURES:-../shared/fixtures/step}"
gen_mb="${GEN_MB:-1000}"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
generated=()
if [ "$gen_mb" -gt 0 ]; then
  # About 0.83 MB of STEP per part of 16 bodies.
  parts=$(( gen_mb * 100 / 83 ))
  "$CARGO_TARGET_DIR/release/examples/generate_large" "$work/plant-generated.step" "$parts" >&2
  generated=(--no-yardstick "$work/plant-generated.step")
fi
"$CADMESH_PYTHON" "$here/bench/import_bench.py" "$CARGO_TARGET_DIR/release/cadmesh" \
  "$shared/large/plant-215.step.gz" "$shared/large/plant-1435.step.gz" "${generated[@]}"
