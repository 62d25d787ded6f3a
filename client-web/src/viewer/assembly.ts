// The assembly in three.js: one geometry per prototype, drawn with one InstancedMesh per
// prototype and colour variant (occurrences whose uncoloured faces inherit different colours),
// so draw calls follow the distinct parts, not the occurrences. Model units and Z up as the
// CAD file has them; the root turns them into metres and Y up.

import * as THREE from "three";
import { acceleratedRaycast, computeBoundsTree, disposeBoundsTree } from "three-mesh-bvh";
import type { Scene as PbScene } from "../gen/cadmesh/v1/cadmesh_pb.js";
import type { MeshData } from "../model/payload.js";
import { chartColor, DEFAULT_GREY, inheritedMaterial, linear, type Rgb } from "../model/colors.js";

THREE.BufferGeometry.prototype.computeBoundsTree = computeBoundsTree;
THREE.BufferGeometry.prototype.disposeBoundsTree = disposeBoundsTree;
THREE.Mesh.prototype.raycast = acceleratedRaycast;

export type Surface = "colors" | "checker" | "charts";
export type Display = "shaded" | "edges" | "wire";

/** Occurrences of one prototype sharing the colour their uncoloured faces inherit. */
interface Variant {
  fallback: Rgb;
  nodes: number[];
  mesh: THREE.InstancedMesh | null;
  wire: THREE.InstancedMesh | null;
  colors: THREE.BufferAttribute | null;
}

interface PartView {
  index: number;
  partId: string;
  data: MeshData | null;
  revision: string;
  geometry: THREE.BufferGeometry | null;
  chartColors: THREE.BufferAttribute | null;
  variants: Variant[];
  faceColored: boolean;
  faceColors: (Rgb | null)[];
}

/** What a pick hit: the occurrence, its part, the triangle, its B-rep face and UV chart. */
export interface Hit {
  node: number;
  part: number;
  triangle: number;
  face: number;
  chart: number | null;
  point: THREE.Vector3;
}

const HIGHLIGHT = new THREE.Color(0.25, 0.55, 1.0);
const HOVER = new THREE.Color(0.55, 0.8, 1.0);
const HIDDEN = new THREE.Matrix4().makeScale(0, 0, 0);

export class Assembly {
  readonly root = new THREE.Group();
  readonly parts: PartView[];
  /** World matrix of every node (occurrences' are where their instances go). */
  readonly worlds: THREE.Matrix4[];
  /** Part index of each node, -1 for assemblies. */
  readonly partOf: number[];
  private surface: Surface = "colors";
  private display: Display = "shaded";
  private readonly shaded = new THREE.MeshStandardMaterial({
    vertexColors: true,
    metalness: 0.1,
    roughness: 0.65,
    polygonOffset: true,
    polygonOffsetFactor: 1,
    polygonOffsetUnits: 1,
  });
  private readonly checker: THREE.MeshStandardMaterial;
  private readonly wire = new THREE.MeshBasicMaterial({
    color: 0x1a2230,
    wireframe: true,
    transparent: true,
    opacity: 0.55,
  });
  private selected = new Set<number>();
  private hidden = new Set<number>();
  private hovered: number | null = null;
  private normals: THREE.Group | null = null;

  constructor(readonly scene: PbScene) {
    // Z up (CAD) to Y up, model units to metres.
    this.root.rotation.x = -Math.PI / 2;
    this.root.scale.setScalar(scene.unitToMeter || 0.001);
    const partIndex = new Map(scene.parts.map((p, i) => [p.partId, i]));
    this.worlds = [];
    this.partOf = [];
    scene.nodes.forEach((n, i) => {
      const t = n.transform;
      const local = new THREE.Matrix4();
      if (t.length === 12) {
        local.set(
          t[0],
          t[1],
          t[2],
          t[3],
          t[4],
          t[5],
          t[6],
          t[7],
          t[8],
          t[9],
          t[10],
          t[11],
          0,
          0,
          0,
          1,
        );
      }
      const parent = n.parent >= 0 && n.parent < i ? this.worlds[n.parent] : null;
      this.worlds.push(parent ? parent.clone().multiply(local) : local);
      this.partOf.push(n.partId ? (partIndex.get(n.partId) ?? -1) : -1);
    });
    const materials = scene.materials.map((m) => linear(m.srgba));
    const flat = scene.nodes.map((n) => ({ parent: n.parent, material: n.material }));
    this.parts = scene.parts.map((p, index) => {
      const faceColors = p.faceMaterials.map((m) =>
        m >= 0 && m < materials.length ? materials[m] : null,
      );
      const own = p.material >= 0 && p.material < materials.length ? materials[p.material] : null;
      const byColor = new Map<string, Variant>();
      this.partOf.forEach((part, node) => {
        if (part !== index) return;
        const inherited = inheritedMaterial(flat, node);
        const fallback = own ?? (inherited >= 0 ? materials[inherited] : DEFAULT_GREY);
        const key = fallback.join(",");
        let v = byColor.get(key);
        if (!v) {
          v = { fallback, nodes: [], mesh: null, wire: null, colors: null };
          byColor.set(key, v);
        }
        v.nodes.push(node);
      });
      return {
        index,
        partId: p.partId,
        data: null,
        revision: "",
        geometry: null,
        chartColors: null,
        variants: [...byColor.values()],
        faceColored: faceColors.some((c) => c !== null),
        faceColors,
      };
    });
    this.checker = new THREE.MeshStandardMaterial({
      map: checkerTexture(),
      metalness: 0.0,
      roughness: 0.8,
      polygonOffset: true,
      polygonOffsetFactor: 1,
      polygonOffsetUnits: 1,
    });
  }

  /** Nodes that place a part. */
  get occurrences(): number[] {
    return this.partOf.flatMap((p, i) => (p >= 0 ? [i] : []));
  }

  /** Puts (or replaces) part `index`'s mesh; its instances keep their places. */
  setMesh(index: number, data: MeshData, revision: string): void {
    const part = this.parts[index];
    this.dropMesh(part);
    part.data = data;
    part.revision = revision;
    const g = new THREE.BufferGeometry();
    g.setAttribute("position", new THREE.BufferAttribute(data.positions, 3));
    g.setAttribute("normal", new THREE.BufferAttribute(data.normals, 3));
    if (data.uvs) g.setAttribute("uv", new THREE.BufferAttribute(data.uvs, 2));
    g.setIndex(new THREE.BufferAttribute(data.indices, 1));
    g.computeBoundingSphere();
    g.computeBoundingBox();
    // Indirect: the BVH must not reorder the index, or triangle t would no longer be the one
    // whose face and chart are data.faces[t] and data.charts[t] (picking and chart colours).
    g.computeBoundsTree({ indirect: true });
    part.geometry = g;
    part.chartColors = data.charts ? chartAttribute(data) : null;
    for (const v of part.variants) {
      // Face colours, else the colour the variant's occurrences inherit.
      v.colors = part.faceColored ? faceAttribute(data, part.faceColors, v.fallback) : null;
      const geometry = v.colors ? shareAttributes(g) : g;
      v.mesh = new THREE.InstancedMesh(geometry, this.shaded, v.nodes.length);
      v.mesh.userData = { part: index };
      v.mesh.frustumCulled = false;
      v.wire = new THREE.InstancedMesh(geometry, this.wire, v.nodes.length);
      v.wire.raycast = () => {};
      v.wire.frustumCulled = false;
      this.root.add(v.mesh, v.wire);
    }
    this.refreshPart(part);
  }

  private dropMesh(part: PartView): void {
    for (const v of part.variants) {
      for (const m of [v.mesh, v.wire]) {
        if (!m) continue;
        this.root.remove(m);
        if (m.geometry !== part.geometry) m.geometry.dispose();
        m.dispose();
      }
      v.mesh = v.wire = null;
    }
    part.geometry?.disposeBoundsTree();
    part.geometry?.dispose();
    part.geometry = null;
  }

  /** Instance matrices, colours, materials and attributes of one part, from the state. */
  private refreshPart(part: PartView): void {
    for (const v of part.variants) {
      if (!v.mesh || !v.wire) continue;
      const g = v.mesh.geometry;
      const colors =
        this.surface === "charts" && part.chartColors
          ? part.chartColors
          : (v.colors ?? whiteAttribute(g));
      g.setAttribute("color", colors);
      v.mesh.material = this.surface === "checker" && part.data?.uvs ? this.checker : this.shaded;
      v.mesh.visible = this.display !== "wire";
      v.wire.visible = this.display !== "shaded";
      const color = new THREE.Color();
      v.nodes.forEach((node, k) => {
        const m = this.hidden.has(node) ? HIDDEN : this.worlds[node];
        v.mesh!.setMatrixAt(k, m);
        v.wire!.setMatrixAt(k, m);
        const base = v.colors || this.surface !== "colors" ? [1, 1, 1] : v.fallback;
        color.setRGB(base[0], base[1], base[2]);
        if (this.selected.has(node)) color.lerp(HIGHLIGHT, 0.6);
        else if (this.hovered === node) color.lerp(HOVER, 0.35);
        v.mesh!.setColorAt(k, color);
      });
      v.mesh.instanceMatrix.needsUpdate = true;
      v.wire.instanceMatrix.needsUpdate = true;
      if (v.mesh.instanceColor) v.mesh.instanceColor.needsUpdate = true;
      v.mesh.computeBoundingSphere();
    }
  }

  private refreshAll(): void {
    this.parts.forEach((p) => this.refreshPart(p));
  }

  setSurface(surface: Surface): void {
    this.surface = surface;
    this.refreshAll();
  }

  setDisplay(display: Display): void {
    this.display = display;
    // Dark edges over shaded faces; light lines when they are all there is to see.
    this.wire.color.set(display === "wire" ? 0xb8c4d4 : 0x1a2230);
    this.wire.opacity = display === "wire" ? 0.8 : 0.55;
    this.refreshAll();
  }

  get modes(): { surface: Surface; display: Display } {
    return { surface: this.surface, display: this.display };
  }

  setState(selected: Set<number>, hidden: Set<number>, hovered: number | null): void {
    const touched = new Set<number>();
    const mark = (nodes: Iterable<number>) => {
      for (const n of nodes) if (this.partOf[n] >= 0) touched.add(this.partOf[n]);
    };
    mark(this.selected);
    mark(selected);
    mark(this.hidden);
    mark(hidden);
    if (this.hovered !== null) mark([this.hovered]);
    if (hovered !== null) mark([hovered]);
    this.selected = new Set(selected);
    this.hidden = new Set(hidden);
    this.hovered = hovered;
    touched.forEach((p) => this.refreshPart(this.parts[p]));
  }

  /** Recolours part `index`'s charts, the ones in `highlight` brighter (for painting). */
  highlightCharts(index: number, highlight: Set<number>): void {
    const part = this.parts[index];
    if (!part.data?.charts) return;
    part.chartColors = chartAttribute(part.data, highlight);
    this.refreshPart(part);
  }

  /** The occurrence, triangle, face and chart under the ray, if any. */
  pick(raycaster: THREE.Raycaster): Hit | null {
    const meshes: THREE.Object3D[] = [];
    for (const p of this.parts)
      for (const v of p.variants) if (v.mesh?.visible) meshes.push(v.mesh);
    raycaster.firstHitOnly = true;
    for (const hit of raycaster.intersectObjects(meshes, false)) {
      const mesh = hit.object as THREE.InstancedMesh;
      const part = this.parts[mesh.userData.part as number];
      const variant = part.variants.find((v) => v.mesh === mesh);
      if (!variant || hit.instanceId === undefined || hit.faceIndex == null || !part.data) continue;
      const node = variant.nodes[hit.instanceId];
      if (this.hidden.has(node)) continue;
      const t = hit.faceIndex;
      return {
        node,
        part: part.index,
        triangle: t,
        face: part.data.faces[t],
        chart: part.data.charts ? part.data.charts[t] : null,
        point: hit.point,
      };
    }
    return null;
  }

  /** World bounds of `nodes` (all visible occurrences when empty). */
  bounds(nodes?: Iterable<number>): THREE.Box3 {
    const box = new THREE.Box3();
    const list = nodes ? [...nodes] : this.occurrences.filter((n) => !this.hidden.has(n));
    this.root.updateMatrixWorld(true);
    const leaves = new Set<number>();
    for (const n of list) {
      if (this.partOf[n] >= 0) leaves.add(n);
      else
        this.partOf.forEach((_, i) => this.isUnder(i, n) && this.partOf[i] >= 0 && leaves.add(i));
    }
    for (const n of leaves) {
      const g = this.parts[this.partOf[n]].geometry;
      if (!g?.boundingBox) continue;
      const m = this.root.matrixWorld.clone().multiply(this.worlds[n]);
      box.union(g.boundingBox.clone().applyMatrix4(m));
    }
    return box;
  }

  private isUnder(node: number, ancestor: number): boolean {
    let at = this.scene.nodes[node]?.parent ?? -1;
    while (at >= 0) {
      if (at === ancestor) return true;
      at = this.scene.nodes[at].parent;
    }
    return false;
  }

  /** Vertex normals as short lines on `nodes` (at most `budget` of them in all). */
  showNormals(nodes: number[], budget = 400_000): number {
    this.hideNormals();
    const group = new THREE.Group();
    let shown = 0;
    const material = new THREE.LineBasicMaterial({ color: 0xff7a00 });
    for (const node of nodes) {
      const part = this.parts[this.partOf[node]];
      const data = part?.data;
      if (!data || !part.geometry?.boundingSphere) continue;
      const n = data.positions.length / 3;
      if (shown + n > budget) break;
      const len = part.geometry.boundingSphere.radius * 0.04;
      const lines = new Float32Array(n * 6);
      for (let i = 0; i < n; i++) {
        for (let k = 0; k < 3; k++) {
          lines[i * 6 + k] = data.positions[i * 3 + k];
          lines[i * 6 + 3 + k] = data.positions[i * 3 + k] + data.normals[i * 3 + k] * len;
        }
      }
      const g = new THREE.BufferGeometry();
      g.setAttribute("position", new THREE.BufferAttribute(lines, 3));
      const seg = new THREE.LineSegments(g, material);
      seg.matrixAutoUpdate = false;
      seg.matrix.copy(this.worlds[node]);
      group.add(seg);
      shown += n;
    }
    this.normals = group;
    this.root.add(group);
    return shown;
  }

  hideNormals(): void {
    if (!this.normals) return;
    this.root.remove(this.normals);
    this.normals.traverse((o) => {
      if (o instanceof THREE.LineSegments) o.geometry.dispose();
    });
    this.normals = null;
  }

  get showingNormals(): boolean {
    return this.normals !== null;
  }

  /** Bytes of mesh data the page holds. */
  get meshBytes(): number {
    return this.parts.reduce((s, p) => s + (p.data?.bytes ?? 0), 0);
  }

  dispose(): void {
    this.hideNormals();
    this.parts.forEach((p) => this.dropMesh(p));
    this.shaded.dispose();
    this.checker.dispose();
    this.wire.dispose();
  }
}

/** A geometry with `g`'s attributes shared (not copied), for its own colour attribute. */
function shareAttributes(g: THREE.BufferGeometry): THREE.BufferGeometry {
  const out = new THREE.BufferGeometry();
  for (const name of ["position", "normal", "uv"]) {
    const a = g.getAttribute(name);
    if (a) out.setAttribute(name, a);
  }
  out.setIndex(g.getIndex());
  out.boundingSphere = g.boundingSphere;
  out.boundingBox = g.boundingBox;
  out.boundsTree = g.boundsTree;
  return out;
}

const whites = new WeakMap<THREE.BufferGeometry, THREE.BufferAttribute>();
function whiteAttribute(g: THREE.BufferGeometry): THREE.BufferAttribute {
  let a = whites.get(g);
  if (!a) {
    const n = g.getAttribute("position").count;
    a = new THREE.BufferAttribute(new Float32Array(n * 3).fill(1), 3);
    whites.set(g, a);
  }
  return a;
}

/** Per vertex, its triangle's face colour (or `fallback`). */
function faceAttribute(
  data: MeshData,
  faceColors: (Rgb | null)[],
  fallback: Rgb,
): THREE.BufferAttribute {
  const colors = new Float32Array(data.positions.length);
  const t = data.faces.length;
  for (let i = 0; i < t; i++) {
    const c = faceColors[data.faces[i]] ?? fallback;
    for (let k = 0; k < 3; k++) {
      const v = data.indices[i * 3 + k];
      colors[v * 3] = c[0];
      colors[v * 3 + 1] = c[1];
      colors[v * 3 + 2] = c[2];
    }
  }
  return new THREE.BufferAttribute(colors, 3);
}

/** Per vertex, its chart's colour; charts in `highlight` bright, the others dimmed if any are. */
function chartAttribute(data: MeshData, highlight?: Set<number>): THREE.BufferAttribute {
  const colors = new Float32Array(data.positions.length);
  const charts = data.charts!;
  const dim = highlight && highlight.size > 0;
  for (let i = 0; i < charts.length; i++) {
    const id = charts[i];
    let c = chartColor(id);
    if (dim) c = highlight.has(id) ? [1.0, 0.85, 0.2] : [c[0] * 0.35, c[1] * 0.35, c[2] * 0.35];
    for (let k = 0; k < 3; k++) {
      const v = data.indices[i * 3 + k];
      colors[v * 3] = c[0];
      colors[v * 3 + 1] = c[1];
      colors[v * 3 + 2] = c[2];
    }
  }
  return new THREE.BufferAttribute(colors, 3);
}

/** A UV checker: 16×16 squares with a finer grid, so that density and stretch show. */
function checkerTexture(): THREE.Texture {
  const size = 512;
  const canvas = document.createElement("canvas");
  canvas.width = canvas.height = size;
  const ctx = canvas.getContext("2d")!;
  const n = 16;
  const s = size / n;
  for (let y = 0; y < n; y++) {
    for (let x = 0; x < n; x++) {
      ctx.fillStyle = (x + y) % 2 === 0 ? "#e8e8e8" : "#3a6ea5";
      ctx.fillRect(x * s, y * s, s, s);
    }
  }
  ctx.strokeStyle = "rgba(255,80,0,0.8)";
  ctx.lineWidth = 2;
  ctx.strokeRect(1, 1, size - 2, size - 2);
  const t = new THREE.CanvasTexture(canvas);
  t.colorSpace = THREE.SRGBColorSpace;
  t.wrapS = t.wrapT = THREE.RepeatWrapping;
  t.anisotropy = 4;
  return t;
}
