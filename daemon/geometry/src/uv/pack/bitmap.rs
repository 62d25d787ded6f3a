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

use super::{ChartShape, Oriented, Packer, Packing};
use glam::DVec2;

/// The largest atlas this packer handles (its bitmap is resolution² bits: 2 MiB at 4096);
/// larger atlases keep the skyline's rectangles.
pub(super) const LARGEST: u32 = 4096;

/// How far past the exact triangle a texel still counts as touched, in texels: UVs are rounded
/// to f32 after packing, and a corner that moves by an ulp must not reach an unmarked texel.
const MARGIN: f64 = 1e-3;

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

    /// From a `width × height` grid of texels, row-major, in quarter turn `quarter_turns`.
    fn from_grid(grid: &[bool], width: u32, height: u32, quarter_turns: u32) -> Mask {
        let mut row_start = Vec::with_capacity(height as usize + 1);
        let mut runs = Vec::new();
        let mut widest = (0, 0);
        let mut area = 0;
        for (y, row) in grid.chunks(width as usize).enumerate() {
            row_start.push(runs.len() as u32);
            for (start, end) in set_runs(row) {
                runs.push((start as u32, end as u32));
                area += (end - start) as u64;
                if (end - start) as u32 > widest.1 {
                    widest = (y as u32, (end - start) as u32);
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

/// Marks every texel of the `width × height` grid that triangle `p` (texel units) touches,
/// with [`MARGIN`], a row at a time: within a row's band the triangle is a convex polygon,
/// and the texels it touches are those over that polygon's extent in x.
fn rasterize(p: [DVec2; 3], grid: &mut [bool], width: u32, height: u32) {
    if p.iter().any(|q| !q.is_finite()) {
        return;
    }
    let lo_y = p[0].y.min(p[1].y).min(p[2].y) - MARGIN;
    let hi_y = p[0].y.max(p[1].y).max(p[2].y) + MARGIN;
    let clamp = |v: f64, n: u32| (v.max(0.0) as u32).min(n);
    for y in clamp(lo_y.floor(), height)..clamp(hi_y.ceil(), height) {
        let (band_lo, band_hi) = (y as f64 - MARGIN, y as f64 + 1.0 + MARGIN);
        let (mut x_lo, mut x_hi) = (f64::INFINITY, f64::NEG_INFINITY);
        let mut extend = |x: f64| {
            x_lo = x_lo.min(x);
            x_hi = x_hi.max(x);
        };
        for k in 0..3 {
            let (a, b) = (p[k], p[(k + 1) % 3]);
            if (band_lo..=band_hi).contains(&a.y) {
                extend(a.x);
            }
            // Where the edge crosses the band's two sides.
            for line in [band_lo, band_hi] {
                if (a.y - line) * (b.y - line) < 0.0 {
                    extend(a.x + (b.x - a.x) * (line - a.y) / (b.y - a.y));
                }
            }
        }
        if x_lo > x_hi {
            continue;
        }
        let start = clamp((x_lo - 1.0 - MARGIN).ceil(), width);
        let end = clamp((x_hi + MARGIN).floor() + 1.0, width);
        let row = y as usize * width as usize;
        grid[row + start as usize..row + end.max(start) as usize].fill(true);
    }
}

/// The runs `[start, end)` of set texels in one row of a grid, left to right.
fn set_runs(row: &[bool]) -> impl Iterator<Item = (usize, usize)> + '_ {
    let mut x = 0;
    std::iter::from_fn(move || {
        let start = x + row[x..].iter().position(|&v| v)?;
        let end = start
            + row[start..]
                .iter()
                .position(|&v| !v)
                .unwrap_or(row.len() - start);
        x = end;
        Some((start, end))
    })
}

/// Grows the set texels of a row-major grid by `radius` texels in x and y (a square). Both
/// passes run along rows (the column pass keeps a count per column of the set texels in the
/// window of rows), so memory is read in order.
fn dilate(grid: &mut [bool], width: u32, height: u32, radius: u32) {
    if radius == 0 {
        return;
    }
    let (w, h, r) = (width as usize, height as usize, radius as usize);
    // Along rows: every run of set texels grows by the radius on both sides.
    let mut across = vec![false; grid.len()];
    for (row, out) in grid.chunks(w).zip(across.chunks_mut(w)) {
        for (start, end) in set_runs(row) {
            out[start.saturating_sub(r)..(end + r).min(w)].fill(true);
        }
    }
    // Along columns: row y is set where any row of y − r ..= y + r is.
    let mut count = vec![0u32; w];
    let add = |count: &mut [u32], row: &[bool], by: i32| {
        for (c, &v) in count.iter_mut().zip(row) {
            *c = c.wrapping_add_signed(by * i32::from(v));
        }
    };
    for y in 0..r.min(h) {
        add(&mut count, &across[y * w..(y + 1) * w], 1);
    }
    for y in 0..h {
        if y + r < h {
            add(&mut count, &across[(y + r) * w..(y + r + 1) * w], 1);
        }
        for (out, &c) in grid[y * w..(y + 1) * w].iter_mut().zip(&count) {
            *out = c > 0;
        }
        if y >= r {
            add(&mut count, &across[(y - r) * w..(y - r + 1) * w], -1);
        }
    }
}

/// The `width × height` grid turned a quarter counter-clockwise (`height × width`): turned
/// texel (x, y) is texel (y, height − 1 − x). In tiles, so that neither side is read or
/// written a texel per cache line.
fn quarter_turn(grid: &[bool], width: u32, height: u32) -> Vec<bool> {
    const TILE: usize = 32;
    let (w, h) = (width as usize, height as usize);
    let mut turned = vec![false; grid.len()];
    for y0 in (0..h).step_by(TILE) {
        for x0 in (0..w).step_by(TILE) {
            for y in y0..(y0 + TILE).min(h) {
                for x in x0..(x0 + TILE).min(w) {
                    // Upright (x, y) goes to turned (h − 1 − y, x).
                    turned[x * h + (h - 1 - y)] = grid[y * w + x];
                }
            }
        }
    }
    turned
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
    let mut grid = vec![false; width as usize * height as usize];
    let local: Vec<DVec2> = chart
        .points
        .iter()
        .map(|&p| o.local(p) * scale + pad)
        .collect();
    for t in chart.triangles {
        rasterize(t.map(|i| local[i as usize]), &mut grid, width, height);
    }
    dilate(&mut grid, width, height, padding);
    let turned = quarter_turn(&grid, width, height);
    let upright = Mask::from_grid(&grid, width, height, 0);
    let quarter = Mask::from_grid(&turned, height, width, 1);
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
    resolution: u32,
    words_per_row: usize,
    bits: Vec<u64>,
    /// Per row, the longest run of free texels.
    longest_free: Vec<u32>,
}

impl Occupancy {
    fn new(resolution: u32) -> Occupancy {
        let words_per_row = resolution.div_ceil(64) as usize;
        Occupancy {
            resolution,
            words_per_row,
            bits: vec![0; words_per_row * resolution as usize],
            longest_free: vec![resolution; resolution as usize],
        }
    }

    fn row(&self, y: u32) -> &[u64] {
        let start = y as usize * self.words_per_row;
        &self.bits[start..start + self.words_per_row]
    }

    /// The first column at or after `x` whose bit is `set`, or the resolution.
    fn next(&self, y: u32, x: u32, set: bool) -> u32 {
        if x >= self.resolution {
            return self.resolution;
        }
        let row = self.row(y);
        let mut word = x as usize / 64;
        let flip = if set { 0 } else { u64::MAX };
        let mut bits = (row[word] ^ flip) & (u64::MAX << (x % 64));
        loop {
            if bits != 0 {
                let found = word as u32 * 64 + bits.trailing_zeros();
                return found.min(self.resolution);
            }
            word += 1;
            if word == row.len() {
                return self.resolution;
            }
            bits = row[word] ^ flip;
        }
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
        let r = self.resolution;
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
        while start < self.resolution {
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
            let at = (y + row) as usize * self.words_per_row;
            for &(a, b) in mask.row(row) {
                let (mut start, end) = (x + a, x + b);
                // A word at a time: the part of the run in each word it crosses.
                while start < end {
                    let in_word = start % 64;
                    let count = (64 - in_word).min(end - start);
                    let ones = if count == 64 {
                        u64::MAX
                    } else {
                        ((1u64 << count) - 1) << in_word
                    };
                    self.bits[at + start as usize / 64] |= ones;
                    start += count;
                }
            }
            self.longest_free[(y + row) as usize] = self.longest_free_in(y + row);
        }
    }

    fn longest_free_in(&self, y: u32) -> u32 {
        let mut longest = 0;
        let mut x = self.next(y, 0, false);
        while x < self.resolution {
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

    /// Texel by texel, as the definitions say.
    fn dilated_naively(grid: &[bool], w: usize, h: usize, r: usize) -> Vec<bool> {
        let mut out = vec![false; grid.len()];
        for y in 0..h {
            for x in 0..w {
                out[y * w + x] = (y.saturating_sub(r)..(y + r + 1).min(h)).any(|yy| {
                    (x.saturating_sub(r)..(x + r + 1).min(w)).any(|xx| grid[yy * w + xx])
                });
            }
        }
        out
    }

    #[test]
    fn dilation_and_the_quarter_turn_agree_with_their_definitions() {
        let (w, h) = (70usize, 45usize);
        // A few scattered texels and a run, near the borders too.
        let mut grid = vec![false; w * h];
        for &(x, y) in &[(0, 0), (69, 44), (33, 20), (5, 40), (64, 3)] {
            grid[y * w + x] = true;
        }
        grid[10 * w + 20..10 * w + 31].fill(true);
        for r in [0, 1, 4] {
            let mut fast = grid.clone();
            dilate(&mut fast, w as u32, h as u32, r as u32);
            assert_eq!(fast, dilated_naively(&grid, w, h, r), "radius {r}");
        }
        let turned = quarter_turn(&grid, w as u32, h as u32);
        for y in 0..w {
            for x in 0..h {
                assert_eq!(turned[y * h + x], grid[(h - 1 - x) * w + y]);
            }
        }
    }

    #[test]
    fn a_stretch_is_found_past_shorter_gaps() {
        let mut atlas = Occupancy::new(128);
        // Row 0: set [10, 20) and [23, 40); free gaps of 10, 3 and 88 texels.
        let grid: Vec<bool> = (0..40).map(|x| (10..20).contains(&x) || x >= 23).collect();
        atlas.place(&Mask::from_grid(&grid, 40, 1, 0), (0, 0));
        assert_eq!(atlas.stretch(0, 12, 3), Some(20));
        assert_eq!(atlas.stretch(0, 12, 4), Some(40));
        assert_eq!(atlas.stretch(0, 0, 10), Some(0));
        assert_eq!(atlas.stretch(0, 0, 89), None);
    }
}
