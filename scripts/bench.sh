#!/usr/bin/env bash
# Benchmark (not a test): cadmesh cold and cached conversions against the OCP yardstick, on the
# files named in the issue (or the ones given as arguments). Prints a Markdown table.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
source "$here/env.sh"
cd "$here/.."
bash "$here/setup.sh"
# The OCCT release cadmesh builds (7.8.1); cadquery-ocp 8 also renamed the static methods the
# yardstick calls.
"$CADMESH_PYTHON" -c "import OCP" 2>/dev/null || "$CADMESH_VENV/bin/pip" install -q 'cadquery-ocp==7.8.1.1.post1'
cargo build --release --quiet -p cadmesh-cli
shared="${CADMESH_SHARED_FIXTURES:-../shared/fixtures/step}"
if [ $# -eq 0 ]; then
  set -- "$shared/assemblies/trj6_pm4-ec-203.stp" "$shared/parts/upper_leg_module_shell_base.STEP" "$shared/large/plant-215.step.gz"
fi
"$CADMESH_PYTHON" "$here/bench/bench.py" "$CARGO_TARGET_DIR/release/cadmesh" "$@"
