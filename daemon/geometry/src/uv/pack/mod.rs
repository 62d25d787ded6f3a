//! Packing charts into the unit square at one texel density.
//!
//! Every chart is first turned to the orientation of its smallest bounding rectangle (one of
//! its convex hull's edge directions, the rotating-calipers fact). Two packers then run:
//! - [`skyline`] places each chart's rectangle, `size × scale + 2 × padding` texels, bottom-left
//!   on a skyline; five orders are tried and a binary search finds the largest scale at which
//!   everything fits. Fast, and the scale it finds is the floor for the next step.
//! - [`bitmap`] places each chart's rasterized shape, grown by the padding, at the lowest free
//!   spot of an occupancy bitmap, in four quarter turns: small charts fall into the holes of
//!   rings, the gaps of frames and the corners beside round charts, which no rectangle can use.
//!   It searches the scale upwards from the skyline's.
//!
//! The densest result wins. Either way all charts of a part share one texel density, and no two
//! charts come closer than twice the padding: rectangles by construction, shapes because the
//! bitmap holds every texel a chart touches, grown by the padding.

mod bitmap;
mod skyline;
mod texels;

use super::geom::convex_hull;
use glam::DVec2;

/// One chart to pack: its layout (model units) and its triangles over those points.
#[derive(Debug, Clone, Copy)]
pub struct ChartShape<'a> {
    pub points: &'a [DVec2],
    pub triangles: &'a [[u32; 3]],
}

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
    /// Which packer made it (for the profile).
    pub packer: Packer,
}

/// The packer whose result was kept.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Packer {
    Skyline,
    Bitmap,
}

/// A chart turned to its tightest rectangle.
#[derive(Debug, Clone, Copy)]
struct Oriented {
    cos: f64,
    sin: f64,
    /// The rectangle's lower corner in the turned frame, and its size.
    min: [f64; 2],
    size: [f64; 2],
}

impl Oriented {
    /// A point of the chart in the turned frame, relative to the rectangle's lower corner.
    fn local(&self, p: DVec2) -> DVec2 {
        DVec2::new(
            self.cos * p.x - self.sin * p.y - self.min[0],
            self.sin * p.x + self.cos * p.y - self.min[1],
        )
    }

    /// The placement that turns the chart by `quarter_turns` quarters counter-clockwise,
    /// scales it by `scale` and puts the lower corner of its turned rectangle at texel `corner`.
    fn placement(
        &self,
        quarter_turns: u32,
        scale: f64,
        corner: DVec2,
        resolution: u32,
    ) -> Placement {
        // The atlas point is Qₖ·local(p)·scale + at, where local(p) = R·p − min lies in
        // [0, w] × [0, h]; Qₖ moves that rectangle to one side of the origin or the other, and
        // `at` moves it back to `corner`.
        let (w, h) = (self.size[0] * scale, self.size[1] * scale);
        let shift = match quarter_turns % 4 {
            0 => DVec2::ZERO,
            1 => DVec2::new(h, 0.0),
            2 => DVec2::new(w, h),
            _ => DVec2::new(0.0, w),
        };
        let turn = quarter(quarter_turns);
        let rotation = turn.rotate(DVec2::new(self.cos, self.sin));
        let min = turn.rotate(DVec2::from(self.min));
        Placement {
            cos: rotation.x,
            sin: rotation.y,
            pivot: DVec2::ZERO,
            offset: corner + shift - min * scale,
            scale,
            resolution: resolution as f64,
        }
    }
}

/// A turn by `k` quarters counter-clockwise, as the complex number it multiplies by.
fn quarter(k: u32) -> DVec2 {
    match k % 4 {
        0 => DVec2::new(1.0, 0.0),
        1 => DVec2::new(0.0, 1.0),
        2 => DVec2::new(-1.0, 0.0),
        _ => DVec2::new(0.0, -1.0),
    }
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

/// The direction of a chart layout's long side (that of its tightest rectangle, a unit vector)
/// and the rectangle's long and short sides.
pub(super) fn long_axis(points: &[DVec2]) -> (DVec2, f64, f64) {
    let o = orient(points);
    // `local` turns a point by (cos, sin): its x is p · (cos, −sin), its y is p · (sin, cos).
    if o.size[0] >= o.size[1] {
        (DVec2::new(o.cos, -o.sin), o.size[0], o.size[1])
    } else {
        (DVec2::new(o.sin, o.cos), o.size[1], o.size[0])
    }
}

/// Packs `charts` into a `resolution`² atlas with `padding` texels around every chart; with
/// `texels_per_unit`, at that density in the smallest power-of-two atlas (up to 16384) that
/// holds it. `None` when nothing fits.
pub fn pack(
    charts: &[ChartShape<'_>],
    resolution: u32,
    padding: u32,
    texels_per_unit: Option<f64>,
) -> Option<Packing> {
    let oriented: Vec<Oriented> = charts.iter().map(|c| orient(c.points)).collect();
    match texels_per_unit {
        Some(scale) => {
            let rectangles = skyline::pack_at(&oriented, scale, padding)?;
            // The shapes may fit the next smaller atlas.
            let smaller = rectangles.resolution / 2;
            if (64..=bitmap::LARGEST).contains(&smaller) {
                if let Some(p) = bitmap::pack(charts, &oriented, scale, smaller, padding) {
                    return Some(p);
                }
            }
            Some(rectangles)
        }
        None => {
            let rectangles = skyline::pack_fitted(&oriented, resolution, padding)?;
            if resolution > bitmap::LARGEST {
                return Some(rectangles);
            }
            Some(
                bitmap::pack_fitted(
                    charts,
                    &oriented,
                    rectangles.texels_per_unit,
                    resolution,
                    padding,
                    bitmap::STEPS,
                )
                .unwrap_or(rectangles),
            )
        }
    }
}

/// The shapes of `charts` packed into a `resolution`² atlas at `scale` texels per unit, if they
/// fit there; with `search`, at the largest scale above it at which they do, found in that many
/// bisection steps.
pub(super) fn pack_shapes_at(
    charts: &[ChartShape<'_>],
    resolution: u32,
    padding: u32,
    scale: f64,
    search: usize,
) -> Option<Packing> {
    if resolution > bitmap::LARGEST {
        return None;
    }
    let oriented: Vec<Oriented> = charts.iter().map(|c| orient(c.points)).collect();
    let at = bitmap::pack(charts, &oriented, scale, resolution, padding)?;
    if search == 0 {
        return Some(at);
    }
    Some(bitmap::pack_fitted(charts, &oriented, scale, resolution, padding, search).unwrap_or(at))
}

/// Packs the shapes of `charts` into a `resolution`² atlas near `hint` texels per unit, the
/// density an earlier packing of the same charts found: at the hint, or a few steps below it
/// if the charts do not fit there. `None` when they fit at none of these, so that the caller
/// packs from scratch. One packing, usually, instead of a search's dozen.
pub(super) fn pack_near(
    charts: &[ChartShape<'_>],
    resolution: u32,
    padding: u32,
    hint: f64,
) -> Option<Packing> {
    if resolution > bitmap::LARGEST || !(hint.is_finite() && hint > 0.0) {
        return None;
    }
    let oriented: Vec<Oriented> = charts.iter().map(|c| orient(c.points)).collect();
    let at = |scale: f64| bitmap::pack(charts, &oriented, scale, resolution, padding);
    NEAR.iter().find_map(|&f| at(hint * f))
}

/// The densities [`pack_near`] tries, as fractions of the hint: the hint, then 2 % and 5 %
/// below it (a finer mesh of the same faces rasterizes a texel or so larger).
const NEAR: [f64; 3] = [1.0, 0.98, 0.95];

#[cfg(test)]
mod tests {
    use super::*;
    use crate::uv::raster::touched_texels;

    /// A chart's points and triangles, owned.
    struct Chart(Vec<DVec2>, Vec<[u32; 3]>);

    impl Chart {
        fn shape(&self) -> ChartShape<'_> {
            ChartShape {
                points: &self.0,
                triangles: &self.1,
            }
        }
    }

    fn square(x: f64, y: f64, s: f64) -> Chart {
        Chart(
            [[x, y], [x + s, y], [x + s, y + s], [x, y + s]]
                .map(DVec2::from)
                .to_vec(),
            vec![[0, 1, 2], [0, 2, 3]],
        )
    }

    /// A square ring: outer side `s`, inner side `s / 2`, as eight triangles.
    fn ring(s: f64) -> Chart {
        let (a, b) = (s / 4.0, 3.0 * s / 4.0);
        let outer = [[0.0, 0.0], [s, 0.0], [s, s], [0.0, s]];
        let inner = [[a, a], [b, a], [b, b], [a, b]];
        let points: Vec<DVec2> = outer.iter().chain(&inner).map(|&p| p.into()).collect();
        let mut triangles = Vec::new();
        for k in 0..4u32 {
            let (o0, o1, i0, i1) = (k, (k + 1) % 4, 4 + k, 4 + (k + 1) % 4);
            triangles.push([o0, o1, i1]);
            triangles.push([o0, i1, i0]);
        }
        Chart(points, triangles)
    }

    /// Texels each chart touches in the atlas: none shared, none within `2 × padding` of
    /// another chart's, none within `padding` of the border.
    fn assert_apart(charts: &[Chart], p: &Packing, padding: u32) -> u64 {
        let r = p.resolution;
        let mut owner = vec![u32::MAX; (r * r) as usize];
        let mut covered = 0;
        for (c, (chart, pl)) in charts.iter().zip(&p.placements).enumerate() {
            for t in &chart.1 {
                let uv = t.map(|i| pl.apply(chart.0[i as usize]).as_vec2().to_array());
                touched_texels(uv, r, |x, y| {
                    let pad = padding as i64;
                    assert!(
                        (x as i64) >= pad
                            && (y as i64) >= pad
                            && (x as i64) < r as i64 - pad
                            && (y as i64) < r as i64 - pad,
                        "chart {c} at texel ({x}, {y}) is within the padding of the border"
                    );
                    let slot = &mut owner[(y * r + x) as usize];
                    if *slot == u32::MAX {
                        covered += 1;
                    }
                    assert!(*slot == u32::MAX || *slot == c as u32, "charts overlap");
                    *slot = c as u32;
                });
            }
        }
        let reach = 2 * padding as i64;
        for y in 0..r as i64 {
            for x in 0..r as i64 {
                let a = owner[(y * r as i64 + x) as usize];
                if a == u32::MAX {
                    continue;
                }
                for dy in -reach..=reach {
                    for dx in -reach..=reach {
                        let (nx, ny) = (x + dx, y + dy);
                        if nx < 0 || ny < 0 || nx >= r as i64 || ny >= r as i64 {
                            continue;
                        }
                        let b = owner[(ny * r as i64 + nx) as usize];
                        assert!(
                            b == u32::MAX || b == a,
                            "charts {a} and {b} are closer than twice the padding"
                        );
                    }
                }
            }
        }
        covered
    }

    #[test]
    fn charts_land_inside_the_atlas_without_overlap() {
        let charts: Vec<Chart> = (0..30)
            .map(|i| square(i as f64 * 10.0, -5.0, 1.0 + (i % 7) as f64))
            .collect();
        let shapes: Vec<ChartShape> = charts.iter().map(Chart::shape).collect();
        let p = pack(&shapes, 256, 4, None).unwrap();
        let covered = assert_apart(&charts, &p, 4);
        // Squares pack well: at least half the atlas is used.
        assert!(covered as f64 > 0.5 * 256.0 * 256.0, "{covered}");
    }

    #[test]
    fn small_charts_go_into_the_hole_of_a_ring() {
        // One ring and nine squares that fit, together, in its hole: the skyline must put
        // the squares beside the ring, the bitmap packer inside it, at a higher density.
        let mut charts = vec![ring(8.0)];
        charts.extend((0..9).map(|i| square(0.0, 0.0, 1.05 + 0.005 * i as f64)));
        let shapes: Vec<ChartShape> = charts.iter().map(Chart::shape).collect();
        let oriented: Vec<Oriented> = shapes.iter().map(|c| orient(c.points)).collect();
        let rectangles = skyline::pack_fitted(&oriented, 256, 2).unwrap();
        let p = pack(&shapes, 256, 2, None).unwrap();
        assert_eq!(p.packer, Packer::Bitmap);
        assert!(
            p.texels_per_unit > 1.08 * rectangles.texels_per_unit,
            "{} vs {}",
            p.texels_per_unit,
            rectangles.texels_per_unit
        );
        assert_apart(&charts, &p, 2);
        // The squares' centres are in the ring's hole.
        let ring_at = |q: [f64; 2]| p.placements[0].apply(DVec2::from(q));
        let (lo, hi) = (ring_at([2.0, 2.0]), ring_at([6.0, 6.0]));
        let (lo, hi) = (lo.min(hi), lo.max(hi));
        let inside = charts[1..]
            .iter()
            .zip(&p.placements[1..])
            .filter(|(c, pl)| {
                let centre = pl.apply((c.0[0] + c.0[2]) / 2.0);
                centre.cmpgt(lo).all() && centre.cmplt(hi).all()
            })
            .count();
        assert!(inside >= 6, "only {inside} squares in the hole");
    }

    #[test]
    fn every_quarter_turn_keeps_the_chart_in_its_spot() {
        // An L whose tightest frame is upright: each turn must put it where its mask said.
        let l = Chart(
            [
                [0.0, 0.0],
                [3.0, 0.0],
                [3.0, 1.0],
                [1.0, 1.0],
                [1.0, 2.0],
                [0.0, 2.0],
            ]
            .map(DVec2::from)
            .to_vec(),
            vec![[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 5]],
        );
        let charts: Vec<Chart> = (0..12).map(|_| Chart(l.0.clone(), l.1.clone())).collect();
        let shapes: Vec<ChartShape> = charts.iter().map(Chart::shape).collect();
        let p = pack(&shapes, 128, 1, None).unwrap();
        assert_apart(&charts, &p, 1);
    }

    #[test]
    fn a_fixed_density_picks_the_atlas_size() {
        let charts = [square(0.0, 0.0, 10.0)];
        let shapes: Vec<ChartShape> = charts.iter().map(Chart::shape).collect();
        let p = pack(&shapes, 0, 2, Some(20.0)).unwrap();
        assert_eq!(p.resolution, 256);
        assert_eq!(p.texels_per_unit, 20.0);
        assert_apart(&charts, &p, 2);
    }

    #[test]
    fn a_chart_wider_than_any_atlas_fits_nowhere() {
        let charts = [square(0.0, 0.0, 1e30)];
        let shapes: Vec<ChartShape> = charts.iter().map(Chart::shape).collect();
        assert!(pack(&shapes, 0, 2, Some(1.0)).is_none());
    }
}
