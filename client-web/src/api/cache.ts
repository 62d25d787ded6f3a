// Meshes kept by the browser (IndexedDB) under part id and revision: a part whose revision
// has not changed is drawn from here, not fetched again. Losing the cache loses nothing.

import { decodePayload, type MeshData, type PayloadHeader } from "../model/payload.js";

const DB = "cadmesh";
const STORE = "meshes";

let opened: Promise<IDBDatabase | null> | null = null;

function open(): Promise<IDBDatabase | null> {
  if (!opened) {
    opened = new Promise((resolve) => {
      if (typeof indexedDB === "undefined") return resolve(null);
      const req = indexedDB.open(DB, 1);
      req.onupgradeneeded = () => req.result.createObjectStore(STORE);
      req.onsuccess = () => resolve(req.result);
      req.onerror = () => resolve(null);
    });
  }
  return opened;
}

export async function cachedMesh(key: string): Promise<MeshData | null> {
  const db = await open();
  if (!db) return null;
  return new Promise((resolve) => {
    const req = db.transaction(STORE).objectStore(STORE).get(key);
    req.onsuccess = () => {
      const v = req.result as { header: PayloadHeader; buffer: ArrayBuffer } | undefined;
      try {
        resolve(v ? decodePayload(v.header, new Uint8Array(v.buffer)) : null);
      } catch {
        resolve(null);
      }
    };
    req.onerror = () => resolve(null);
  });
}

export async function keepMesh(key: string, mesh: MeshData): Promise<void> {
  const db = await open();
  if (!db) return;
  await new Promise<void>((resolve) => {
    const tx = db.transaction(STORE, "readwrite");
    tx.objectStore(STORE).put({ header: mesh.header, buffer: mesh.buffer }, key);
    tx.oncomplete = () => resolve();
    tx.onerror = () => resolve();
    tx.onabort = () => resolve();
  });
}
