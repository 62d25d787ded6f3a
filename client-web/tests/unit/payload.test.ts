import { test } from "node:test";
import assert from "node:assert/strict";
import { decodePayload, payloadWords, type PayloadHeader } from "../../src/model/payload.js";

// One triangle with UVs: the layout of MeshHeader in cadmesh.proto, written word by word.
const header: PayloadHeader = {
  vertices: 3,
  triangles: 1,
  points: 0,
  hasUv: true,
  hasLightmap: false,
  uvResolution: 512,
  faceCount: 1,
};

function payload(indices = [0, 1, 2]): Uint8Array {
  const words: number[] = [];
  const f = new Float32Array(1);
  const u = new Uint32Array(f.buffer);
  const pushF = (x: number) => {
    f[0] = x;
    words.push(u[0]);
  };
  [0, 0, 0, 1, 0, 0, 0, 1, 0].forEach(pushF); // positions
  [0, 0, 1, 0, 0, 1, 0, 0, 1].forEach(pushF); // normals
  words.push(...indices); // corners
  words.push(7); // face of the triangle
  [0, 0, 0.5, 0, 0, 0.5].forEach(pushF); // uvs
  words.push(3); // chart of the triangle
  words.push(0, 1, 2); // vertex_points: each vertex its own welded point
  return new Uint8Array(new Uint32Array(words).buffer);
}

test("a payload splits into the arrays the header announces", () => {
  const bytes = payload();
  assert.equal(bytes.byteLength, payloadWords(header) * 4);
  const mesh = decodePayload(header, bytes);
  assert.deepEqual([...mesh.positions.slice(3, 6)], [1, 0, 0]);
  assert.deepEqual([...mesh.normals.slice(0, 3)], [0, 0, 1]);
  assert.deepEqual([...mesh.indices], [0, 1, 2]);
  assert.deepEqual([...mesh.faces], [7]);
  assert.deepEqual([...(mesh.uvs ?? [])], [0, 0, 0.5, 0, 0, 0.5]);
  assert.deepEqual([...(mesh.charts ?? [])], [3]);
  assert.equal(mesh.lightmapUvs, null);
  assert.equal(mesh.uvResolution, 512);
});

test("a payload whose size disagrees with its header is refused", () => {
  const bytes = payload().slice(0, 40);
  assert.throws(() => decodePayload(header, bytes), /40 bytes, expected/);
});

test("a corner past the last vertex is refused", () => {
  assert.throws(() => decodePayload(header, payload([0, 1, 3])), /index 3 with 3 vertices/);
});

test("a payload without UVs has no UV arrays", () => {
  const plain = { ...header, hasUv: false };
  const words = payloadWords(plain);
  assert.equal(words, 3 * 6 + 4 + 3);
  const mesh = decodePayload(plain, new Uint8Array(words * 4));
  assert.equal(mesh.uvs, null);
  assert.equal(mesh.charts, null);
});
