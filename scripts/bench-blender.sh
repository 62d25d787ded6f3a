#!/usr/bin/env bash
# Blender add-on benchmark (not a test): plant-215 (or the STEP given) imported into headless
# Blender through the add-on with the daemon's cache warm, against Blender's own glTF and FBX
# importers on the files `cadmesh convert` writes for it; the Blender process's memory; and one
# shared part meshed to over a million triangles, loaded through the add-on.
# Usage: scripts/bench-blender.sh [STEP]
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
source "$here/prepare.sh"
cargo build --release --quiet -p cadmesh-cli -p cadmesh-server
step="$(realpath "${1:-../shared/fixtures/step/large/plant-215.step.gz}")"
zip="$(bash "$here/blender-addon.sh" | tail -1)"
work="$(mktemp -d)"
trap 'kill "$daemon" 2>/dev/null; rm -rf "$work"' EXIT
bin="$CARGO_TARGET_DIR/release"
"$bin/cadmeshd" --listen 127.0.0.1:0 --data-dir "$work/data" --allow-dir / >"$work/out" 2>"$work/log" &
daemon=$!
until grep -q listening "$work/out"; do sleep 0.1; done
url="http://$(sed -n 's/cadmeshd listening on //p' "$work/out")"
# Warm: the daemon imports and meshes every part; the CLI writes the .glb and .fbx from it.
"$bin/cadmesh" --server "$url" --quiet convert "$step" -o "$work/scene.glb"
"$bin/cadmesh" --server "$url" --quiet convert "$step" -o "$work/scene.fbx"
blender -b --factory-startup -P client-blender/bench/in_blender_bench.py -- \
  "$zip" "$url" "$step" "$work/scene.glb" "$work/scene.fbx" "$(realpath ../shared/fixtures/step/parts/upper_leg_module_shell_base.STEP)" 2>&1 |
  grep '^BENCH' | sed 's/^BENCH //'
