//! The shape packer: each chart rasterized (every texel any of its triangles touches), grown by
//! the padding, and placed at the lowest, then leftmost, spot of an occupancy bitmap where it
//! overlaps nothing, in whichever of its four quarter turns ends lowest.
//!
//! A chart is held as runs of set texels per row, the atlas as one bit per texel. Testing a
//! spot walks the chart's runs; a run that hits a set texel says how far right the chart must
//! move at least (past that texel, to the next free stretch that can hold the run), so the
//! search jumps across occupied stretches instead of trying every column, and a row whose
//! longest free stretch is shorter than the chart's widest run is passed over at once. The
//! rows of a spot are tested spread over the chart's height (bit-reversed order), not bottom
//! up: obstacles are blobs, and a spread order meets one after a few rows. On plant-215 the
//! upward order made 36 run tests per spot tried, the spread one 3: 55× fewer tests in all,
//! the packing 4× faster, the same spots.

use super::texels::Texels;
use super::{ChartShape, Oriented, Packer, Packing};
use glam::DVec2;

/// The largest atlas this packer handles (its bitmap is resolution² bits: 2 MiB at 4096);
/// larger atlases keep the skyline's rectangles.
pub(super) const LARGEST: u32 = 4096;

/// One chart, rasterized in one quarter turn: runs `[start, end)` of set texels per row.
struct Mask {
    width: u32,
    height: u32,
    /// Runs of row `r` are `runs[row_start[r]..row_start[r + 1]]`.
    row_start: Vec<u32>,
    runs: Vec<(u32, u32)>,
    /// The row with the longest run, and that run's length.
    widest: (u32, u32),
    /// Texels set.
    area: u64,
    /// The longest runs of the first and the last row.
    ends: (u32, u32),
    /// Quarter turns from the chart's tightest frame.
    quarter_turns: u32,
    /// The rows in the order a spot is tested: spread over the height first.
    order: Vec<u32>,
}

/// `0..height` in bit-reversed order: every prefix is spread evenly over the range, so an
/// obstacle anywhere under the chart is met after a few rows, not after half of them.
fn spread(height: u32) -> Vec<u32> {
    let bits = u32::BITS - height.saturating_sub(1).leading_zeros();
    (0..1u32 << bits)
        .map(|i| {
            if bits == 0 {
                0
            } else {
                i.reverse_bits() >> (u32::BITS - bits)
            }
        })
        .filter(|&r| r < height)
        .collect()
}

impl Mask {
    fn row(&self, r: u32) -> &[(u32, u32)] {
        &self.runs[self.row_start[r as usize] as usize..self.row_start[r as usize + 1] as usize]
    }

    /// From `texels`, in quarter turn `quarter_turns`.
    fn from_texels(texels: &Texels, quarter_turns: u32) -> Mask {
        let (width, height) = (texels.width, texels.height);
        let mut row_start = Vec::with_capacity(height as usize + 1);
        let mut runs = Vec::new();
        let mut widest = (0, 0);
        let mut area = 0;
        for y in 0..height {
            row_start.push(runs.len() as u32);
            for (start, end) in texels.runs(y) {
                runs.push((start, end));
                area += u64::from(end - start);
                if end - start > widest.1 {
                    widest = (y, end - start);
                }
            }
        }
        row_start.push(runs.len() as u32);
        let mut mask = Mask {
            width,
            height,
            row_start,
            runs,
            widest,
            area,
            ends: (0, 0),
            quarter_turns,
            order: spread(height),
        };
        mask.ends = mask.end_runs();
        mask
    }

    /// This mask turned by half a turn: rows in reverse order, each mirrored.
    fn half_turn(&self) -> Mask {
        let mut row_start = Vec::with_capacity(self.row_start.len());
        let mut runs = Vec::with_capacity(self.runs.len());
        for r in (0..self.height).rev() {
            row_start.push(runs.len() as u32);
            runs.extend(
                self.row(r)
                    .iter()
                    .rev()
                    .map(|&(a, b)| (self.width - b, self.width - a)),
            );
        }
        row_start.push(runs.len() as u32);
        Mask {
            width: self.width,
            height: self.height,
            row_start,
            runs,
            widest: (self.height - 1 - self.widest.0, self.widest.1),
            area: self.area,
            ends: (self.ends.1, self.ends.0),
            quarter_turns: (self.quarter_turns + 2) % 4,
            order: self.order.clone(),
        }
    }

    /// The longest run of the first row and of the last.
    fn end_runs(&self) -> (u32, u32) {
        let longest = |r: u32| self.row(r).iter().map(|&(a, b)| b - a).max().unwrap_or(0);
        (longest(0), longest(self.height.saturating_sub(1)))
    }

    /// Whether both cover the same texels (a chart symmetric under half a turn gives the same
    /// mask twice, which need not be searched twice).
    fn same_shape(&self, other: &Mask) -> bool {
        self.width == other.width
            && self.height == other.height
            && self.runs == other.runs
            && self.row_start == other.row_start
    }
}

/// The distinct quarter turns of one chart at `scale` texels per unit, grown by `padding`;
/// `None` when the chart is larger than a `resolution` atlas.
fn masks(
    chart: &ChartShape<'_>,
    o: &Oriented,
    scale: f64,
    padding: u32,
    resolution: u32,
) -> Option<Vec<Mask>> {
    let pad = padding as f64;
    let extent = |size: f64| -> Option<u32> {
        let texels = (size * scale).floor() + 1.0 + 2.0 * pad;
        (texels.is_finite() && texels <= resolution as f64).then_some(texels as u32)
    };
    let (width, height) = (extent(o.size[0])?, extent(o.size[1])?);
    let local: Vec<DVec2> = chart
        .points
        .iter()
        .map(|&p| o.local(p) * scale + pad)
        .collect();
    let triangles = chart.triangles.iter().map(|t| t.map(|i| local[i as usize]));
    // Grown, then turned: growing by a square is the same either way round.
    let upright = Texels::of_triangles(triangles, width, height).grown(padding);
    let quarter = Mask::from_texels(&upright.turned(), 1);
    let upright = Mask::from_texels(&upright, 0);
    let mut all = vec![upright.half_turn(), quarter.half_turn()];
    all.insert(0, quarter);
    all.insert(0, upright);
    // Turns that cover the same texels as an earlier one are not searched again.
    let mut distinct: Vec<Mask> = Vec::with_capacity(4);
    for m in all {
        if !distinct.iter().any(|d| d.same_shape(&m)) {
            distinct.push(m);
        }
    }
    Some(distinct)
}

/// Where the lower corner of the chart's turned rectangle lands, in texels, when the mask's
/// texel (0, 0) is at `spot`.
fn corner(mask: &Mask, o: &Oriented, scale: f64, padding: u32, spot: (u32, u32)) -> DVec2 {
    let (pad, (w0, h0)) = (padding as f64, (o.size[0] * scale, o.size[1] * scale));
    // The grid before the turn.
    let (gw, gh) = if mask.quarter_turns % 2 == 1 {
        (mask.height as f64, mask.width as f64)
    } else {
        (mask.width as f64, mask.height as f64)
    };
    let inside = match mask.quarter_turns % 4 {
        0 => DVec2::new(pad, pad),
        1 => DVec2::new(gh - pad - h0, pad),
        2 => DVec2::new(gw - pad - w0, gh - pad - h0),
        _ => DVec2::new(pad, gw - pad - w0),
    };
    DVec2::new(spot.0 as f64, spot.1 as f64) + inside
}

/// The atlas: one bit per texel, set where a chart (grown by the padding) is.
struct Occupancy {
    /// `resolution × resolution`.
    texels: Texels,
    /// Per row, the longest run of free texels.
    longest_free: Vec<u32>,
}

impl Occupancy {
    fn new(resolution: u32) -> Occupancy {
        Occupancy {
            texels: Texels::new(resolution, resolution),
            longest_free: vec![resolution; resolution as usize],
        }
    }

    /// The first column at or after `x` whose bit is `set`, or the resolution.
    fn next(&self, y: u32, x: u32, set: bool) -> u32 {
        self.texels.next(y, x, set)
    }

    /// Does row `y` have every texel of `[start, end)` free? If not, the first set one.
    fn free(&self, y: u32, start: u32, end: u32) -> Result<(), u32> {
        let hit = self.next(y, start, true);
        if hit >= end {
            Ok(())
        } else {
            Err(hit)
        }
    }

    /// The lowest, then leftmost, spot for `mask` whose top is below `below`.
    fn find(&self, mask: &Mask, below: u32) -> Option<(u32, u32)> {
        let r = self.texels.width;
        if mask.width > r || mask.height > r {
            return None;
        }
        let (widest_row, widest_len) = mask.widest;
        // The row that refused the last spot is tried first at the next one.
        let mut first = widest_row;
        'y: for y in 0..=r - mask.height {
            if y + mask.height >= below {
                return None;
            }
            if self.longest_free[(y + widest_row) as usize] < widest_len
                || self.longest_free[y as usize] < mask.ends.0
                || self.longest_free[(y + mask.height - 1) as usize] < mask.ends.1
            {
                continue;
            }
            let mut x = 0;
            'x: while x + mask.width <= r {
                for &row in std::iter::once(&first).chain(&mask.order) {
                    for &(a, b) in mask.row(row) {
                        if let Err(hit) = self.free(y + row, x + a, x + b) {
                            // The run covers `hit` from every x up to `hit - a`: move it past,
                            // to the next free stretch long enough to hold it.
                            let Some(start) = self.stretch(y + row, hit, b - a) else {
                                continue 'y;
                            };
                            x = start - a;
                            first = row;
                            continue 'x;
                        }
                    }
                }
                return Some((x, y));
            }
        }
        None
    }

    /// The start of the first run of at least `length` free texels at or after `x` in row `y`.
    fn stretch(&self, y: u32, x: u32, length: u32) -> Option<u32> {
        let mut start = self.next(y, x, false);
        while start < self.texels.width {
            let end = self.next(y, start, true);
            if end - start >= length {
                return Some(start);
            }
            start = self.next(y, end, false);
        }
        None
    }

    fn place(&mut self, mask: &Mask, (x, y): (u32, u32)) {
        for row in 0..mask.height {
            for &(a, b) in mask.row(row) {
                self.texels.fill(y + row, x + a, x + b);
            }
            self.longest_free[(y + row) as usize] = self.longest_free_in(y + row);
        }
    }

    fn longest_free_in(&self, y: u32) -> u32 {
        let mut longest = 0;
        let mut x = self.next(y, 0, false);
        while x < self.texels.width {
            let end = self.next(y, x, true);
            longest = longest.max(end - x);
            x = self.next(y, end, false);
        }
        longest
    }
}

/// Packs at `scale` texels per unit into a `resolution`² atlas; `None` if a chart does not fit.
pub(super) fn pack(
    charts: &[ChartShape<'_>],
    oriented: &[Oriented],
    scale: f64,
    resolution: u32,
    padding: u32,
) -> Option<Packing> {
    let mut all: Vec<Vec<Mask>> = Vec::with_capacity(charts.len());
    for (chart, o) in charts.iter().zip(oriented) {
        all.push(masks(chart, o, scale, padding, resolution)?);
    }
    // Largest first, by the perimeter of the rectangle: long strips go early, while there is
    // room for them; or by the texels they cover, when that leaves less room unusable.
    ORDERS.iter().find_map(|order_by| {
        let mut order: Vec<usize> = (0..charts.len()).collect();
        let m = |c: usize| &all[c][0];
        match order_by {
            Order::Perimeter => order.sort_by_key(|&c| std::cmp::Reverse(m(c).width + m(c).height)),
            Order::Area => order.sort_by_key(|&c| std::cmp::Reverse(m(c).area)),
        }
        place_in_order(&all, &order, oriented, scale, resolution, padding)
    })
}

/// The orders tried, in turn, until one fits.
#[derive(Debug, Clone, Copy)]
enum Order {
    /// By the perimeter of the chart's rectangle.
    Perimeter,
    /// By the texels it covers.
    Area,
}

const ORDERS: [Order; 2] = [Order::Perimeter, Order::Area];

/// Places the charts' masks `all` in `order` at `scale`; `None` if one does not fit.
fn place_in_order(
    all: &[Vec<Mask>],
    order: &[usize],
    oriented: &[Oriented],
    scale: f64,
    resolution: u32,
    padding: u32,
) -> Option<Packing> {
    let mut atlas = Occupancy::new(resolution);
    let mut spots = vec![(0usize, (0u32, 0u32)); all.len()];
    for &c in order {
        let mut best: Option<(usize, (u32, u32))> = None;
        let mut below = u32::MAX;
        for (k, mask) in all[c].iter().enumerate() {
            if let Some(spot) = atlas.find(mask, below) {
                below = spot.1 + mask.height;
                best = Some((k, spot));
            }
        }
        let (k, spot) = best?;
        atlas.place(&all[c][k], spot);
        spots[c] = (k, spot);
    }
    let placements = spots
        .iter()
        .enumerate()
        .map(|(c, &(k, spot))| {
            let mask = &all[c][k];
            let o = &oriented[c];
            o.placement(
                mask.quarter_turns,
                scale,
                corner(mask, o, scale, padding, spot),
                resolution,
            )
        })
        .collect();
    Some(Packing {
        resolution,
        texels_per_unit: scale,
        placements,
        packer: Packer::Bitmap,
    })
}

/// In a `resolution`² atlas, at the largest scale above `floor` (the skyline's) at which the
/// shapes fit; `None` when none above it does. The scale is bisected in `steps` between
/// `floor` and the one at which the shapes' texels would fill the whole atlas.
pub(super) fn pack_fitted(
    charts: &[ChartShape<'_>],
    oriented: &[Oriented],
    floor: f64,
    resolution: u32,
    padding: u32,
    steps: usize,
) -> Option<Packing> {
    let covered: u64 = charts
        .iter()
        .zip(oriented)
        .map(|(c, o)| masks(c, o, floor, padding, resolution).map_or(0, |m| m[0].area))
        .sum();
    let atlas = f64::from(resolution) * f64::from(resolution);
    if covered == 0 {
        return None;
    }
    let (mut lo, mut hi) = (floor, floor * (atlas / covered as f64).sqrt().min(2.0));
    let mut best = None;
    for _ in 0..steps {
        let mid = (lo + hi) / 2.0;
        match pack(charts, oriented, mid, resolution, padding) {
            Some(p) => {
                best = Some(p);
                lo = mid;
            }
            None => hi = mid,
        }
    }
    best
}

/// Bisection steps of a part's packing: the scale is found to 1/32 of its range.
pub(super) const STEPS: usize = 5;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_spread_order_is_a_permutation_starting_at_the_bottom() {
        for height in [1, 2, 3, 7, 8, 9, 100, 1024] {
            let order = spread(height);
            let mut sorted = order.clone();
            sorted.sort_unstable();
            assert_eq!(sorted, (0..height).collect::<Vec<_>>(), "height {height}");
            assert_eq!(order[0], 0);
        }
        assert_eq!(spread(8), [0, 4, 2, 6, 1, 5, 3, 7]);
    }

    #[test]
    fn a_stretch_is_found_past_shorter_gaps() {
        let mut atlas = Occupancy::new(128);
        // Row 0: set [10, 20) and [23, 40); free gaps of 10, 3 and 88 texels.
        let mut row = Texels::new(40, 1);
        row.fill(0, 10, 20);
        row.fill(0, 23, 40);
        atlas.place(&Mask::from_texels(&row, 0), (0, 0));
        assert_eq!(atlas.stretch(0, 12, 3), Some(20));
        assert_eq!(atlas.stretch(0, 12, 4), Some(40));
        assert_eq!(atlas.stretch(0, 0, 10), Some(0));
        assert_eq!(atlas.stretch(0, 0, 89), None);
    }
}
