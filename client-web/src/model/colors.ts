// Colours as cadmesh resolves them (a face's colour wins over its part's, which wins over the
// nearest coloured occurrence above it; light grey otherwise), and a colour per UV chart.

export type Rgb = [number, number, number];

/** Light grey, for faces no colour reaches (what the exporters write). */
export const DEFAULT_GREY: Rgb = [0.8, 0.8, 0.8];

/** sRGB component → linear (IEC 61966-2-1), what the renderer expects of vertex colours. */
export function srgbToLinear(c: number): number {
  return c <= 0.04045 ? c / 12.92 : Math.pow((c + 0.055) / 1.055, 2.4);
}

export function linear(srgba: readonly number[]): Rgb {
  return [
    srgbToLinear(srgba[0] ?? 0.8),
    srgbToLinear(srgba[1] ?? 0.8),
    srgbToLinear(srgba[2] ?? 0.8),
  ];
}

/** The material an occurrence hands to its part's uncoloured faces: its own or an ancestor's. */
export function inheritedMaterial(
  nodes: readonly { parent: number; material: number }[],
  index: number,
): number {
  let at = index;
  const seen = new Set<number>();
  while (at >= 0 && at < nodes.length && !seen.has(at)) {
    seen.add(at);
    if (nodes[at].material >= 0) return nodes[at].material;
    at = nodes[at].parent;
  }
  return -1;
}

/** A distinct, stable colour for chart `id` (golden-ratio hues). */
export function chartColor(id: number): Rgb {
  const h = (id * 0.618033988749895) % 1;
  const s = 0.55;
  const l = 0.55 + 0.15 * ((id * 7) % 3) * 0.5;
  const k = (n: number) => (n + h * 12) % 12;
  const a = s * Math.min(l, 1 - l);
  const f = (n: number) => l - a * Math.max(-1, Math.min(k(n) - 3, 9 - k(n), 1));
  return [srgbToLinear(f(0)), srgbToLinear(f(8)), srgbToLinear(f(4))];
}
