//! The texels a chart covers at one scale, as a grid of bits: rasterized from its triangles,
//! grown by the padding, read back as runs per row for the bitmap packer.
//!
//! One bit per texel, not one byte: every scale the packer tries rasterizes every chart again,
//! and on plant-215 building the byte grids (filling, growing and turning them, and the zeroed
//! pages behind them) was about a third of the packing's time.

use glam::DVec2;

/// How far past the exact triangle a texel still counts as touched, in texels: UVs are rounded
/// to f32 after packing, and a corner that moves by an ulp must not reach an unmarked texel.
pub(super) const MARGIN: f64 = 1e-3;

/// A `width × height` grid of texels, row-major, each row in whole 64-bit words (bit `x % 64`
/// of word `x / 64` is texel x); bits past the width stay clear.
pub(super) struct Texels {
    pub width: u32,
    pub height: u32,
    words_per_row: usize,
    bits: Vec<u64>,
}

impl Texels {
    pub fn new(width: u32, height: u32) -> Texels {
        let words_per_row = width.div_ceil(64) as usize;
        Texels {
            width,
            height,
            words_per_row,
            bits: vec![0; words_per_row * height as usize],
        }
    }

    /// Every texel that one of `triangles` (texel units) touches, with [`MARGIN`].
    pub fn of_triangles(
        triangles: impl Iterator<Item = [DVec2; 3]>,
        width: u32,
        height: u32,
    ) -> Texels {
        let mut texels = Texels::new(width, height);
        for t in triangles {
            rasterize(t, width, height, |y, start, end| texels.fill(y, start, end));
        }
        texels
    }

    fn row(&self, y: u32) -> &[u64] {
        let start = y as usize * self.words_per_row;
        &self.bits[start..start + self.words_per_row]
    }

    /// Sets texels `[start, end)` of row `y`, a word at a time.
    pub fn fill(&mut self, y: u32, mut start: u32, end: u32) {
        let at = y as usize * self.words_per_row;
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

    /// The first texel at or after `x` of row `y` whose bit is `set`, or the width: a word at
    /// a time.
    pub fn next(&self, y: u32, x: u32, set: bool) -> u32 {
        if x >= self.width {
            return self.width;
        }
        let row = self.row(y);
        let mut word = x as usize / 64;
        let flip = if set { 0 } else { u64::MAX };
        let mut bits = (row[word] ^ flip) & (u64::MAX << (x % 64));
        loop {
            if bits != 0 {
                return (word as u32 * 64 + bits.trailing_zeros()).min(self.width);
            }
            word += 1;
            if word == row.len() {
                return self.width;
            }
            bits = row[word] ^ flip;
        }
    }

    /// The runs `[start, end)` of set texels of row `y`, left to right.
    pub fn runs(&self, y: u32) -> impl Iterator<Item = (u32, u32)> + '_ {
        let mut x = 0;
        std::iter::from_fn(move || {
            let start = self.next(y, x, true);
            if start >= self.width {
                return None;
            }
            x = self.next(y, start, false);
            Some((start, x))
        })
    }

    /// These texels turned a quarter counter-clockwise (`height × width`): turned texel
    /// (x, y) is texel (y, height − 1 − x), i.e. the rows taken in reverse order, then
    /// transposed, 64 × 64 bits at a time.
    pub fn turned(&self) -> Texels {
        let mut turned = Texels::new(self.height, self.width);
        let mut block = [0u64; 64];
        for by in (0..self.height).step_by(64) {
            for bx in 0..self.words_per_row {
                // Block row i: reversed row by + i, word bx.
                for (i, b) in block.iter_mut().enumerate() {
                    let r = by + i as u32;
                    *b = if r < self.height {
                        self.row(self.height - 1 - r)[bx]
                    } else {
                        0
                    };
                }
                transpose64(&mut block);
                // Word j now holds column 64 bx + j: turned row 64 bx + j, turned texels
                // by .. by + 64 (a whole word of the turned row).
                for (j, &b) in block.iter().enumerate() {
                    let row = bx * 64 + j;
                    if row < self.width as usize && b != 0 {
                        turned.bits[row * turned.words_per_row + by as usize / 64] = b;
                    }
                }
            }
        }
        turned
    }

    /// These texels grown by `radius` in x and y (a square), clipped to the grid: each run
    /// widened, then each row the union of the rows within the radius, a word at a time.
    pub fn grown(&self, radius: u32) -> Texels {
        if radius == 0 {
            return Texels {
                bits: self.bits.clone(),
                ..*self
            };
        }
        let mut across = Texels::new(self.width, self.height);
        for y in 0..self.height {
            for (start, end) in self.runs(y) {
                across.fill(
                    y,
                    start.saturating_sub(radius),
                    (end + radius).min(self.width),
                );
            }
        }
        let mut grown = Texels::new(self.width, self.height);
        let w = self.words_per_row;
        for y in 0..self.height {
            let out = &mut grown.bits[y as usize * w..(y as usize + 1) * w];
            for near in y.saturating_sub(radius)..(y + radius + 1).min(self.height) {
                for (o, &b) in out.iter_mut().zip(across.row(near)) {
                    *o |= b;
                }
            }
        }
        grown
    }
}

/// Transposes a 64 × 64 bit matrix in place, word `i` bit `j` to word `j` bit `i`, by
/// swapping ever smaller off-diagonal blocks (32 × 32, then 16 × 16, ... 1 × 1).
fn transpose64(m: &mut [u64; 64]) {
    let mut width = 32;
    let mut low: u64 = 0x0000_0000_FFFF_FFFF;
    while width != 0 {
        let mut k = 0;
        while k < 64 {
            // Rows k and k + width: the high `width` bits of each block of row k swap with the
            // low ones of row k + width.
            let t = ((m[k] >> width) ^ m[k + width]) & low;
            m[k] ^= t << width;
            m[k + width] ^= t;
            k = (k + width + 1) & !width;
        }
        width >>= 1;
        low ^= low << width;
    }
}

/// Calls `span(y, start, end)` for the texels `[start, end)` of each row `y` of a `width ×
/// height` grid that triangle `p` (texel units) touches, with [`MARGIN`]: within a row's band
/// the triangle is a convex polygon, and the texels it touches are those over that polygon's
/// extent in x. The test is the same under a quarter turn of the grid (texels are squares):
/// the turned triangles touch the turned texels.
fn rasterize(p: [DVec2; 3], width: u32, height: u32, mut span: impl FnMut(u32, u32, u32)) {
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
        if start < end {
            span(y, start, end);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The texels as a row-major grid of booleans.
    fn grid_of(t: &Texels) -> Vec<bool> {
        let w = t.width as usize;
        let mut grid = vec![false; w * t.height as usize];
        for y in 0..t.height {
            for (a, b) in t.runs(y) {
                grid[y as usize * w + a as usize..y as usize * w + b as usize].fill(true);
            }
        }
        grid
    }

    /// Texel by texel, as the definition says.
    fn grown_naively(grid: &[bool], w: usize, h: usize, r: usize) -> Vec<bool> {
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

    /// Does triangle `t` meet the closed box `[lo, hi]`? Separating axes: the box's two and
    /// the triangle's three edge normals.
    fn meets(t: [DVec2; 3], lo: DVec2, hi: DVec2) -> bool {
        let corners = [lo, DVec2::new(hi.x, lo.y), hi, DVec2::new(lo.x, hi.y)];
        let mut axes = vec![DVec2::X, DVec2::Y];
        axes.extend((0..3).map(|k| (t[(k + 1) % 3] - t[k]).perp()));
        axes.iter().all(|&axis| {
            let range = |ps: &[DVec2]| {
                let d = ps.iter().map(|p| p.dot(axis));
                let lo = d.clone().fold(f64::INFINITY, f64::min);
                (lo, d.fold(f64::NEG_INFINITY, f64::max))
            };
            let ((a0, a1), (b0, b1)) = (range(&t), range(&corners));
            a0 <= b1 && b0 <= a1
        })
    }

    /// Triangles of three sizes scattered over a `w × h` grid, some reaching past its borders.
    fn scattered(seed: u64, w: u32, h: u32) -> Vec<[DVec2; 3]> {
        let mut state = seed;
        let mut next = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        (0..12)
            .map(|t| {
                let centre = DVec2::new(next() * f64::from(w), next() * f64::from(h));
                let size = [0.3, 2.0, 12.0][t % 3];
                [(); 3].map(|_| centre + DVec2::new(next() - 0.5, next() - 0.5) * size)
            })
            .collect()
    }

    #[test]
    fn a_block_transposes_bit_by_bit() {
        let mut state = 12345u64;
        let mut m = [0u64; 64];
        for w in &mut m {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            *w = state;
        }
        let original = m;
        transpose64(&mut m);
        for (i, row) in original.iter().enumerate() {
            for (j, column) in m.iter().enumerate() {
                assert_eq!(column >> i & 1, row >> j & 1, "bit ({i}, {j})");
            }
        }
    }

    #[test]
    fn texels_agree_with_their_definitions() {
        let mut set = 0;
        // Wider than a word; then taller than a word, over whole and partial blocks.
        for (seed, (w, h)) in (1..=20)
            .map(|s| (s, (70u32, 45u32)))
            .chain((21..=26).map(|s| (s, (45, 150))))
        {
            let triangles = scattered(seed, w, h);
            let upright = Texels::of_triangles(triangles.iter().copied(), w, h);
            let grid = grid_of(&upright);
            // Exactly the texels whose box, grown by the margin, a triangle meets.
            for y in 0..h {
                for x in 0..w {
                    let lo = DVec2::new(f64::from(x), f64::from(y)) - MARGIN;
                    let hi = lo + 1.0 + 2.0 * MARGIN;
                    let touched = triangles.iter().any(|&t| meets(t, lo, hi));
                    assert_eq!(
                        grid[(y * w + x) as usize],
                        touched,
                        "seed {seed}, ({x}, {y})"
                    );
                }
            }
            set += grid.iter().filter(|&&b| b).count();
            // Grown by a radius: a square around every texel.
            for r in [1, 3] {
                let grown = grid_of(&upright.grown(r));
                let naive = grown_naively(&grid, w as usize, h as usize, r as usize);
                assert_eq!(grown, naive, "seed {seed}, radius {r}");
            }
            // The turned triangles' texels are the upright texels turned: turned texel (x, y)
            // is upright texel (y, h − 1 − x).
            let turn = |p: DVec2| DVec2::new(f64::from(h) - p.y, p.x);
            let rasterized = Texels::of_triangles(triangles.iter().map(|t| t.map(turn)), h, w);
            let (rasterized, turned) = (grid_of(&rasterized), grid_of(&upright.turned()));
            for y in 0..w {
                for x in 0..h {
                    let upright = grid[((h - 1 - x) * w + y) as usize];
                    assert_eq!(rasterized[(y * h + x) as usize], upright, "seed {seed}");
                    assert_eq!(turned[(y * h + x) as usize], upright, "seed {seed}");
                }
            }
        }
        assert!(set > 1000, "the triangles cover {set} texels");
    }
}
