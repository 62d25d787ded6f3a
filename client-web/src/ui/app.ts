// The editor: the page's controller. It calls the daemon through the API layer only (every
// action is a documented RPC), keeps the view (viewer/) and the panels in step, and holds no
// geometry logic: meshes, charts and statistics all come from cadmeshd.

import * as THREE from "three";
import { create } from "@bufbuild/protobuf";
import {
  type Api,
  clientId,
  Code,
  connect,
  describe,
  isCode,
  setToken,
  token,
} from "../api/client.js";
import { cachedMesh, keepMesh } from "../api/cache.js";
import type { MeshData } from "../model/payload.js";
import { fetchMesh } from "../api/mesh.js";
import { hasPendingUpload, importPath, uploadFile } from "../api/upload.js";
import {
  Format,
  SelectorSchema,
  TessellationParamsSchema,
  UvOptionsSchema,
  type Charts,
  type UvOptions,
  type Part,
  type Scene,
  type TessellationParams,
} from "../gen/cadmesh/v1/cadmesh_pb.js";
import { Selection } from "../model/selection.js";
import { UndoStack } from "../model/undo.js";
import { Assembly, type Display, type Surface } from "../viewer/assembly.js";
import { AtlasView } from "../viewer/atlas.js";
import { Viewer } from "../viewer/viewer.js";
import { banner, byId, el, formatBytes, kv, ProgressBox, toast } from "./dom.js";
import { ExportChoices } from "./exportchoices.js";
import { TreePanel } from "./treepanel.js";

/** Meshes fetched at once while a scene opens. */
const PARALLEL_FETCHES = 4;

/** What tests and the benchmark read off the page. */
export interface Metrics {
  loadStarted: number;
  sceneShown: number;
  allDrawn: number;
  meshBytes: number;
  fetched: number;
  fromBrowserCache: number;
  lastUpdate: { asked: number; drawn: number } | null;
  events: string[];
}

export class Editor {
  private api: Api = connect();
  private readonly viewer: Viewer;
  private readonly tree: TreePanel;
  private readonly atlas: AtlasView;
  private readonly selection = new Selection();
  private readonly undoStack = new UndoStack();
  private readonly progress = new ProgressBox();
  private scene: Scene | null = null;
  private readonly exportChoices = new ExportChoices();
  private assembly: Assembly | null = null;
  private charts: Charts | null = null;
  private painting = false;
  private paintSet = new Set<number>();
  private watchAbort: AbortController | null = null;
  private online = true;
  /** The scene whose opening finished (meshes drawn, view framed, part selected). */
  private opened: string | null = null;
  /** The scene being shown while its import is under way ([`showImporting`]). */
  private importing: {
    sceneId: string;
    busy: boolean;
    again: boolean;
    /** Where the view was put to frame the parts so far; null before the first. */
    framed: THREE.Vector3 | null;
    /** Whether the user moved the view since: it is then left where it is. */
    moved: boolean;
    /** The meshes drawn so far. */
    meshes: Map<string, MeshData>;
  } | null = null;
  readonly metrics: Metrics = {
    loadStarted: performance.now(),
    sceneShown: 0,
    allDrawn: 0,
    meshBytes: 0,
    fetched: 0,
    fromBrowserCache: 0,
    lastUpdate: null,
    events: [],
  };

  constructor() {
    this.viewer = new Viewer(byId<HTMLCanvasElement>("canvas"));
    this.tree = new TreePanel(byId("tree"));
    this.atlas = new AtlasView(byId<HTMLCanvasElement>("atlas"));
    this.tree.onSelect = (nodes, node, add) => {
      this.selection.select(nodes, add);
      this.tree.mark(this.selectedTreeNodes(node), this.selection.hidden);
    };
    this.selection.onChange(() => this.selectionChanged());
    this.atlas.onPick = (chart, add) => this.atlasPicked(chart, add);
    this.wireView();
    this.wireBar();
    this.wireTessellation();
    this.wireUv();
    this.wireOpen();
    this.wireHotkeys();
  }

  /** Opens what the address asks for (?scene=ID&part=ID), and watches the connection. */
  async start(): Promise<void> {
    await this.authorize();
    this.watchConnection();
    const url = new URL(location.href);
    const scene = url.searchParams.get("scene");
    if (scene) await this.openScene(scene, url.searchParams.get("part"));
    else this.setEmpty(true);
  }

  // ---- talking to the daemon -------------------------------------------------------------

  /** Runs `call`; a missing token asks for one and tries again, other failures are shown. */
  private async guarded<T>(what: string, call: () => Promise<T>): Promise<T | undefined> {
    for (let attempt = 0; attempt < 3; attempt++) {
      try {
        return await call();
      } catch (e) {
        if (isCode(e, Code.Unauthenticated) && (await this.askToken())) continue;
        if (isCode(e, Code.Canceled)) return undefined;
        if (isCode(e, Code.Unavailable)) this.connectionLost();
        toast(`${what}: ${describe(e)}`, true);
        this.metrics.events.push(`error: ${what}: ${describe(e)}`);
        return undefined;
      }
    }
    return undefined;
  }

  /** Asks for the token until the daemon takes it, when it wants one. */
  private async authorize(): Promise<void> {
    let refused = false;
    for (;;) {
      try {
        await this.api.getServerStatus({});
        return;
      } catch (e) {
        if (!isCode(e, Code.Unauthenticated)) return; // down: the connection watch says so
        if (!(await this.askToken(refused))) return;
        refused = true;
      }
    }
  }

  private askToken(refused = token() !== null): Promise<boolean> {
    const dialog = byId<HTMLDialogElement>("token-dialog");
    const input = byId<HTMLInputElement>("token");
    byId("token-refused").hidden = !refused;
    input.value = "";
    dialog.showModal();
    return new Promise((resolve) => {
      dialog.onclose = () => {
        const ok = dialog.returnValue === "ok" && input.value.trim() !== "";
        if (ok) {
          setToken(input.value.trim());
          this.api = connect();
        }
        resolve(ok);
      };
    });
  }

  /** Polls the daemon; when it comes back after being away, the open scene is refreshed. */
  private watchConnection(): void {
    const dot = byId("connection");
    const poll = async () => {
      try {
        await this.api.getServerStatus({});
        dot.className = "dot ok";
        if (!this.online) {
          this.online = true;
          banner(null);
          toast("cadmeshd is back.");
          if (this.scene) await this.openScene(this.scene.sceneId, null, true);
        }
      } catch (e) {
        if (isCode(e, Code.Unauthenticated)) {
          dot.className = "dot ok";
        } else {
          dot.className = "dot down";
          this.connectionLost();
        }
      }
      setTimeout(poll, this.online ? 5000 : 1500);
    };
    void poll();
  }

  private connectionLost(): void {
    if (!this.online) return;
    this.online = false;
    byId("connection").className = "dot down";
    banner("Cannot reach cadmeshd: retrying… Nothing in its cache is lost.");
  }

  // ---- scenes and meshes -----------------------------------------------------------------

  /** Shows scene `id`: its tree at once, each part's mesh as it is ready. */
  async openScene(id: string, part: string | null = null, keepView = false): Promise<void> {
    const scene = await this.guarded("Opening the scene", () => this.api.getScene({ sceneId: id }));
    if (!scene) return;
    this.opened = null;
    history.replaceState(null, "", `?scene=${encodeURIComponent(id)}`);
    const camera = keepView ? this.viewer.camera.position.clone() : null;
    const target = keepView ? this.viewer.controls.target.clone() : null;
    const assembly = this.present(scene, `${scene.sourceName} · ${scene.parts.length} parts`);
    this.metrics.sceneShown = performance.now();
    await this.loadMeshes();
    this.metrics.allDrawn = performance.now();
    const box = assembly.bounds();
    this.viewer.updateGrid(box);
    if (camera && target) {
      this.viewer.camera.position.copy(camera);
      this.viewer.controls.target.copy(target);
      this.viewer.controls.update();
    } else {
      this.viewer.frame(box);
    }
    if (part) this.selectPart(part);
    void this.refreshStats();
    void this.loadProfiles(id);
    this.watch(id);
    this.opened = id;
  }

  /** Makes `scene` the one shown under `title`: its occurrences in the view (their meshes
   *  come after) and its tree, nothing selected, no part's charts. */
  private present(scene: Scene, title: string): Assembly {
    this.scene = scene;
    this.setEmpty(false);
    byId("scene-name").textContent = title;
    const assembly = new Assembly(scene);
    this.assembly = assembly;
    this.viewer.show(assembly);
    this.tree.show(
      scene.nodes.map((n) => ({ name: n.name, parent: n.parent, partId: n.partId })),
      new Map(scene.parts.map((p) => [p.partId, p.instances])),
    );
    this.selection.select([]);
    // The last scene's charts are not this one's (with nothing selected before and after,
    // the selection did not change and would not clear them).
    this.charts = null;
    this.paintSet.clear();
    this.renderUv();
    return assembly;
  }

  /** Shows the parts of scene `sceneId` read so far, while the daemon still reads its file
   *  part by part: its tree, and each part's mesh (FetchMesh meshes a part on request); called
   *  on each progress event that names the scene, one showing at a time (a call meanwhile
   *  shows again when it ends). Nothing here edits: the whole scene opens when its import
   *  ends. */
  private showImporting(sceneId: string): void {
    if (this.importing?.sceneId !== sceneId)
      this.importing = {
        sceneId,
        busy: false,
        again: false,
        framed: null,
        moved: false,
        meshes: new Map(),
      };
    const state = this.importing;
    if (state.busy) {
      state.again = true;
      return;
    }
    state.busy = true;
    void (async () => {
      try {
        do {
          state.again = false;
          const scene = await this.api.getScene({ sceneId }).catch(() => null);
          // Ended meanwhile (or another import began): the result opens it.
          if (!scene?.importing || this.importing !== state) return;
          this.opened = null;
          const camera = this.viewer.camera.position.clone();
          const target = this.viewer.controls.target.clone();
          const assembly = this.present(
            scene,
            `${scene.sourceName} · importing: ${scene.importing.partsRead} of ` +
              `${scene.importing.partsTotal} parts read`,
          );
          byId("stats")
            .querySelector(".body")!
            .replaceChildren(
              kv([
                ["parts read", `${scene.importing.partsRead} of ${scene.importing.partsTotal}`],
                ["parts shown", `${scene.parts.length}`],
              ]),
            );
          // Each showing draws every part read so far: those drawn before come from memory,
          // not again from the browser's cache.
          await Promise.all(
            scene.parts.map((p, i) => (p.faces > 0 ? this.loadPart(i, state.meshes) : null)),
          );
          const box = assembly.bounds();
          this.viewer.updateGrid(box);
          // The view follows the parts as they come, until the user moves it.
          if (state.framed && camera.distanceTo(state.framed) > 1e-6 * camera.length())
            state.moved = true;
          if (state.moved) {
            this.viewer.camera.position.copy(camera);
            this.viewer.controls.target.copy(target);
            this.viewer.controls.update();
          } else {
            this.viewer.frame(box);
            state.framed = this.viewer.camera.position.clone();
          }
        } while (state.again);
      } finally {
        state.busy = false;
      }
    })();
  }

  /** Every part's mesh at its own parameters: meshed by the daemon where needed (one
   *  Tessellate, streaming the parts as they are ready), fetched or taken from the browser's
   *  cache as each is. */
  private async loadMeshes(): Promise<void> {
    const scene = this.scene!;
    const fetching: Promise<void>[] = [];
    let running = 0;
    const queue: number[] = [];
    const next = () => {
      while (running < PARALLEL_FETCHES && queue.length) {
        const i = queue.shift()!;
        running++;
        fetching.push(
          this.loadPart(i).finally(() => {
            running--;
            next();
          }),
        );
      }
    };
    const wanted = new Set<number>();
    const want = (i: number) => {
      if (i < 0 || wanted.has(i) || scene.parts[i].faces === 0) return;
      wanted.add(i);
      queue.push(i);
      next();
    };
    // Parts already meshed (their triangle count is known) need no tessellation first.
    scene.parts.forEach((p, i) => p.triangles > 0n && want(i));
    const index = new Map(scene.parts.map((p, i) => [p.partId, i]));
    const abort = new AbortController();
    this.progress.start(`Meshing ${scene.parts.length} parts…`, () => abort.abort());
    await this.guarded("Meshing the scene", async () => {
      const request = {
        sceneId: scene.sceneId,
        selector: create(SelectorSchema, { kind: { case: "all", value: true } }),
      };
      for await (const e of this.api.tessellate(request, { signal: abort.signal })) {
        if (e.body.case === "progress" && e.body.value.partId) {
          const p = e.body.value;
          this.progress.update(
            `Meshing: ${p.done} of ${p.total} parts`,
            p.done / Math.max(p.total, 1),
          );
          want(index.get(p.partId) ?? -1);
        } else if (e.body.case === "result") {
          for (const f of e.body.value.failures) toast(f, true);
        }
      }
    });
    // Anything the stream did not name (cancelled, or no progress for cached parts).
    scene.parts.forEach((_, i) => want(i));
    while (fetching.length) await fetching.shift();
    this.progress.done();
  }

  /** Part `i`'s mesh at its current revision: from `kept` (meshes the page already holds, by
   *  scene, part and revision), the browser's cache or the daemon; then kept there too. */
  private async loadPart(i: number, kept?: Map<string, MeshData>): Promise<void> {
    const scene = this.scene!;
    const part = scene.parts[i];
    const key = `${scene.sceneId}/${part.partId}/${part.revision}`;
    let mesh = kept?.get(key) ?? null;
    if (!mesh) {
      mesh = await cachedMesh(key);
      if (mesh) this.metrics.fromBrowserCache++;
    }
    if (!mesh) {
      mesh =
        (await this.guarded(`Fetching ${part.name || part.partId}`, () =>
          fetchMesh(this.api, scene.sceneId, part.partId),
        )) ?? null;
      if (!mesh) return;
      this.metrics.fetched++;
      this.metrics.meshBytes += mesh.bytes;
      void keepMesh(key, mesh);
    }
    kept?.set(key, mesh);
    if (this.scene !== scene || !this.assembly) return;
    // A scene opened straight after its import counts no triangles yet: the mesh does.
    part.triangles = BigInt(mesh.indices.length / 3);
    this.assembly.setMesh(i, mesh, part.revision);
    this.viewer.requestRender();
  }

  /** Follows other clients' (and this one's) changes to the open scene. */
  private watch(sceneId: string): void {
    this.watchAbort?.abort();
    const abort = new AbortController();
    this.watchAbort = abort;
    void (async () => {
      try {
        for await (const e of this.api.watchScene({ sceneId }, { signal: abort.signal })) {
          if (this.scene?.sceneId !== sceneId) return;
          if (e.body.case === "deleted") {
            banner("This scene was deleted from the daemon's cache.");
            return;
          }
          if (e.body.case === "partsChanged") {
            this.metrics.events.push(`changed by ${e.byClient === clientId ? "me" : e.byClient}`);
            await this.partsChanged(e.body.value.parts);
          }
        }
      } catch (err) {
        if (!abort.signal.aborted && isCode(err, Code.Unavailable)) this.connectionLost();
      }
    })();
  }

  /** Parts with new revisions: their info and meshes replaced in place. */
  private async partsChanged(parts: Part[]): Promise<void> {
    const scene = this.scene;
    if (!scene || !this.assembly) return;
    const index = new Map(scene.parts.map((p, i) => [p.partId, i]));
    const load: Promise<void>[] = [];
    for (const p of parts) {
      const i = index.get(p.partId);
      if (i === undefined) continue;
      const old = scene.parts[i];
      scene.parts[i] = p;
      if (old.revision !== p.revision || !this.assembly.parts[i].data) load.push(this.loadPart(i));
    }
    await Promise.all(load);
    if (this.metrics.lastUpdate && !this.metrics.lastUpdate.drawn) {
      this.metrics.lastUpdate.drawn = performance.now();
    }
    this.selectionChanged();
    void this.refreshStats();
    if (this.charts) void this.loadCharts();
  }

  private setEmpty(empty: boolean): void {
    byId("empty").classList.toggle("hidden", !empty);
  }

  // ---- the view and selection ------------------------------------------------------------

  private wireView(): void {
    const canvas = byId<HTMLCanvasElement>("canvas");
    let down: { x: number; y: number } | null = null;
    canvas.addEventListener("pointerdown", (e) => {
      down = { x: e.clientX, y: e.clientY };
      if (this.painting && e.button === 0) this.paintAt(e.clientX, e.clientY, false);
    });
    canvas.addEventListener("pointermove", (e) => {
      if (this.painting && e.buttons === 1) {
        this.paintAt(e.clientX, e.clientY, true);
        return;
      }
      if (e.buttons) return;
      const hit = this.viewer.pick(e.clientX, e.clientY);
      if (this.selection.hover(hit ? hit.node : null)) this.refreshView();
    });
    canvas.addEventListener("pointerup", (e) => {
      if (!down || Math.hypot(e.clientX - down.x, e.clientY - down.y) > 4 || this.painting) return;
      const hit = this.viewer.pick(e.clientX, e.clientY);
      const add = e.shiftKey || e.ctrlKey || e.metaKey;
      if (hit) {
        this.selection.select([hit.node], add);
        this.tree.mark(this.selection.selected, this.selection.hidden, hit.node);
      } else if (!add) this.selection.clear();
    });
    // In paint mode the drag paints; the camera stays.
    canvas.addEventListener(
      "pointerdown",
      () => (this.viewer.controls.enabled = !this.painting),
      true,
    );
  }

  private selectedTreeNodes(node: number): Set<number> {
    const s = new Set(this.selection.selected);
    s.add(node);
    return s;
  }

  private refreshView(): void {
    this.assembly?.setState(this.selection.selected, this.selection.hidden, this.selection.hovered);
    this.viewer.requestRender();
  }

  /** The part of the selection when it is one part (all selected occurrences place it). */
  private selectedPart(): number | null {
    if (!this.assembly) return null;
    const parts = new Set([...this.selection.selected].map((n) => this.assembly!.partOf[n]));
    return parts.size === 1 ? [...parts][0] : null;
  }

  private selectPart(partId: string): void {
    const a = this.assembly;
    const scene = this.scene;
    if (!a || !scene) return;
    const i = scene.parts.findIndex((p) => p.partId === partId);
    const nodes = a.partOf.flatMap((p, n) => (p === i ? [n] : []));
    if (!nodes.length) return toast(`No part ${partId} in this scene.`, true);
    this.selection.select(nodes);
    this.tree.mark(this.selection.selected, this.selection.hidden, nodes[0]);
  }

  private selectionChanged(): void {
    this.refreshView();
    this.tree.mark(this.selection.selected, this.selection.hidden);
    const scene = this.scene;
    const part = this.selectedPart();
    const url = new URL(location.href);
    if (scene && part !== null) url.searchParams.set("part", scene.parts[part].partId);
    else url.searchParams.delete("part");
    history.replaceState(null, "", url);
    this.renderInspector();
    if (part !== this.chartsPart()) {
      this.paintSet.clear();
      this.charts = null;
      if (part !== null) void this.loadCharts();
      else this.renderUv();
    }
    if (this.assembly?.showingNormals) this.showNormals(true);
  }

  private renderInspector(): void {
    const body = byId("inspector").querySelector(".body")!;
    const scene = this.scene;
    const a = this.assembly;
    const part = this.selectedPart();
    if (!scene || !a || this.selection.selected.size === 0) {
      body.replaceChildren("Nothing selected. Click a part in the view or the tree.");
      return;
    }
    if (part === null) {
      body.replaceChildren(
        `${this.selection.selected.size} occurrences of several parts selected.`,
      );
      return;
    }
    const p = scene.parts[part];
    const data = a.parts[part].data;
    const b = p.bbox;
    // The bounds are in model units; the panel speaks millimetres whatever the file used.
    const mm = (scene.unitToMeter || 0.001) * 1000;
    const side = (k: number) => ((b[k + 3] - b[k]) * mm).toFixed(2);
    const size = b.length === 6 ? `${side(0)} × ${side(1)} × ${side(2)}` : "?";
    const material = p.material >= 0 ? (scene.materials[p.material]?.name ?? "?") : "none";
    body.replaceChildren(
      kv([
        ["part", p.name || p.partId],
        ["id", p.partId],
        ["instances", `${p.instances} (${this.selection.selected.size} selected)`],
        ["triangles", p.triangles.toLocaleString()],
        ["vertices", data ? (data.positions.length / 3).toLocaleString() : "…"],
        ["faces", `${p.faces}`],
        ["size (mm)", size],
        ["material", material],
        ["parameters", describeParams(p.params)],
        ["UVs", p.uv ? `on${data?.uvResolution ? `, ${data.uvResolution}² atlas` : ""}` : "off"],
      ]),
      // What the CAD file says of the part: product data, attributes, layers, validation.
      ...(p.metadata.length > 0
        ? [
            el("h4", { class: "from-file" }, "From the CAD file"),
            kv(p.metadata.map((m) => [m.key, m.value] as [string, string])),
          ]
        : []),
    );
  }

  private async refreshStats(): Promise<void> {
    const scene = this.scene;
    if (!scene) return;
    const s = await this.guarded("Statistics", () => this.api.getStats({ sceneId: scene.sceneId }));
    if (!s) return;
    byId("stats")
      .querySelector(".body")!
      .replaceChildren(
        kv([
          ["parts", `${s.parts}`],
          ["occurrences", `${s.instances}`],
          ["triangles", s.triangles.toLocaleString()],
          ["vertices", s.vertices.toLocaleString()],
          ["not meshed", `${s.untessellated}`],
          ["faces without triangles", `${s.holes}`],
          ["faces over the chord", `${s.facesOverTolerance}`],
          ["mesh memory (page)", formatBytes(this.assembly?.meshBytes ?? 0)],
          ["draw calls", `${this.viewer.drawCalls}`],
        ]),
      );
  }

  private showNormals(on: boolean): void {
    const a = this.assembly;
    if (!a) return;
    if (!on) a.hideNormals();
    else {
      const nodes = this.selection.selected.size ? [...this.selection.selected] : a.occurrences;
      const n = a.showNormals(nodes);
      if (n === 0 && nodes.length) toast("Too many vertices for normals: select fewer parts.");
    }
    byId("normals").classList.toggle("active", a.showingNormals);
    this.viewer.requestRender();
  }

  // ---- the bar ---------------------------------------------------------------------------

  private wireBar(): void {
    const display = byId<HTMLSelectElement>("display");
    const surface = byId<HTMLSelectElement>("surface");
    display.onchange = () => {
      this.assembly?.setDisplay(display.value as Display);
      this.viewer.requestRender();
    };
    surface.onchange = () => {
      this.assembly?.setSurface(surface.value as Surface);
      this.viewer.requestRender();
    };
    byId("normals").onclick = () => this.showNormals(!this.assembly?.showingNormals);
    byId("fit").onclick = () => this.fitAll();
    byId("export-save-profile").onclick = () => void this.saveProfile();
    byId("export-glb").onclick = () => void this.exportScene(Format.GLB);
    byId("export-fbx").onclick = () => void this.exportScene(Format.FBX);
    byId("help").onclick = () => byId<HTMLDialogElement>("help-dialog").showModal();
  }

  private fitAll(): void {
    if (this.assembly) this.viewer.frame(this.assembly.bounds());
  }

  private focus(): void {
    if (!this.assembly || this.selection.selected.size === 0) return this.fitAll();
    this.viewer.frame(this.assembly.bounds(this.selection.selected));
  }

  /** The scene's saved export profiles, in the bar's selector. */
  private async loadProfiles(id: string, keep?: string): Promise<void> {
    const listed = await this.guarded("Listing the export profiles", () =>
      this.api.listExportProfiles({ sceneId: id }),
    );
    if (listed && this.scene?.sceneId === id) this.exportChoices.show(listed.profiles, keep);
  }

  /** Saves the bar's export choices as a profile of the scene, under a name asked for. */
  private async saveProfile(): Promise<void> {
    const scene = this.scene;
    if (!scene) return;
    const dialog = byId<HTMLDialogElement>("profile-dialog");
    const input = byId<HTMLInputElement>("profile-name");
    input.value = "";
    dialog.showModal();
    const name = await new Promise<string | null>((resolve) => {
      dialog.onclose = () =>
        resolve(dialog.returnValue === "save" && input.value.trim() ? input.value.trim() : null);
    });
    if (name === null) return;
    const saved = await this.guarded("Saving the export profile", () =>
      this.api.saveExportProfile({
        sceneId: scene.sceneId,
        profile: { name, options: this.exportChoices.options() },
      }),
    );
    if (!saved) return;
    toast(`Saved export profile "${saved.name}": the CLI, farm jobs and other tabs can use it.`);
    await this.loadProfiles(scene.sceneId, saved.name);
  }

  /** The scene as the daemon exports it (what `cadmesh convert` writes), downloaded. */
  private async exportScene(format: Format): Promise<void> {
    const scene = this.scene;
    if (!scene) return;
    const abort = new AbortController();
    this.progress.start("Exporting…", () => abort.abort());
    const parts: Uint8Array[] = [];
    let name = "scene";
    const choice = this.exportChoices.choice();
    let left = choice.profile ? ` (profile "${choice.profile}")` : "";
    await this.guarded("Export", async () => {
      for await (const c of this.api.export(
        { sceneId: scene.sceneId, format, ...choice },
        { signal: abort.signal },
      )) {
        if (c.body.case === "progress") {
          const p = c.body.value;
          this.progress.update(
            `Exporting: ${p.done} of ${p.total} parts`,
            p.done / Math.max(p.total, 1),
          );
        } else if (c.body.case === "header") {
          name = c.body.value.fileName;
          const h = c.body.value.hidden;
          if (h) left = ` ${h.occurrences.length} hidden part(s) and ${h.faces} face(s) left out.`;
          const s = c.body.value.structure;
          if (s) left += ` Draw calls ${s.drawCallsBefore} → ${s.drawCallsAfter}.`;
        } else if (c.body.case === "data") parts.push(c.body.value);
      }
      const url = URL.createObjectURL(new Blob(parts as BlobPart[]));
      const a = el("a", { href: url, download: name });
      document.body.append(a);
      a.click();
      a.remove();
      setTimeout(() => URL.revokeObjectURL(url), 60_000);
      toast(`Exported ${name}.${left}`);
    });
    this.progress.done();
  }

  // ---- re-tessellation -------------------------------------------------------------------

  private wireTessellation(): void {
    const form = byId("tessellation").querySelector("form")!;
    // The value field holds a chord, or a triangle count per part.
    for (const radio of form.querySelectorAll<HTMLInputElement>('input[name="chord"]')) {
      radio.onchange = () => {
        byId("chord-value-label").textContent = radio.value === "triangles" ? "triangles" : "chord";
      };
    }
    form.onsubmit = (e) => {
      e.preventDefault();
      void this.retessellate(new FormData(form));
    };
  }

  private async retessellate(form: FormData): Promise<void> {
    const scene = this.scene;
    const part = this.selectedPart();
    const target = String(form.get("target"));
    if (!scene) return;
    if (target !== "all" && part === null) return toast("Select one part first.", true);
    const value = Number(form.get("chordValue"));
    // "triangles": the daemon searches each part's chord for that many triangles.
    const counted = form.get("chord") === "triangles";
    const params = create(TessellationParamsSchema, {
      chord: counted
        ? undefined
        : { case: form.get("chord") === "absolute" ? "absolute" : "relative", value },
      angularTolerance: Number(form.get("angle")),
      minEdgeLength: Number(form.get("minEdge")),
      maxEdgeLength: Number(form.get("maxEdge")),
    });
    // A set `uv` turns UVs on (keeping each part's UV settings), `disabled` turns them off.
    const uv = create(UvOptionsSchema, form.get("uv") ? {} : { disabled: true });
    const id = part !== null ? scene.parts[part].partId : "";
    const kind =
      target === "part"
        ? { case: "parts" as const, value: { ids: [id] } }
        : target === "type"
          ? { case: "sameTypeAs" as const, value: id }
          : target === "material"
            ? { case: "sameMaterialAs" as const, value: id }
            : { case: "all" as const, value: true };
    const partTriangles = counted ? BigInt(Math.max(1, Math.round(value))) : undefined;
    await this.tessellate(create(SelectorSchema, { kind }), params, uv, "Re-tessellating", {
      partTriangles,
    });
  }

  /** Meshes a selection with new parameters (undoable); each part is replaced as it is ready. */
  private async tessellate(
    selector: ReturnType<typeof create<typeof SelectorSchema>>,
    params: TessellationParams,
    uv: UvOptions | undefined,
    label: string,
    { undoing = false, partTriangles }: { undoing?: boolean; partTriangles?: bigint } = {},
  ): Promise<void> {
    const scene = this.scene!;
    const before = new Map(scene.parts.map((p) => [p.partId, { params: p.params, uv: p.uv }]));
    const abort = new AbortController();
    this.progress.start(`${label}…`, () => abort.abort());
    this.metrics.lastUpdate = { asked: performance.now(), drawn: 0 };
    const result = await this.guarded(label, async () => {
      let done = null;
      for await (const e of this.api.tessellate(
        { sceneId: scene.sceneId, selector, params, uv, partTriangles: partTriangles ?? 0n },
        { signal: abort.signal },
      )) {
        if (e.body.case === "progress") {
          const p = e.body.value;
          this.progress.update(`${label}: ${p.done} of ${p.total}`, p.done / Math.max(p.total, 1));
        } else if (e.body.case === "result") done = e.body.value;
      }
      return done;
    });
    this.progress.done();
    if (!result) return;
    for (const f of result.failures) toast(f, true);
    // Parts no chord brings to the count asked for are named.
    if (partTriangles !== undefined) for (const w of result.warnings) toast(w, true);
    // The watch stream brings the new revisions; the parts are fetched from there.
    const changed = result.parts.map((p) => p.partId);
    if (!undoing) {
      this.undoStack.push({
        label: `${label} ${changed.length} part(s)`,
        undo: async () => {
          // Parts that had the same parameters (and UVs on or off) go back together.
          const groups = new Map<
            string,
            { params: TessellationParams | undefined; uv: boolean; ids: string[] }
          >();
          for (const id of changed) {
            const old = before.get(id);
            const p = old?.params;
            const key = JSON.stringify(
              p
                ? [
                    p.chord.case,
                    p.chord.value,
                    p.angularTolerance,
                    p.minEdgeLength,
                    p.maxEdgeLength,
                    old.uv,
                  ]
                : null,
            );
            const g = groups.get(key) ?? { params: p, uv: old?.uv ?? false, ids: [] };
            g.ids.push(id);
            groups.set(key, g);
          }
          for (const g of groups.values()) {
            if (!g.params) continue;
            const sel = create(SelectorSchema, { kind: { case: "parts", value: { ids: g.ids } } });
            const uv = create(UvOptionsSchema, g.uv ? {} : { disabled: true });
            await this.tessellate(sel, g.params, uv, "Undoing", { undoing: true });
          }
        },
      });
    }
    const count = result.parts.reduce((s, p) => s + Number(p.triangles) * p.instances, 0);
    toast(
      `${label}: ${changed.length} part(s), ${count.toLocaleString()} triangles in the scene for them.`,
    );
  }

  // ---- UV charts -------------------------------------------------------------------------

  private chartsPart(): number | null {
    const scene = this.scene;
    if (!scene || !this.charts) return null;
    const i = scene.parts.findIndex((p) => p.partId === this.charts!.partId);
    return i >= 0 ? i : null;
  }

  private async loadCharts(): Promise<void> {
    const scene = this.scene;
    const part = this.selectedPart();
    if (!scene || part === null) return;
    const charts = await this.guarded("Charts", () =>
      this.api.getCharts({ sceneId: scene.sceneId, partId: scene.parts[part].partId }),
    );
    if (!charts || this.selectedPart() !== part) return;
    this.charts = charts;
    this.renderUv();
  }

  private renderUv(): void {
    const part = this.chartsPart();
    const data = part !== null ? (this.assembly?.parts[part].data ?? null) : null;
    this.atlas.show(data, this.paintSet);
    const m = this.charts?.metrics;
    const box = byId("uv").querySelector(".metrics")!;
    if (!this.charts || !m) {
      box.textContent = "Select a part to see its charts.";
      return;
    }
    box.replaceChildren(
      kv([
        ["charts", `${m.charts}${this.paintSet.size ? ` (${this.paintSet.size} painted)` : ""}`],
        ["L2 stretch", `${m.stretchL2.toFixed(3)} (max ${m.stretchMax.toFixed(2)})`],
        ["utilization", `${(m.utilization * 100).toFixed(1)} %`],
        [
          "flipped / overlapping / mirrored",
          `${m.flipped} / ${m.overlappingPairs} / ${m.mirrored}`,
        ],
        ["atlas", `${this.charts.resolution}²`],
      ]),
    );
    if (part !== null) this.assembly?.highlightCharts(part, this.paintSet);
    this.viewer.requestRender();
  }

  private wireUv(): void {
    byId("paint").onclick = () => this.togglePaint();
    byId("merge").onclick = () => void this.editCharts("merge");
    byId("split").onclick = () => void this.editCharts("split");
    byId("reset").onclick = () => void this.editCharts("reset");
    byId("repack").onclick = () => void this.editCharts("repack");
  }

  private togglePaint(): void {
    if (!this.painting && this.selectedPart() === null)
      return toast("Select one part to paint its charts.", true);
    this.painting = !this.painting;
    byId("paint").classList.toggle("active", this.painting);
    this.viewer.controls.enabled = !this.painting;
    if (this.painting && this.assembly?.modes.surface !== "charts") {
      byId<HTMLSelectElement>("surface").value = "charts";
      this.assembly?.setSurface("charts");
    }
    this.viewer.requestRender();
  }

  private paintAt(x: number, y: number, dragging: boolean): void {
    const hit = this.viewer.pick(x, y);
    const part = this.chartsPart();
    if (!hit || hit.chart === null || hit.part !== part) return;
    if (dragging) this.paintSet.add(hit.chart);
    else if (this.paintSet.has(hit.chart)) this.paintSet.delete(hit.chart);
    else this.paintSet.add(hit.chart);
    this.renderUv();
  }

  private atlasPicked(chart: number | null, add: boolean): void {
    if (chart === null) {
      if (!add) this.paintSet.clear();
    } else if (this.paintSet.has(chart) && add) this.paintSet.delete(chart);
    else {
      if (!add) this.paintSet.clear();
      this.paintSet.add(chart);
    }
    this.renderUv();
  }

  /** A chart edit on the selected part (undoable): the daemon's answer, or its refusal. */
  private async editCharts(kind: "merge" | "split" | "reset" | "repack"): Promise<void> {
    const scene = this.scene;
    const part = this.chartsPart();
    const charts = this.charts;
    if (!scene || part === null || !charts) return toast("Select one part first.", true);
    const ids = [...this.paintSet];
    if (kind === "merge" && ids.length < 2)
      return toast("Paint at least two charts to merge.", true);
    if (kind === "split" && ids.length < 1) return toast("Paint the chart to split.", true);
    const previous = { merges: charts.merges, isolated: charts.isolated };
    const request = {
      sceneId: scene.sceneId,
      partId: charts.partId,
      edit:
        kind === "merge"
          ? { case: "merge" as const, value: { ids } }
          : kind === "split"
            ? { case: "split" as const, value: { ids } }
            : kind === "reset"
              ? { case: "reset" as const, value: true }
              : { case: undefined },
      options:
        kind === "repack"
          ? {
              resolution: Number(byId<HTMLInputElement>("uv-resolution").value) || 0,
              padding: Number(byId<HTMLInputElement>("uv-padding").value),
              texelDensity: Number(byId<HTMLInputElement>("uv-density").value) || 0,
            }
          : undefined,
    };
    this.metrics.lastUpdate = { asked: performance.now(), drawn: 0 };
    try {
      const answer = await this.api.editCharts(request);
      this.charts = answer;
      this.paintSet.clear();
      this.undoStack.push({
        label: `${kind} charts`,
        undo: async () => {
          this.charts = await this.api.editCharts({
            sceneId: scene.sceneId,
            partId: charts.partId,
            edit: { case: "set", value: previous },
          });
        },
      });
      toast(`${kind}: ${answer.metrics?.charts ?? "?"} charts now.`);
    } catch (e) {
      // A refused merge changes nothing: say why.
      toast(`${kind} refused: ${describe(e)}`, true);
      this.metrics.events.push(`refused: ${describe(e)}`);
    }
    this.renderUv();
  }

  // ---- opening ---------------------------------------------------------------------------

  private wireOpen(): void {
    const dialog = byId<HTMLDialogElement>("open-dialog");
    const show = () => {
      dialog.showModal();
      void this.listScenes();
      void this.browse("");
    };
    byId("open").onclick = show;
    byId("open-link").onclick = (e) => {
      e.preventDefault();
      show();
    };
    for (const tab of dialog.querySelectorAll<HTMLButtonElement>(".tabs button")) {
      tab.onclick = () => {
        dialog
          .querySelectorAll(".tabs button")
          .forEach((b) => b.classList.toggle("active", b === tab));
        dialog
          .querySelectorAll<HTMLElement>(".tab")
          .forEach((t) => (t.hidden = t.dataset.tab !== tab.dataset.tab));
      };
    }
    byId<HTMLInputElement>("file").onchange = (e) => {
      const input = e.target as HTMLInputElement;
      const file = input.files?.[0];
      // Cleared, so that picking the same file again (to resume it) is a change too.
      input.value = "";
      if (file) {
        dialog.close();
        void this.upload(file);
      }
    };
    const view = byId("view");
    view.addEventListener("dragover", (e) => {
      e.preventDefault();
      view.classList.add("dragging");
    });
    view.addEventListener("dragleave", () => view.classList.remove("dragging"));
    view.addEventListener("drop", (e) => {
      e.preventDefault();
      view.classList.remove("dragging");
      const file = e.dataTransfer?.files[0];
      if (file) void this.upload(file);
    });
  }

  /** Uploads (resumably) and opens `file`. */
  async upload(file: File): Promise<void> {
    const abort = new AbortController();
    this.progress.start(`Uploading ${file.name}…`, () => abort.abort());
    const result = await this.guarded(`Opening ${file.name}`, () =>
      uploadFile(
        this.api,
        file,
        (p) => {
          this.progress.update(
            `${p.phase === "upload" ? "Uploading" : "Importing"} ${file.name}: ${p.detail}`,
            p.fraction,
          );
          if (p.importing) this.showImporting(p.importing);
        },
        abort.signal,
      ),
    );
    this.progress.done();
    const moved = this.importing?.moved;
    this.importing = null;
    if (result?.scene) await this.openScene(result.scene.sceneId, null, moved);
    else if (!abort.signal.aborted && hasPendingUpload(file))
      toast(`Open ${file.name} again to resume: the daemon keeps what it received.`);
  }

  private async listScenes(): Promise<void> {
    const list = byId("open-dialog").querySelector('.tab[data-tab="scenes"] .list')!;
    const r = await this.guarded("Listing scenes", () => this.api.listScenes({}));
    if (!r) return;
    list.replaceChildren(
      ...r.scenes.map((s) => {
        const date = s.importedAt ? new Date(Number(s.importedAt) * 1000).toLocaleString() : "";
        const li = el(
          "li",
          { "data-scene": s.sceneId },
          el("span", {}, s.sourceName),
          el(
            "span",
            { class: "meta" },
            s.importing
              ? `importing: ${s.importing.partsRead} of ${s.importing.partsTotal} parts read`
              : `${s.parts} parts · ${s.sourceBytes ? formatBytes(Number(s.sourceBytes)) : "?"} · ${date}`,
          ),
        );
        li.onclick = () => {
          byId<HTMLDialogElement>("open-dialog").close();
          void this.openScene(s.sceneId);
        };
        return li;
      }),
    );
    if (!r.scenes.length)
      list.replaceChildren(el("li", { class: "muted" }, "The cache holds no scene yet."));
  }

  private async browse(path: string): Promise<void> {
    const tab = byId("open-dialog").querySelector('.tab[data-tab="files"]')!;
    const r = await this.guarded("Browsing", () => this.api.browseFiles({ path }));
    if (!r) return;
    tab.querySelector(".path")!.textContent =
      r.path ||
      (r.entries.length
        ? "Directories the daemon allows:"
        : "The daemon allows no directory (--allow-dir); upload instead.");
    tab.querySelector(".list")!.replaceChildren(
      ...r.entries.map((f) => {
        const li = el(
          "li",
          {},
          el("span", {}, `${f.isDir ? "📁 " : ""}${f.name}`),
          el("span", { class: "meta" }, f.isDir ? "" : formatBytes(Number(f.size))),
        );
        li.onclick = () => {
          if (f.isDir) void this.browse(f.path);
          else {
            byId<HTMLDialogElement>("open-dialog").close();
            void this.importFile(f.path);
          }
        };
        return li;
      }),
    );
  }

  private async importFile(path: string): Promise<void> {
    const abort = new AbortController();
    this.progress.start(`Importing ${path}…`, () => abort.abort());
    const result = await this.guarded(`Importing ${path}`, () =>
      importPath(
        this.api,
        path,
        (p) => {
          this.progress.update(`Importing: ${p.detail}`, p.fraction);
          if (p.importing) this.showImporting(p.importing);
        },
        abort.signal,
      ),
    );
    this.progress.done();
    const moved = this.importing?.moved;
    this.importing = null;
    if (result?.scene) await this.openScene(result.scene.sceneId, null, moved);
  }

  // ---- hotkeys ---------------------------------------------------------------------------

  private wireHotkeys(): void {
    window.addEventListener("keydown", (e) => {
      if ((e.target as HTMLElement).closest("input, select, textarea, dialog")) return;
      const a = this.assembly;
      const key = e.key;
      if ((e.ctrlKey || e.metaKey) && key.toLowerCase() === "z") {
        e.preventDefault();
        void this.undo();
        return;
      }
      if (e.ctrlKey || e.metaKey) return;
      switch (key) {
        case "f":
        case "F":
          this.focus();
          break;
        case "a":
        case "A":
          this.fitAll();
          break;
        case "w":
        case "W": {
          const order: Display[] = ["shaded", "edges", "wire"];
          const next = order[(order.indexOf(a?.modes.display ?? "shaded") + 1) % order.length];
          byId<HTMLSelectElement>("display").value = next;
          a?.setDisplay(next);
          this.viewer.requestRender();
          break;
        }
        case "u":
        case "U":
        case "c":
        case "C": {
          const want: Surface = key.toLowerCase() === "u" ? "checker" : "charts";
          const next = a?.modes.surface === want ? "colors" : want;
          byId<HTMLSelectElement>("surface").value = next;
          a?.setSurface(next);
          this.viewer.requestRender();
          break;
        }
        case "n":
        case "N":
          this.showNormals(!a?.showingNormals);
          break;
        case "p":
        case "P":
          this.togglePaint();
          break;
        case "h":
        case "H":
          if (e.altKey) this.selection.showAll();
          else if (e.shiftKey && a) this.selection.isolate(a.occurrences);
          else this.selection.hideSelected();
          break;
        case "Escape":
          // Running work first (the daemon cancels it too); else the paint and selection.
          if (this.progress.cancelRunning()) break;
          this.paintSet.clear();
          if (this.painting) this.togglePaint();
          this.selection.clear();
          this.renderUv();
          break;
        case "o":
        case "O":
          byId("open").click();
          break;
        case "?":
          byId<HTMLDialogElement>("help-dialog").showModal();
          break;
        default:
          return;
      }
      e.preventDefault();
    });
  }

  private async undo(): Promise<void> {
    if (!this.undoStack.size) return toast("Nothing to undo.");
    try {
      const label = await this.undoStack.undo();
      toast(`Undid: ${label}`);
      this.renderUv();
    } catch (e) {
      toast(`Undo failed: ${describe(e)}`, true);
    }
  }

  // ---- for tests and the benchmark -------------------------------------------------------

  /** The page's state as tests read it. */
  probe(): Record<string, unknown> {
    const a = this.assembly;
    const camera = this.viewer.camera.position;
    return {
      scene: this.scene?.sceneId ?? null,
      nodes: this.scene?.nodes.length ?? 0,
      ready: this.scene !== null && this.opened === this.scene.sceneId,
      parts:
        this.scene?.parts.map((p) => ({
          id: p.partId,
          triangles: Number(p.triangles),
          revision: p.revision,
        })) ?? [],
      // Parts drawn at the revision the scene names (an older mesh on screen does not count).
      loaded: a
        ? a.parts.filter((p, i) => p.data && p.revision === this.scene?.parts[i]?.revision).length
        : 0,
      selected: [...this.selection.selected],
      selectedPart:
        this.selectedPart() !== null ? this.scene!.parts[this.selectedPart()!].partId : null,
      hidden: [...this.selection.hidden],
      camera: [camera.x, camera.y, camera.z],
      modes: a?.modes ?? null,
      normals: a?.showingNormals ?? false,
      charts: this.charts?.metrics?.charts ?? null,
      paint: [...this.paintSet],
      drawCalls: this.viewer.drawCalls,
      // GPU meshes: one per prototype and colour variant, each instanced per occurrence.
      gpuMeshes: a ? a.parts.reduce((n, p) => n + p.variants.length, 0) : 0,
      online: this.online,
      metrics: this.metrics,
      undo: this.undoStack.size,
    };
  }

  /** Where on the canvas (client coordinates) occurrence `node` shows, if it does. */
  screenPointOf(node: number): { x: number; y: number } | null {
    const a = this.assembly;
    if (!a) return null;
    const box = a.bounds([node]);
    if (box.isEmpty()) return null;
    return this.onCanvas(box.getCenter(new THREE.Vector3()));
  }

  /** Client coordinates of world point `p`, or null when it is off the canvas or behind. */
  private onCanvas(p: THREE.Vector3): { x: number; y: number } | null {
    this.viewer.camera.updateMatrixWorld();
    const q = p.clone().project(this.viewer.camera);
    if (Math.abs(q.x) > 0.98 || Math.abs(q.y) > 0.98 || q.z > 1 || q.z < -1) return null;
    const r = byId("canvas").getBoundingClientRect();
    return { x: r.left + ((q.x + 1) / 2) * r.width, y: r.top + ((1 - q.y) / 2) * r.height };
  }

  pixelStats(): { distinct: number; covered: number } {
    return this.viewer.pixelStats();
  }

  /** Milliseconds per frame over `frames` frames of a full orbit around the model, each
   *  drawn and waited for (the benchmark's figure; the controls' own orbit draws the same). */
  orbitFrameTimes(frames: number): number[] {
    return this.viewer.orbitFrameTimes(frames);
  }

  /** What a click at client point (x, y) would hit. */
  pickAt(
    x: number,
    y: number,
  ): { node: number; partId: string; face: number; chart: number | null } | null {
    const hit = this.viewer.pick(x, y);
    if (!hit || !this.scene) return null;
    return {
      node: hit.node,
      partId: this.scene.parts[hit.part].partId,
      face: hit.face,
      chart: hit.chart,
    };
  }

  /** Part `partId`'s mesh as plain arrays (tests look for adjacent charts in it). */
  meshOf(
    partId: string,
  ): { positions: number[]; indices: number[]; faces: number[]; charts: number[] } | null {
    const i = this.scene?.parts.findIndex((p) => p.partId === partId) ?? -1;
    const data = i >= 0 ? this.assembly?.parts[i].data : null;
    if (!data) return null;
    return {
      positions: Array.from(data.positions),
      indices: Array.from(data.indices),
      faces: Array.from(data.faces),
      charts: data.charts ? Array.from(data.charts) : [],
    };
  }

  /** Where in the atlas view (client coordinates) chart `chart` of the shown part has its
   *  largest triangle, for a click on it. */
  atlasPointOf(chart: number): { x: number; y: number } | null {
    const part = this.chartsPart();
    const d = part !== null ? this.assembly?.parts[part].data : null;
    if (!d?.uvs || !d.charts) return null;
    const uv = d.uvs;
    const corner = (t: number, k: number) => d.indices[t * 3 + k] * 2;
    const area = (t: number) => {
      const [a, b, c] = [corner(t, 0), corner(t, 1), corner(t, 2)];
      return Math.abs(
        (uv[b] - uv[a]) * (uv[c + 1] - uv[a + 1]) - (uv[c] - uv[a]) * (uv[b + 1] - uv[a + 1]),
      );
    };
    const mine = [];
    for (let t = 0; t < d.charts.length; t++) if (d.charts[t] === chart) mine.push(t);
    mine.sort((s, t) => area(t) - area(s));
    const r = byId("atlas").getBoundingClientRect();
    // The centre of its largest triangle that a click (on a whole pixel) would find: a strip
    // one pixel wide may have none.
    for (const t of mine.slice(0, 32)) {
      const [a, b, c] = [corner(t, 0), corner(t, 1), corner(t, 2)];
      const x = Math.round(r.left + ((uv[a] + uv[b] + uv[c]) / 3) * r.width);
      const y = Math.round(r.top + (1 - (uv[a + 1] + uv[b + 1] + uv[c + 1]) / 3) * r.height);
      if (this.atlas.chartAt((x - r.left) / r.width, 1 - (y - r.top) / r.height) === chart)
        return { x, y };
    }
    return null;
  }

  /** The nodes that place part `partId`. */
  occurrencesOf(partId: string): number[] {
    const a = this.assembly;
    const i = this.scene?.parts.findIndex((p) => p.partId === partId) ?? -1;
    return a && i >= 0 ? a.occurrences.filter((n) => a.partOf[n] === i) : [];
  }

  /** The centre of the `rank`-th largest triangle of B-rep face `face` on occurrence `node`,
   *  where the pointer would click it (for tests that paint faces); null when off screen. */
  screenPointOfFace(node: number, face: number, rank = 0): { x: number; y: number } | null {
    const a = this.assembly;
    const part = a?.parts[a.partOf[node]];
    const data = part?.data;
    if (!a || !data) return null;
    const corner = (t: number, k: number) => {
      const v = data.indices[t * 3 + k];
      return new THREE.Vector3().fromArray(data.positions, v * 3);
    };
    const area = (t: number) =>
      corner(t, 1)
        .sub(corner(t, 0))
        .cross(corner(t, 2).sub(corner(t, 0)))
        .length();
    const mine: number[] = [];
    data.faces.forEach((f, t) => f === face && mine.push(t));
    mine.sort((s, t) => area(t) - area(s));
    const t = mine[rank];
    if (t === undefined) return null;
    const p = corner(t, 0).add(corner(t, 1)).add(corner(t, 2)).divideScalar(3);
    a.root.updateMatrixWorld(true);
    return this.onCanvas(p.applyMatrix4(a.worlds[node]).applyMatrix4(a.root.matrixWorld));
  }
}

function describeParams(p: TessellationParams | undefined): string {
  if (!p) return "?";
  const chord =
    p.chord.case === "relative"
      ? `relative ${Number(p.chord.value.toPrecision(3))}`
      : p.chord.case === "absolute"
        ? `chord ${Number(p.chord.value.toPrecision(4))} mm`
        : "default chord";
  const edges =
    (p.minEdgeLength ? `, min edge ${p.minEdgeLength}` : "") +
    (p.maxEdgeLength ? `, max edge ${p.maxEdgeLength}` : "");
  return `${chord}, ${p.angularTolerance}°${edges}`;
}
