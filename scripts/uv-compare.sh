#!/usr/bin/env bash
# Comparison (not a test) of cadmesh's UVs with xatlas (PyPI) on the same meshes, same atlas
# resolution and padding, measured by one independent ruler. Prints Markdown tables.
# Usage: scripts/uv-compare.sh [STEP...]   (default: real parts from ../shared/fixtures/step)
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
source "$here/env.sh"
cd "$here/.."
bash "$here/setup.sh"
"$CADMESH_VENV/bin/pip" install -q xatlas
cargo build --release --quiet -p cadmesh-cli
shared="${CADMESH_SHARED_FIXTURES:-../shared/fixtures/step}"
if [ $# -eq 0 ]; then
  set -- "$shared/parts/screw.step" "$shared/parts/rounded-cube.step" \
    "$shared/parts/bug27453_nx9_piattello.stp" "$shared/parts/bug33398_sw2012_valve.step" \
    "$shared/assemblies/as1-oc-214.stp" "$shared/assemblies/trj6_pm4-ec-203.stp" \
    "$shared/assemblies/FS_Hotend_Mount_Bambu_X1C.step"
fi
"$CADMESH_VENV/bin/python" "$here/bench/uv_compare.py" "$CARGO_TARGET_DIR/release/cadmesh" \
  "${CADMESH_UV_RESOLUTION:-1024}" "${CADMESH_UV_PADDING:-4}" "$@"
