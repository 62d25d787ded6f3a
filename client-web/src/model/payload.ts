// The FetchMesh payload (layout documented on MeshHeader in cadmesh.proto) as typed arrays the
// GPU takes directly: no per-vertex work in the page.

/** What the payload's header says. */
export interface PayloadHeader {
  vertices: number;
  triangles: number;
  points: number;
  hasUv: boolean;
  hasLightmap: boolean;
  uvResolution: number;
  faceCount: number;
}

/** One part's mesh: per vertex positions, normals, UVs; per triangle corners, face, chart. */
export interface MeshData {
  positions: Float32Array;
  normals: Float32Array;
  indices: Uint32Array;
  /** B-rep face of each triangle. */
  faces: Uint32Array;
  uvs: Float32Array | null;
  /** UV chart of each triangle (GetCharts ids). */
  charts: Uint32Array | null;
  lightmapUvs: Float32Array | null;
  uvResolution: number;
  faceCount: number;
  /** Bytes the payload took, for the page's statistics. */
  bytes: number;
  /** The header and the one buffer every array views: what the browser cache keeps. */
  header: PayloadHeader;
  buffer: ArrayBuffer;
}

/** Words (of 4 bytes) the payload has for `h`. */
export function payloadWords(h: PayloadHeader): number {
  const v = h.vertices;
  const t = h.triangles;
  return v * 6 + t * 4 + (h.hasUv ? v * 2 + t : 0) + (h.hasLightmap ? v * 2 : 0) + v + h.points * 3;
}

/** Splits `bytes` into the payload's arrays; throws when the size does not match the header. */
export function decodePayload(h: PayloadHeader, bytes: Uint8Array): MeshData {
  const words = payloadWords(h);
  if (bytes.byteLength !== words * 4) {
    throw new Error(`mesh payload of ${bytes.byteLength} bytes, expected ${words * 4}`);
  }
  // One aligned copy, then views into it (the chunks arrive as separate buffers).
  const buffer = new ArrayBuffer(bytes.byteLength);
  new Uint8Array(buffer).set(bytes);
  let at = 0;
  const f32 = (n: number) => {
    const a = new Float32Array(buffer, at * 4, n);
    at += n;
    return a;
  };
  const u32 = (n: number) => {
    const a = new Uint32Array(buffer, at * 4, n);
    at += n;
    return a;
  };
  const v = h.vertices;
  const t = h.triangles;
  const positions = f32(v * 3);
  const normals = f32(v * 3);
  const indices = u32(t * 3);
  const faces = u32(t);
  const uvs = h.hasUv ? f32(v * 2) : null;
  const charts = h.hasUv ? u32(t) : null;
  const lightmapUvs = h.hasLightmap ? f32(v * 2) : null;
  for (const i of indices) {
    if (i >= v) throw new Error(`mesh payload: index ${i} with ${v} vertices`);
  }
  return {
    positions,
    normals,
    indices,
    faces,
    uvs,
    charts,
    lightmapUvs,
    uvResolution: h.uvResolution,
    faceCount: h.faceCount,
    bytes: bytes.byteLength,
    header: h,
    buffer,
  };
}
