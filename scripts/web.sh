#!/usr/bin/env bash
# Builds the browser editor into client-web/dist, which cadmeshd embeds (its build stops with
# a pointer here when dist is missing or older than the page's sources). Installs the npm
# packages from the lock file when they are missing or stale, and generates the TypeScript API
# from proto/ first. With --check, also type-checks, lints, checks formatting and runs the
# page's unit tests (the test command does this).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
source "$here/env.sh"
cd "$here/../client-web"

if [ ! -f node_modules/.package-lock.json ] || [ package-lock.json -nt node_modules/.package-lock.json ]; then
  echo "web: installing the editor's npm packages (npm ci)" >&2
  npm ci --silent --no-audit --no-fund >/dev/null
fi
# Only rebuild what changed: a rewritten dist/ makes cargo re-embed and relink cadmeshd.
stale() {
  [ ! -f dist/.stamp ] || [ ! -f src/gen/cadmesh/v1/cadmesh_pb.ts ] ||
    [ -n "$(find src index.html style.css icon.svg build.mjs package.json package-lock.json ../proto/cadmesh/v1/cadmesh.proto \
      -newer dist/.stamp -not -path 'src/gen/*' -print -quit)" ]
}
built=no
if stale; then
  npm run --silent generate
  built=yes
fi
if [ "${1:-}" = "--check" ]; then
  echo "== client-web: tsc, eslint, prettier --check" >&2
  npm run --silent check
  echo "== client-web: unit tests" >&2
  npm run --silent test
fi
if [ $built = yes ]; then
  npm run --silent build
fi
