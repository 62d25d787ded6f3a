# TypeScript messages and service descriptors for cadmesh.v1, generated from the .proto (never
# hand-written): `npm run generate`, run by scripts/web.sh.
version: v2
plugins:
  - local: node_modules/.bin/protoc-gen-es
    out: src/gen
    opt: target=ts
