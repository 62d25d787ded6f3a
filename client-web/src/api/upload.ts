// Resumable upload (BeginUpload, PutChunk, FinishUpload): the file goes up in 1 MiB chunks,
// hashed (SHA-256) as it is read, and an interrupted upload resumes where the daemon is.

import { sha256 } from "@noble/hashes/sha2.js";
import type { Api } from "./client.js";
import type { ImportResult, Progress } from "../gen/cadmesh/v1/cadmesh_pb.js";

const CHUNK = 1 << 20;

export interface UploadProgress {
  phase: "upload" | "import";
  fraction: number;
  detail: string;
  /** While a large file is read part by part: the scene whose parts so far can be shown. */
  importing?: string;
}

/** An import's progress event as an UploadProgress. */
function importProgress(p: Progress): UploadProgress {
  return {
    phase: "import",
    fraction: p.fraction,
    detail: p.sceneId ? `${p.done} of ${p.total} parts read` : p.phase,
    importing: p.sceneId || undefined,
  };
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
      onProgress(importProgress(e.body.value));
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
      onProgress(importProgress(e.body.value));
    } else if (e.body.case === "result") {
      return e.body.value;
    }
  }
  throw new Error("the daemon ended the import without a result");
}
