//! The rectangle packer: each chart's tightest rectangle, grown by the padding, placed
//! bottom-left on a skyline, upright or turned a quarter, whichever ends lower.

use super::{Oriented, Packer, Packing};
use glam::DVec2;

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

/// The five classic skyline orders (by short side, area, long side, perimeter, height), each
/// largest first.
fn orders(oriented: &[Oriented]) -> Vec<Vec<usize>> {
    let keys: [fn(&Oriented) -> f64; 5] = [
        |o| o.size[0].min(o.size[1]),
        |o| o.size[0] * o.size[1],
        |o| o.size[0].max(o.size[1]),
        |o| o.size[0] + o.size[1],
        |o| o.size[1],
    ];
    keys.iter()
        .map(|key| {
            let mut order: Vec<usize> = (0..oriented.len()).collect();
            order.sort_by(|&a, &b| {
                key(&oriented[b])
                    .total_cmp(&key(&oriented[a]))
                    .then(a.cmp(&b))
            });
            order
        })
        .collect()
}

fn packing(
    oriented: &[Oriented],
    spots: &Spots,
    scale: f64,
    resolution: u32,
    padding: u32,
) -> Packing {
    let p = padding as f64;
    let placements = oriented
        .iter()
        .zip(spots)
        .map(|(o, &(x, y, turn))| {
            o.placement(
                u32::from(turn),
                scale,
                DVec2::new(x as f64 + p, y as f64 + p),
                resolution,
            )
        })
        .collect();
    Packing {
        resolution,
        texels_per_unit: scale,
        placements,
        packer: Packer::Skyline,
    }
}

/// At `scale` texels per unit, in the smallest power-of-two atlas from 64 to 16384 that holds
/// every chart; `None` if none does.
pub(super) fn pack_at(oriented: &[Oriented], scale: f64, padding: u32) -> Option<Packing> {
    let order = orders(oriented).swap_remove(0);
    let mut r = 64u32;
    loop {
        if let Some(spots) = try_pack(oriented, &order, scale, r, padding) {
            return Some(packing(oriented, &spots, scale, r, padding));
        }
        if r >= 16384 {
            return None;
        }
        r *= 2;
    }
}

/// In a `resolution`² atlas, at the largest scale at which one of the orders fits (a binary
/// search per order); `None` if the charts have no area.
pub(super) fn pack_fitted(oriented: &[Oriented], resolution: u32, padding: u32) -> Option<Packing> {
    let area: f64 = oriented.iter().map(|o| o.size[0] * o.size[1]).sum();
    if area <= 0.0 {
        return None;
    }
    let mut best: Option<(f64, Spots)> = None;
    for order in &orders(oriented) {
        let mut hi = resolution as f64 / area.sqrt();
        let mut lo = best.as_ref().map_or(0.0, |b| b.0);
        for step in 0..30 {
            let mid = if step == 0 { hi } else { (lo + hi) / 2.0 };
            match try_pack(oriented, order, mid, resolution, padding) {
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
    Some(packing(oriented, &spots, scale, resolution, padding))
}
