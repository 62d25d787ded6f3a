//! Packing charts into the unit square at one texel density.
//!
//! Each chart is turned to the orientation of its smallest bounding rectangle (one of its
//! convex hull's edge directions, the rotating-calipers fact), then rectangles of
//! `size × scale + 2 × padding` texels are placed bottom-left on a skyline, each tried upright
//! and turned a quarter. A binary search finds the largest scale at which everything fits, so
//! all charts of a part share one texel density. Rectangles never overlap, so neither do
//! charts, and the padding around each is respected by construction.

use super::geom::convex_hull;
use glam::DVec2;

/// Where one chart goes: uv' = (R · (uv − pivot) + offset) / resolution, with R a rotation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Placement {
    cos: f64,
    sin: f64,
    pivot: DVec2,
    /// Texels.
    offset: DVec2,
    /// Texels per model unit.
    scale: f64,
    resolution: f64,
}

impl Placement {
    /// The atlas coordinates, in [0, 1]², of a chart point.
    pub fn apply(&self, p: DVec2) -> DVec2 {
        let turned = DVec2::new(self.cos, self.sin).rotate(p - self.pivot);
        (turned * self.scale + self.offset) / self.resolution
    }
}

/// The result of packing.
#[derive(Debug, Clone, PartialEq)]
pub struct Packing {
    /// Atlas width and height, texels.
    pub resolution: u32,
    /// Texels per model unit, the same for every chart.
    pub texels_per_unit: f64,
    /// One per chart, in the order given.
    pub placements: Vec<Placement>,
}

/// A chart turned to its tightest rectangle.
struct Oriented {
    cos: f64,
    sin: f64,
    /// The rectangle's lower corner in the turned frame, and its size.
    min: [f64; 2],
    size: [f64; 2],
}

fn orient(points: &[DVec2]) -> Oriented {
    let hull = convex_hull(points);
    let mut best = Oriented {
        cos: 1.0,
        sin: 0.0,
        min: [0.0; 2],
        size: [0.0; 2],
    };
    let mut best_area = f64::INFINITY;
    let n = hull.len();
    let mut directions: Vec<(f64, f64)> = vec![(1.0, 0.0)];
    for i in 0..n {
        let a = hull[i];
        let b = hull[(i + 1) % n];
        let (dx, dy) = (b.x - a.x, b.y - a.y);
        let len = (dx * dx + dy * dy).sqrt();
        if len > 0.0 {
            // Turn by minus the edge's angle, so the edge lies along x.
            directions.push((dx / len, -dy / len));
        }
    }
    for (cos, sin) in directions {
        let mut lo = [f64::INFINITY; 2];
        let mut hi = [f64::NEG_INFINITY; 2];
        for p in &hull {
            let r = [cos * p.x - sin * p.y, sin * p.x + cos * p.y];
            for k in 0..2 {
                lo[k] = lo[k].min(r[k]);
                hi[k] = hi[k].max(r[k]);
            }
        }
        let size = [hi[0] - lo[0], hi[1] - lo[1]];
        let area = size[0] * size[1];
        if area < best_area * (1.0 - 1e-9) {
            best_area = area;
            best = Oriented {
                cos,
                sin,
                min: lo,
                size,
            };
        }
    }
    if !best.size[0].is_finite() {
        best.size = [0.0; 2];
        best.min = [0.0; 2];
    }
    best
}

/// How elongated a chart's layout is: the long side of its tightest rectangle over the short
/// side (1 for a square; infinite for a segment).
pub(super) fn aspect(points: &[DVec2]) -> f64 {
    let o = orient(points);
    let (long, short) = (o.size[0].max(o.size[1]), o.size[0].min(o.size[1]));
    if short > 0.0 {
        long / short
    } else {
        f64::INFINITY
    }
}

/// A skyline: segments (x, y, width) covering the atlas width left to right.
struct Skyline {
    width: u32,
    height: u32,
    segments: Vec<(u32, u32, u32)>,
}

impl Skyline {
    fn new(width: u32, height: u32) -> Skyline {
        Skyline {
            width,
            height,
            segments: vec![(0, 0, width)],
        }
    }

    /// The lowest top (then leftmost) position for a w × h rectangle: (x, y).
    fn find(&self, w: u32, h: u32) -> Option<(u32, u32)> {
        // Larger than the atlas: nowhere (and the sums below stay within u32).
        if w > self.width || h > self.height {
            return None;
        }
        let mut best: Option<(u32, u32, u32)> = None; // (top, x, y)
        for i in 0..self.segments.len() {
            let x = self.segments[i].0;
            if x + w > self.width {
                break;
            }
            let mut y = 0;
            let mut covered = 0;
            for s in &self.segments[i..] {
                if covered >= w {
                    break;
                }
                y = y.max(s.1);
                covered = s.0 + s.2 - x;
            }
            if y + h > self.height {
                continue;
            }
            if best.is_none_or(|(top, bx, _)| (y + h, x) < (top, bx)) {
                best = Some((y + h, x, y));
            }
        }
        best.map(|(_, x, y)| (x, y))
    }

    fn place(&mut self, x: u32, y: u32, w: u32, h: u32) {
        let end = x + w;
        let mut next = Vec::with_capacity(self.segments.len() + 2);
        let mut inserted = false;
        for &(sx, sy, sw) in &self.segments {
            let se = sx + sw;
            if se <= x {
                next.push((sx, sy, sw));
                continue;
            }
            if sx >= end {
                if !inserted {
                    next.push((x, y + h, w));
                    inserted = true;
                }
                next.push((sx, sy, sw));
                continue;
            }
            if sx < x {
                next.push((sx, sy, x - sx));
            }
            if !inserted {
                next.push((x, y + h, w));
                inserted = true;
            }
            if se > end {
                next.push((end, sy, se - end));
            }
        }
        if !inserted {
            next.push((x, y + h, w));
        }
        // Merge neighbours of equal height.
        let mut merged: Vec<(u32, u32, u32)> = Vec::with_capacity(next.len());
        for s in next {
            match merged.last_mut() {
                Some(l) if l.1 == s.1 && l.0 + l.2 == s.0 => l.2 += s.2,
                _ => merged.push(s),
            }
        }
        self.segments = merged;
    }
}

/// Where each chart's rectangle went: texel position, and whether it was turned a quarter.
type Spots = Vec<(u32, u32, bool)>;

/// Packs at `scale` texels per unit; `None` if it does not fit.
fn try_pack(
    charts: &[Oriented],
    order: &[usize],
    scale: f64,
    resolution: u32,
    padding: u32,
) -> Option<Spots> {
    let mut sky = Skyline::new(resolution, resolution);
    let mut spots = vec![(0, 0, false); charts.len()];
    for &i in order {
        let c = &charts[i];
        // Saturating: a chart of damaged geometry can be wider than any atlas (the cast
        // saturates at u32::MAX); it then fits nowhere, and packing says so.
        let w = ((c.size[0] * scale).ceil() as u32).saturating_add(2 * padding);
        let h = ((c.size[1] * scale).ceil() as u32).saturating_add(2 * padding);
        let upright = sky.find(w, h).map(|(x, y)| (y + h, x, y, false));
        let turned = sky.find(h, w).map(|(x, y)| (y + w, x, y, true));
        let choice = match (upright, turned) {
            (Some(a), Some(b)) => Some(if b.0 < a.0 { b } else { a }),
            (a, b) => a.or(b),
        }?;
        let (_, x, y, turn) = choice;
        if turn {
            sky.place(x, y, h, w);
        } else {
            sky.place(x, y, w, h);
        }
        spots[i] = (x, y, turn);
    }
    Some(spots)
}

/// Packs `charts` (each a chart's points, model units) into a `resolution`² atlas with
/// `padding` texels around every chart; with `texels_per_unit`, at that density in the
/// smallest power-of-two atlas (up to 16384) that holds it. `None` when nothing fits.
pub fn pack(
    charts: &[Vec<DVec2>],
    resolution: u32,
    padding: u32,
    texels_per_unit: Option<f64>,
) -> Option<Packing> {
    let oriented: Vec<Oriented> = charts.iter().map(|c| orient(c)).collect();
    // Skyline packing depends on the order; five classic ones are tried and the densest kept.
    let orders: Vec<Vec<usize>> = [
        |o: &Oriented| o.size[0].min(o.size[1]),
        |o: &Oriented| o.size[0] * o.size[1],
        |o: &Oriented| o.size[0].max(o.size[1]),
        |o: &Oriented| o.size[0] + o.size[1],
        |o: &Oriented| o.size[1],
    ]
    .iter()
    .map(|key| {
        let mut order: Vec<usize> = (0..charts.len()).collect();
        order.sort_by(|&a, &b| {
            key(&oriented[b])
                .total_cmp(&key(&oriented[a]))
                .then(a.cmp(&b))
        });
        order
    })
    .collect();
    let area: f64 = oriented.iter().map(|o| o.size[0] * o.size[1]).sum();
    let (resolution, scale, spots) = match texels_per_unit {
        Some(scale) => {
            let mut r = 64u32;
            loop {
                if let Some(s) = try_pack(&oriented, &orders[0], scale, r, padding) {
                    break (r, scale, s);
                }
                if r >= 16384 {
                    return None;
                }
                r *= 2;
            }
        }
        None => {
            if area <= 0.0 {
                return None;
            }
            let mut best: Option<(f64, Spots)> = None;
            for order in &orders {
                let mut hi = resolution as f64 / area.sqrt();
                let mut lo = best.as_ref().map_or(0.0, |b| b.0);
                for step in 0..30 {
                    let mid = if step == 0 { hi } else { (lo + hi) / 2.0 };
                    match try_pack(&oriented, order, mid, resolution, padding) {
                        Some(s) => {
                            if best.as_ref().is_none_or(|b| mid > b.0) {
                                best = Some((mid, s));
                            }
                            lo = mid;
                        }
                        None => hi = mid,
                    }
                    if lo > 0.0 && hi - lo < 1e-3 * hi {
                        break;
                    }
                }
            }
            let (scale, spots) = best?;
            (resolution, scale, spots)
        }
    };
    let placements = oriented
        .iter()
        .zip(&spots)
        .map(|(o, &(x, y, turn))| {
            // Turning a quarter maps (a, b) to (−b, a); shift so the rectangle starts at 0.
            let (cos, sin, min) = if turn {
                (-o.sin, o.cos, [-(o.min[1] + o.size[1]), o.min[0]])
            } else {
                (o.cos, o.sin, o.min)
            };
            let p = padding as f64;
            Placement {
                cos,
                sin,
                pivot: DVec2::ZERO,
                offset: DVec2::new(x as f64 + p - min[0] * scale, y as f64 + p - min[1] * scale),
                scale,
                resolution: resolution as f64,
            }
        })
        .collect();
    Some(Packing {
        resolution,
        texels_per_unit: scale,
        placements,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square(x: f64, y: f64, s: f64) -> Vec<DVec2> {
        [[x, y], [x + s, y], [x + s, y + s], [x, y + s]]
            .map(DVec2::from)
            .to_vec()
    }

    #[test]
    fn charts_land_inside_the_atlas_without_overlap() {
        let charts: Vec<_> = (0..30)
            .map(|i| square(i as f64 * 10.0, -5.0, 1.0 + (i % 7) as f64))
            .collect();
        let p = pack(&charts, 512, 4, None).unwrap();
        let boxes: Vec<([f64; 2], [f64; 2])> = charts
            .iter()
            .zip(&p.placements)
            .map(|(c, pl)| {
                let pts: Vec<[f64; 2]> = c.iter().map(|&q| pl.apply(q).to_array()).collect();
                let lo = [
                    pts.iter().map(|q| q[0]).fold(f64::MAX, f64::min),
                    pts.iter().map(|q| q[1]).fold(f64::MAX, f64::min),
                ];
                let hi = [
                    pts.iter().map(|q| q[0]).fold(f64::MIN, f64::max),
                    pts.iter().map(|q| q[1]).fold(f64::MIN, f64::max),
                ];
                (lo, hi)
            })
            .collect();
        let pad = 4.0 / 512.0;
        for (i, a) in boxes.iter().enumerate() {
            assert!(
                a.0[0] >= pad - 1e-9
                    && a.0[1] >= pad - 1e-9
                    && a.1[0] <= 1.0 - pad + 1e-9
                    && a.1[1] <= 1.0 - pad + 1e-9,
                "{a:?}"
            );
            for b in &boxes[i + 1..] {
                let apart_x =
                    a.1[0] + 2.0 * pad <= b.0[0] + 1e-9 || b.1[0] + 2.0 * pad <= a.0[0] + 1e-9;
                let apart_y =
                    a.1[1] + 2.0 * pad <= b.0[1] + 1e-9 || b.1[1] + 2.0 * pad <= a.0[1] + 1e-9;
                assert!(apart_x || apart_y, "{a:?} {b:?}");
            }
        }
        // Squares pack well: at least half the atlas is used.
        let used: f64 = boxes
            .iter()
            .map(|(lo, hi)| (hi[0] - lo[0]) * (hi[1] - lo[1]))
            .sum();
        assert!(used > 0.5, "{used}");
    }

    #[test]
    fn a_fixed_density_picks_the_atlas_size() {
        let charts = vec![square(0.0, 0.0, 10.0)];
        let p = pack(&charts, 0, 2, Some(20.0)).unwrap();
        assert_eq!(p.resolution, 256);
        assert_eq!(p.texels_per_unit, 20.0);
    }
}
