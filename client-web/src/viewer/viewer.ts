// The 3D view: renderer, camera and orbit controls, lights, a ground grid, picking, framing.
// It draws an Assembly and knows nothing of the page around it.

import * as THREE from "three";
import { OrbitControls } from "three/examples/jsm/controls/OrbitControls.js";
import type { Assembly, Hit } from "./assembly.js";

export class Viewer {
  readonly renderer: THREE.WebGLRenderer;
  readonly camera = new THREE.PerspectiveCamera(40, 1, 0.001, 1e5);
  readonly controls: OrbitControls;
  private readonly scene = new THREE.Scene();
  private readonly grid = new THREE.Group();
  private assembly: Assembly | null = null;
  private pending = false;
  private readonly raycaster = new THREE.Raycaster();
  /** Called after each frame drawn. */
  onFrame: () => void = () => {};

  constructor(private readonly canvas: HTMLCanvasElement) {
    this.renderer = new THREE.WebGLRenderer({
      canvas,
      antialias: true,
      preserveDrawingBuffer: true,
    });
    this.renderer.setPixelRatio(Math.min(window.devicePixelRatio, 2));
    this.renderer.setClearColor(0x202530);
    this.scene.add(new THREE.HemisphereLight(0xffffff, 0x404050, 1.6));
    const sun = new THREE.DirectionalLight(0xffffff, 1.6);
    sun.position.set(0.5, 1, 0.8);
    this.camera.add(sun);
    this.scene.add(this.camera, this.grid);
    this.controls = new OrbitControls(this.camera, canvas);
    this.controls.enableDamping = false;
    this.controls.screenSpacePanning = true;
    this.controls.addEventListener("change", () => this.requestRender());
    new ResizeObserver(() => this.resize()).observe(canvas);
    this.resize();
  }

  private resize(): void {
    const { clientWidth: w, clientHeight: h } = this.canvas;
    if (w === 0 || h === 0) return;
    this.renderer.setSize(w, h, false);
    this.camera.aspect = w / h;
    this.camera.updateProjectionMatrix();
    this.requestRender();
  }

  /** Shows `assembly` (replacing any other) and frames it. */
  show(assembly: Assembly): void {
    if (this.assembly) {
      this.scene.remove(this.assembly.root);
      this.assembly.dispose();
    }
    this.assembly = assembly;
    this.scene.add(assembly.root);
    this.requestRender();
  }

  /** Draws on the next animation frame (once, however often asked). */
  requestRender(): void {
    if (this.pending) return;
    this.pending = true;
    requestAnimationFrame(() => {
      this.pending = false;
      this.renderer.render(this.scene, this.camera);
      this.onFrame();
    });
  }

  /** Draws now (for measurements and tests). */
  renderNow(): void {
    this.renderer.render(this.scene, this.camera);
  }

  /** A ground grid under `box`, its spacing a round number near a tenth of the model. */
  updateGrid(box: THREE.Box3): void {
    this.grid.clear();
    if (box.isEmpty()) return;
    const size = box.getSize(new THREE.Vector3());
    const extent = Math.max(size.x, size.z) * 2;
    const step = Math.pow(10, Math.floor(Math.log10(Math.max(extent / 10, 1e-6))));
    const divisions = Math.min(200, Math.ceil(extent / step));
    const grid = new THREE.GridHelper(divisions * step, divisions, 0x56606e, 0x343b47);
    const center = box.getCenter(new THREE.Vector3());
    grid.position.set(center.x, box.min.y, center.z);
    this.grid.add(grid);
    this.requestRender();
  }

  /** Points the camera at `box` from where it looks now, close enough to fill the view. */
  frame(box: THREE.Box3): void {
    if (box.isEmpty()) return;
    const sphere = box.getBoundingSphere(new THREE.Sphere());
    // The narrower of the two angles of view: a tall, narrow view must fit the model across.
    const vertical = (this.camera.fov * Math.PI) / 180;
    const horizontal = 2 * Math.atan(Math.tan(vertical / 2) * this.camera.aspect);
    const fov = Math.min(vertical, horizontal);
    const distance = Math.max(sphere.radius, 1e-6) / Math.sin(fov / 2);
    const direction = this.camera.position.clone().sub(this.controls.target);
    if (direction.lengthSq() < 1e-12) direction.set(1, 0.8, 1.2);
    direction.normalize();
    this.controls.target.copy(sphere.center);
    this.camera.position.copy(sphere.center).addScaledVector(direction, distance * 1.05);
    this.camera.near = distance / 1000;
    this.camera.far = distance * 100;
    this.camera.updateProjectionMatrix();
    this.controls.update();
    this.requestRender();
  }

  /** What is under the pointer at client coordinates (x, y). */
  pick(x: number, y: number): Hit | null {
    if (!this.assembly) return null;
    const r = this.canvas.getBoundingClientRect();
    const ndc = new THREE.Vector2(
      ((x - r.left) / r.width) * 2 - 1,
      -((y - r.top) / r.height) * 2 + 1,
    );
    // The camera may have moved since the last frame (a fit, a focus): use where it is now.
    this.camera.updateMatrixWorld();
    this.raycaster.setFromCamera(ndc, this.camera);
    return this.assembly.pick(this.raycaster);
  }

  /** Draws `frames` frames around the target (one turn), waiting for each to finish on the
   *  GPU; the time of each in ms. The camera ends where it began. */
  orbitFrameTimes(frames: number): number[] {
    const gl = this.renderer.getContext();
    const start = this.camera.position.clone();
    const target = this.controls.target;
    const offset = start.clone().sub(target);
    const pixel = new Uint8Array(4);
    const times: number[] = [];
    for (let i = 1; i <= frames; i++) {
      const t0 = performance.now();
      const turned = offset
        .clone()
        .applyAxisAngle(new THREE.Vector3(0, 1, 0), (i / frames) * 2 * Math.PI);
      this.camera.position.copy(target).add(turned);
      this.camera.lookAt(target);
      this.renderer.render(this.scene, this.camera);
      // A one-pixel read waits for the frame to be drawn.
      gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, pixel);
      times.push(performance.now() - t0);
    }
    this.camera.position.copy(start);
    this.controls.update();
    this.requestRender();
    return times;
  }

  /** Draw calls of the last frame. */
  get drawCalls(): number {
    return this.renderer.info.render.calls;
  }

  /** Distinct colours (quantized) and the share of pixels that are not background, in the
   *  frame drawn now without the grid: a canvas that shows no model shows here. */
  pixelStats(): { distinct: number; covered: number } {
    this.grid.visible = false;
    this.renderNow();
    const gl = this.renderer.getContext();
    const w = gl.drawingBufferWidth;
    const h = gl.drawingBufferHeight;
    const px = new Uint8Array(w * h * 4);
    gl.readPixels(0, 0, w, h, gl.RGBA, gl.UNSIGNED_BYTE, px);
    const seen = new Set<number>();
    let covered = 0;
    const bg = [0x20, 0x25, 0x30];
    for (let i = 0; i < px.length; i += 16) {
      const [r, g, b] = [px[i], px[i + 1], px[i + 2]];
      seen.add(((r >> 3) << 10) | ((g >> 3) << 5) | (b >> 3));
      if (Math.abs(r - bg[0]) + Math.abs(g - bg[1]) + Math.abs(b - bg[2]) > 24) covered++;
    }
    this.grid.visible = true;
    this.renderNow();
    return { distinct: seen.size, covered: covered / (px.length / 16) };
  }
}
