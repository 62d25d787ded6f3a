#!/usr/bin/env bash
# Mesh quality benchmark (not a test): `cadmesh check` on every STEP file of ../shared (parts,
# assemblies, large; not defects/), its IGES and BREP files, and the generated fixtures, at the default tolerance. Prints
# per file the faces within the chord tolerance, the worst chord error as a ratio of the
# tolerance, holes, triangles and the seconds the check took (meshing and measuring), then the
# totals. Needs ../shared/fixtures (or CADMESH_SHARED_FIXTURES) for the real files.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
source "$here/prepare.sh"
cargo build --release --quiet -p cadmesh-cli
shared="${CADMESH_SHARED_FIXTURES:-$(cd .. && pwd)/shared/fixtures/step}"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
files=(fixtures/*.step)
for dir in parts assemblies large ../iges ../brep; do
  [ -d "$shared/$dir" ] && files+=("$shared/$dir"/*)
done
python3 "$here/bench/check_bench.py" "$CARGO_TARGET_DIR/release/cadmesh" "$work" "$@" -- "${files[@]}"
