// A part's UV atlas in 2D: its triangles filled with their chart's colour, chart outlines, the
// charts being painted (or selected) bright; a click names the chart under it.

import type { MeshData } from "../model/payload.js";
import { chartColor } from "../model/colors.js";

const toCss = (c: [number, number, number], alpha = 1) =>
  `rgba(${c.map((v) => Math.round(Math.pow(v, 1 / 2.2) * 255)).join(",")},${alpha})`;

export class AtlasView {
  private data: MeshData | null = null;
  private highlight = new Set<number>();
  /** Called with the chart clicked (or null for empty space). */
  onPick: (chart: number | null, add: boolean) => void = () => {};

  constructor(private readonly canvas: HTMLCanvasElement) {
    canvas.addEventListener("click", (e) => {
      const r = canvas.getBoundingClientRect();
      const u = (e.clientX - r.left) / r.width;
      const v = 1 - (e.clientY - r.top) / r.height;
      this.onPick(this.chartAt(u, v), e.shiftKey || e.ctrlKey || e.metaKey);
    });
    new ResizeObserver(() => this.draw()).observe(canvas);
  }

  show(data: MeshData | null, highlight: Set<number>): void {
    this.data = data;
    this.highlight = highlight;
    this.draw();
  }

  /** The chart whose triangle holds (u, v), if any. O(triangles). */
  chartAt(u: number, v: number): number | null {
    const d = this.data;
    if (!d?.uvs || !d.charts) return null;
    const uv = d.uvs;
    for (let t = 0; t < d.charts.length; t++) {
      const [a, b, c] = [d.indices[t * 3], d.indices[t * 3 + 1], d.indices[t * 3 + 2]];
      if (
        inside(u, v, uv[a * 2], uv[a * 2 + 1], uv[b * 2], uv[b * 2 + 1], uv[c * 2], uv[c * 2 + 1])
      ) {
        return d.charts[t];
      }
    }
    return null;
  }

  draw(): void {
    const canvas = this.canvas;
    const size = Math.max(
      64,
      Math.min(canvas.clientWidth, canvas.clientHeight || canvas.clientWidth),
    );
    const ratio = Math.min(window.devicePixelRatio || 1, 2);
    canvas.width = canvas.height = Math.round(size * ratio);
    const ctx = canvas.getContext("2d");
    if (!ctx) return;
    const s = canvas.width;
    ctx.fillStyle = "#15181e";
    ctx.fillRect(0, 0, s, s);
    ctx.strokeStyle = "#3a4150";
    ctx.strokeRect(0.5, 0.5, s - 1, s - 1);
    const d = this.data;
    if (!d) return;
    if (!d.uvs || !d.charts) {
      ctx.fillStyle = "#8a93a3";
      ctx.font = `${12 * ratio}px sans-serif`;
      ctx.fillText("no UVs for this part", 10 * ratio, 20 * ratio);
      return;
    }
    const uv = d.uvs;
    const dim = this.highlight.size > 0;
    for (let t = 0; t < d.charts.length; t++) {
      const id = d.charts[t];
      const c = chartColor(id);
      ctx.fillStyle = dim && !this.highlight.has(id) ? toCss(c, 0.35) : dim ? "#ffd833" : toCss(c);
      ctx.beginPath();
      for (let k = 0; k < 3; k++) {
        const i = d.indices[t * 3 + k];
        const x = uv[i * 2] * s;
        const y = (1 - uv[i * 2 + 1]) * s;
        if (k === 0) ctx.moveTo(x, y);
        else ctx.lineTo(x, y);
      }
      ctx.closePath();
      ctx.fill();
    }
  }
}

function inside(
  px: number,
  py: number,
  ax: number,
  ay: number,
  bx: number,
  by: number,
  cx: number,
  cy: number,
): boolean {
  const d1 = (px - bx) * (ay - by) - (ax - bx) * (py - by);
  const d2 = (px - cx) * (by - cy) - (bx - cx) * (py - cy);
  const d3 = (px - ax) * (cy - ay) - (cx - ax) * (py - ay);
  const neg = d1 < 0 || d2 < 0 || d3 < 0;
  const pos = d1 > 0 || d2 > 0 || d3 > 0;
  return !(neg && pos);
}
