// One part's mesh from FetchMesh: the header, then the chunks, decoded into typed arrays.

import type { Api } from "./client.js";
import { decodePayload, type MeshData } from "../model/payload.js";

export async function fetchMesh(
  api: Api,
  sceneId: string,
  partId: string,
  signal?: AbortSignal,
): Promise<MeshData> {
  let header = null;
  const chunks: Uint8Array[] = [];
  let length = 0;
  for await (const c of api.fetchMesh({ sceneId, partId }, { signal })) {
    if (c.body.case === "header") header = c.body.value;
    else if (c.body.case === "data") {
      chunks.push(c.body.value);
      length += c.body.value.byteLength;
    }
  }
  if (!header) throw new Error(`the daemon sent no mesh for part ${partId}`);
  const bytes = new Uint8Array(length);
  let at = 0;
  for (const c of chunks) {
    bytes.set(c, at);
    at += c.byteLength;
  }
  return decodePayload(
    {
      vertices: header.vertices,
      triangles: header.triangles,
      points: header.points,
      hasUv: header.hasUv,
      hasLightmap: header.hasLightmap,
      uvResolution: header.uvResolution,
      faceCount: header.faceCount,
    },
    bytes,
  );
}
