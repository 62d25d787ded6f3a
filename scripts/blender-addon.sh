#!/usr/bin/env bash
# Builds the Blender add-on zip: the cadmesh_blender package plus its gRPC stubs, generated
# from proto/cadmesh/v1/cadmesh.proto by Debian's grpcio-tools (python3-grpc-tools). grpcio
# itself is not in the zip: Blender from Debian uses the system Python, which has
# python3-grpcio. Prints the zip's path as its last line.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
source "$here/env.sh"
cd "$here/.."
# A staging directory of its own and a rename at the end: two builds at once (parallel tests)
# never see each other's half-written files.
mkdir -p "$CARGO_TARGET_DIR"
stage="$(mktemp -d "$CARGO_TARGET_DIR/blender-addon.XXXXXX")"
trap 'rm -rf "$stage"' EXIT
cp -r client-blender/cadmesh_blender "$stage/"
find "$stage" -name __pycache__ -prune -exec rm -rf {} +
mkdir -p "$stage/cadmesh_blender/gen"
/usr/bin/python3 -m grpc_tools.protoc -Iproto \
  --python_out="$stage/cadmesh_blender/gen" --grpc_python_out="$stage/cadmesh_blender/gen" \
  proto/cadmesh/v1/cadmesh.proto
zip="$CARGO_TARGET_DIR/cadmesh-blender.zip"
(cd "$stage" && /usr/bin/python3 -c 'import sys, zipfile, pathlib
with zipfile.ZipFile(sys.argv[1], "w", zipfile.ZIP_DEFLATED) as z:
    for p in sorted(pathlib.Path("cadmesh_blender").rglob("*")):
        if p.is_file():
            z.write(p)' "$stage/cadmesh-blender.zip")
mv -f "$stage/cadmesh-blender.zip" "$zip"
echo "$zip"
