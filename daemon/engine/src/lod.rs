//! Levels of detail: what a chain of them asks for, and when each is shown.
//!
//! LOD0 is a part's mesh at its own parameters. Every further level is meshed again **from the
//! B-rep** at a coarser chord tolerance (and a wider angle), so each level is as watertight and
//! as outward-facing as LOD0, and it takes LOD0's UVs by [`cadmesh_geometry::uv::transfer`]:
//! the same charts and the same atlas, so a texture or a lightmap made for LOD0 fits every
//! level. Normals keep LOD0's crease angle, so a level shades like LOD0, only coarser.
//!
//! When a level is shown follows from its chord error: a level of relative chord error `e`
//! (chord over the part's diagonal) looks like LOD0 while that error stays under
//! [`PIXEL_ERROR`] pixels on a [`SCREEN_HEIGHT`]-pixel screen, i.e. while the part covers at
//! most `PIXEL_ERROR / (e · SCREEN_HEIGHT)` of the screen's height. Those coverages are what
//! glTF's `MSFT_screencoverage` and FBX's `LodGroup` thresholds hold.

use crate::tessellation::{Chord, ParamsError, TessellationParams};

/// Most levels a chain may have (LOD0 included).
pub const MAX_LEVELS: usize = 8;

/// The screen height, pixels, the coverages are computed for (1080p).
pub const SCREEN_HEIGHT: f64 = 1080.0;

/// How many pixels a level's chord error may span before the previous level must show.
pub const PIXEL_ERROR: f64 = 1.0;

/// A level's angle tolerance grows with its chord factor up to this, degrees: coarser would
/// turn a cylinder into a prism of four sides.
const MAX_LEVEL_ANGLE_DEG: f64 = 60.0;

/// A relative chord above this is no longer a shape (a fifth of the part's size).
const MAX_LEVEL_RELATIVE: f64 = 0.2;

/// A chain of levels: the chord factor of each level after LOD0, increasing.
#[derive(Debug, Clone, PartialEq)]
pub struct LodChain {
    factors: Vec<f64>,
}

impl LodChain {
    /// `levels` levels (LOD0 included), each at twice the chord of the one before.
    pub fn doubling(levels: u32) -> Result<LodChain, ParamsError> {
        let factors = (1..levels.max(1)).map(|k| 2f64.powi(k as i32)).collect();
        LodChain::from_factors(factors)
    }

    /// Levels after LOD0 at these multiples of LOD0's chord; each larger than the one before,
    /// and the first above 1.
    pub fn from_factors(factors: Vec<f64>) -> Result<LodChain, ParamsError> {
        if factors.len() + 1 > MAX_LEVELS {
            return Err(ParamsError::OutOfRange {
                field: "lods",
                expected: "at most 8 levels",
                value: (factors.len() + 1) as f64,
            });
        }
        let mut previous = 1.0;
        for &f in &factors {
            if !(f.is_finite() && f > previous) {
                return Err(ParamsError::OutOfRange {
                    field: "lod_factors",
                    expected: "increasing chord factors, the first above 1",
                    value: f,
                });
            }
            previous = f;
        }
        Ok(LodChain { factors })
    }

    /// Levels, LOD0 included.
    pub fn levels(&self) -> usize {
        self.factors.len() + 1
    }

    /// The chord factor of each level after LOD0.
    pub fn factors(&self) -> &[f64] {
        &self.factors
    }

    /// Whether there is more than LOD0.
    pub fn is_chain(&self) -> bool {
        !self.factors.is_empty()
    }

    /// What level `level` (1 or more) asks of the mesher, for a part meshed at `base` for
    /// LOD0: the chord times the level's factor, the angle likewise up to
    /// [`MAX_LEVEL_ANGLE_DEG`].
    pub fn params(&self, base: &TessellationParams, level: usize) -> TessellationParams {
        let f = self.factor(level);
        TessellationParams {
            chord: match base.chord {
                Chord::Relative(r) => Chord::Relative((r * f).min(MAX_LEVEL_RELATIVE)),
                Chord::Absolute(a) => Chord::Absolute(a * f),
            },
            angle_deg: (base.angle_deg * f).min(MAX_LEVEL_ANGLE_DEG.max(base.angle_deg)),
            min_edge: base.min_edge,
        }
    }

    fn factor(&self, level: usize) -> f64 {
        if level == 0 {
            1.0
        } else {
            self.factors[(level - 1).min(self.factors.len() - 1)]
        }
    }

    /// Per level, the smallest share of the screen's height the part may cover while that
    /// level shows; the last is 0 (the coarsest level never disappears). `base` is LOD0's
    /// parameters and `diagonal` the part's size (for an absolute chord).
    pub fn screen_coverage(&self, base: &TessellationParams, diagonal: f64) -> Vec<f64> {
        let relative = |level: usize| -> f64 {
            match self.params(base, level).chord {
                Chord::Relative(r) => r,
                Chord::Absolute(a) if diagonal > 0.0 => a / diagonal,
                Chord::Absolute(_) => 1.0,
            }
        };
        let mut coverage: Vec<f64> = (1..self.levels())
            .map(|k| (PIXEL_ERROR / (relative(k) * SCREEN_HEIGHT)).clamp(0.0, 1.0))
            .collect();
        coverage.push(0.0);
        coverage
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn doubling_gives_factors_two_four_eight() {
        let chain = LodChain::doubling(4).unwrap();
        assert_eq!(chain.factors(), &[2.0, 4.0, 8.0]);
        assert_eq!(chain.levels(), 4);
        assert!(!LodChain::doubling(1).unwrap().is_chain());
    }

    #[test]
    fn factors_must_grow() {
        assert!(LodChain::from_factors(vec![2.0, 2.0]).is_err());
        assert!(LodChain::from_factors(vec![0.5]).is_err());
        assert!(LodChain::from_factors(vec![f64::NAN]).is_err());
        assert!(LodChain::doubling(9).is_err());
    }

    #[test]
    fn levels_coarsen_chord_and_angle_but_stay_shapes() {
        let chain = LodChain::doubling(4).unwrap();
        let base = TessellationParams::default();
        let l1 = chain.params(&base, 1);
        assert_eq!(l1.chord, Chord::Relative(0.004));
        assert_eq!(l1.angle_deg, 40.0);
        let l3 = chain.params(&base, 3);
        assert_eq!(l3.angle_deg, MAX_LEVEL_ANGLE_DEG);
        let coarse = TessellationParams {
            chord: Chord::Relative(0.1),
            ..base
        };
        assert_eq!(chain.params(&coarse, 3).chord, Chord::Relative(0.2));
        assert!(chain.params(&coarse, 3).validate().is_ok());
    }

    #[test]
    fn coverage_falls_level_by_level_to_zero() {
        let chain = LodChain::doubling(3).unwrap();
        let c = chain.screen_coverage(&TessellationParams::default(), 100.0);
        // 0.2 % doubled: 1 px of 1080 at 0.4 % and 0.8 % relative error.
        assert!((c[0] - 1.0 / (0.004 * 1080.0)).abs() < 1e-12, "{c:?}");
        assert!((c[1] - 1.0 / (0.008 * 1080.0)).abs() < 1e-12, "{c:?}");
        assert_eq!(c[2], 0.0);
        let absolute = TessellationParams {
            chord: Chord::Absolute(0.2),
            ..TessellationParams::default()
        };
        let a = chain.screen_coverage(&absolute, 100.0);
        assert!((a[0] - c[0]).abs() < 1e-12, "{a:?}");
    }
}
