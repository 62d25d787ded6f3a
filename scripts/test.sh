#!/usr/bin/env bash
# The test command (README, .ci/run): installs what it needs, checks formatting and lints, builds
# the workspace (OCCT once per machine, into $CARGO_TARGET_DIR/OCCT) and runs every test.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
source "$here/env.sh"
cd "$here/.."

bash "$here/setup.sh"
source "$here/env.sh"  # again: setup may have installed Node 20 for the editor
echo "== cargo fmt --check" >&2
cargo fmt --all -- --check
# The editor's page first: cadmeshd embeds client-web/dist, so clippy and the build need it.
bash "$here/web.sh" --check
echo "== client-blender: ruff format --check, ruff check" >&2
"$CADMESH_VENV/bin/ruff" format --check --quiet client-blender
"$CADMESH_VENV/bin/ruff" check --quiet client-blender
if [ ! -f "$CARGO_TARGET_DIR/OCCT/lib/libTKernel.a" ]; then
  echo "== first build on this machine: OCCT 7.8.1 compiles once (about 30 minutes on 2 cores)" >&2
fi
echo "== cargo clippy -D warnings" >&2
cargo clippy --workspace --all-targets --quiet -- -D warnings
echo "== cargo build" >&2
cargo build --workspace --bins --quiet
echo "== cargo test" >&2
log="$(mktemp)"
trap 'rm -f "$log"' EXIT
cargo test --workspace 2>&1 | tee "$log"
# The browser editor as a person uses it: the real daemon just built, Chromium, the CLI.
echo "== client-web: end-to-end (Chromium, cadmeshd, cadmesh)" >&2
web_log="$(mktemp)"
trap 'rm -f "$log" "$web_log"' EXIT
(cd client-web && node --test --test-concurrency=1 --test-reporter=tap tests/e2e/) 2>&1 | tee "$web_log"
# One closing line over all test binaries (cargo prints one per binary, the last often a doc-test
# run with nothing in it).
awk '/^test result:/ { for (i = 1; i <= NF; i++) { if ($(i+1) ~ /^passed/) p += $i; if ($(i+1) ~ /^failed/) f += $i } }
     /^SKIPPED / { s += 1 }
     END { printf "rust tests: %d passed, %d failed, %d skipped\n", p - s, f, s }' "$log"
awk '/^# pass / { p = $3 } /^# fail / { f = $3 } /^# skipped / { s = $3 }
     END { printf "editor end-to-end: %d passed, %d failed, %d skipped\n", p, f, s }' "$web_log"
echo "screenshots of the editor: $CARGO_TARGET_DIR/web-screenshots" >&2
