// Resumable upload (BeginUpload, PutChunk, FinishUpload): the file goes up in 1 MiB chunks,
// hashed (SHA-256) as it is read, and an interrupted upload resumes where the daemon is.

import { sha256 } from "@noble/hashes/sha2.js";
import type { Api } from "./client.js";
import type { ImportResult } from "../gen/cadmesh/v1/cadmesh_pb.js";

const CHUNK = 1 << 20;

export interface UploadProgress {
  phase: "upload" | "import";
  fraction: number;
  detail: string;
}

function resumeKey(file: File): string {
  return `cadmesh.upload.${file.name}.${file.size}.${file.lastModified}`;
}

/** Whether an earlier upload of `file` stopped part-way (opening it again resumes it). */
export function hasPendingUpload(file: File): boolean {
  return localStorage.getItem(resumeKey(file)) !== null;
}

function hex(bytes: Uint8Array): string {
  return Array.from(bytes, (b) => b.toString(16).padStart(2, "0")).join("");
}

/** Uploads and imports `file`; `onProgress` as it goes. Throws the daemon's refusal. */
export async function uploadFile(
  api: Api,
  file: File,
  onProgress: (p: UploadProgress) => void,
  signal?: AbortSignal,
): Promise<ImportResult> {
  const key = resumeKey(file);
  const state = await api.beginUpload(
    {
      fileName: file.name,
      size: BigInt(file.size),
      codepage: "",
      resumeId: localStorage.getItem(key) ?? "",
    },
    { signal },
  );
  localStorage.setItem(key, state.uploadId);
  const hasher = sha256.create();
  let received = Number(state.received);
  // The part the daemon already has is hashed here too, without sending it again.
  for (let at = 0; at < received; at += CHUNK) {
    const part = new Uint8Array(await file.slice(at, Math.min(received, at + CHUNK)).arrayBuffer());
    hasher.update(part);
  }
  while (received < file.size) {
    const part = new Uint8Array(await file.slice(received, received + CHUNK).arrayBuffer());
    const s = await api.putChunk(
      { uploadId: state.uploadId, offset: BigInt(received), data: part },
      { signal },
    );
    hasher.update(part);
    received = Number(s.received);
    onProgress({
      phase: "upload",
      fraction: received / file.size,
      detail: `${(received / 1e6).toFixed(1)} of ${(file.size / 1e6).toFixed(1)} MB`,
    });
  }
  const digest = hex(hasher.digest());
  for await (const e of api.finishUpload(
    { uploadId: state.uploadId, sha256: digest },
    { signal },
  )) {
    if (e.body.case === "progress") {
      const p = e.body.value;
      onProgress({ phase: "import", fraction: p.fraction, detail: p.phase });
    } else if (e.body.case === "result") {
      localStorage.removeItem(key);
      return e.body.value;
    }
  }
  throw new Error("the daemon ended the import without a result");
}

/** Imports a file the daemon can read, by path. */
export async function importPath(
  api: Api,
  path: string,
  onProgress: (p: UploadProgress) => void,
  signal?: AbortSignal,
): Promise<ImportResult> {
  for await (const e of api.importPath({ path, codepage: "" }, { signal })) {
    if (e.body.case === "progress") {
      onProgress({ phase: "import", fraction: e.body.value.fraction, detail: e.body.value.phase });
    } else if (e.body.case === "result") {
      return e.body.value;
    }
  }
  throw new Error("the daemon ended the import without a result");
}
