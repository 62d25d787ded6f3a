//! Levels of detail: what a chain of them asks for, and when each is shown.
//!
//! LOD0 is a part's mesh at its own parameters. Every further level is meshed again **from the
//! B-rep** at a coarser chord tolerance (and a wider angle), so each level is as watertight and
//! as outward-facing as LOD0, and it takes LOD0's UVs by [`cadmesh_geometry::uv::transfer`]:
//! the same charts and the same atlas, so a texture or a lightmap made for LOD0 fits every
//! level. Normals keep LOD0's crease angle, so a level shades like LOD0, only coarser.
//!
//! A level can also be given as a triangle count for the whole scene ([`Level::Triangles`]):
//! one relative chord for every part is searched for it as for a triangle budget. Where the
//! B-rep cannot make a level lighter — flat faces fixed by their boundaries, a chord at its
//! cap, a count the coarsest chord still exceeds — the level is simplified by edge collapse
//! ([`cadmesh_geometry::simplify`]), which keeps faces, charts and UVs.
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

/// A level whose B-rep meshing keeps more than this share of the level before's triangles
/// (flat faces whose boundaries fix the triangles, or a chord at its cap) is simplified by
/// edge collapse instead, towards the level before's triangles over the chord step, moving
/// the surface by no more than the level's chord.
pub const HEAVY: f64 = 0.8;

/// Parts with fewer triangles than this at the level before are left as the B-rep gives them.
pub const SIMPLIFY_FROM: usize = 64;

/// A level given as a triangle count that the B-rep cannot reach at the coarsest chord is
/// simplified by edge collapse down to it, moving each part by at most this share of its
/// diagonal (the coarsest chord a level may take).
pub const MAX_SIMPLIFIED_ERROR: f64 = MAX_LEVEL_RELATIVE;

/// What one level after LOD0 is meshed at.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Level {
    /// Each part's own LOD0 chord times this.
    Factor(f64),
    /// About this many triangles drawn over the scene (each occurrence counted): one relative
    /// chord for every part, found as a triangle budget is ([`crate::budget`]).
    Triangles(u64),
    /// One relative chord for every part: a [`Level::Triangles`] level once fitted.
    Relative(f64),
}

/// A chain of levels: how each level after LOD0 is meshed.
#[derive(Debug, Clone, PartialEq)]
pub struct LodChain {
    levels: Vec<Level>,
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
        check_count(factors.len())?;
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
        Ok(LodChain {
            levels: factors.into_iter().map(Level::Factor).collect(),
        })
    }

    /// Levels after LOD0 that draw about these many triangles each (each occurrence
    /// counted), fewer level after level.
    pub fn from_triangles(targets: Vec<u64>) -> Result<LodChain, ParamsError> {
        check_count(targets.len())?;
        let mut previous = u64::MAX;
        for &t in &targets {
            if t == 0 || t >= previous || t > crate::budget::MAX_TARGET {
                return Err(ParamsError::OutOfRange {
                    field: "lod_triangles",
                    expected: "decreasing triangle counts, each from 1 to 1e9",
                    value: t as f64,
                });
            }
            previous = t;
        }
        Ok(LodChain {
            levels: targets.into_iter().map(Level::Triangles).collect(),
        })
    }

    /// Levels, LOD0 included.
    pub fn levels(&self) -> usize {
        self.levels.len() + 1
    }

    /// How each level after LOD0 is meshed.
    pub fn after_lod0(&self) -> &[Level] {
        &self.levels
    }

    /// Whether there is more than LOD0.
    pub fn is_chain(&self) -> bool {
        !self.levels.is_empty()
    }

    /// The chain with level `level` (1 or more) meshed at one relative chord for every part.
    pub fn with_relative(&self, level: usize, relative: f64) -> LodChain {
        let mut chain = self.clone();
        chain.levels[level - 1] = Level::Relative(relative);
        chain
    }

    /// What level `level` (1 or more) asks of the mesher, for a part of diagonal `diagonal`
    /// meshed at `base` for LOD0: the chord times the level's factor (or the level's relative
    /// chord), the angle widened likewise up to [`MAX_LEVEL_ANGLE_DEG`]. A
    /// [`Level::Triangles`] level not fitted yet asks for LOD0's parameters.
    pub fn params(
        &self,
        base: &TessellationParams,
        diagonal: f64,
        level: usize,
    ) -> TessellationParams {
        match self.levels[(level - 1).min(self.levels.len() - 1)] {
            Level::Factor(f) => TessellationParams {
                chord: match base.chord {
                    Chord::Relative(r) => Chord::Relative((r * f).min(MAX_LEVEL_RELATIVE)),
                    Chord::Absolute(a) => Chord::Absolute(a * f),
                },
                angle_deg: (base.angle_deg * f).min(MAX_LEVEL_ANGLE_DEG.max(base.angle_deg)),
                min_edge: base.min_edge,
                // A coarser level's bound grows with its chord.
                max_edge: base.max_edge * f,
                planar: base.planar,
            },
            Level::Relative(r) => {
                crate::budget::params_at(base, diagonal, r.min(MAX_LEVEL_RELATIVE))
            }
            Level::Triangles(_) => *base,
        }
    }
}

fn check_count(after_lod0: usize) -> Result<(), ParamsError> {
    if after_lod0 + 1 > MAX_LEVELS {
        return Err(ParamsError::OutOfRange {
            field: "lods",
            expected: "at most 8 levels",
            value: (after_lod0 + 1) as f64,
        });
    }
    Ok(())
}

/// A chord as a share of the part's diagonal.
pub fn relative_chord(params: &TessellationParams, diagonal: f64) -> f64 {
    match params.chord {
        Chord::Relative(r) => r,
        Chord::Absolute(a) if diagonal > 0.0 => a / diagonal,
        Chord::Absolute(_) => 1.0,
    }
}

/// Per level, the smallest share of the screen's height a part may cover while that level
/// shows, for levels after LOD0 at these relative errors; the last is 0 (the coarsest level
/// never disappears).
pub fn screen_coverage(relative_errors: &[f64]) -> Vec<f64> {
    let mut coverage: Vec<f64> = relative_errors
        .iter()
        .map(|&e| (PIXEL_ERROR / (e * SCREEN_HEIGHT)).clamp(0.0, 1.0))
        .collect();
    coverage.push(0.0);
    coverage
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn doubling_gives_factors_two_four_eight() {
        let chain = LodChain::doubling(4).unwrap();
        let factors = [2.0, 4.0, 8.0].map(Level::Factor);
        assert_eq!(chain.after_lod0(), &factors);
        assert_eq!(chain.levels(), 4);
        assert!(!LodChain::doubling(1).unwrap().is_chain());
    }

    #[test]
    fn factors_must_grow() {
        assert!(LodChain::from_factors(vec![2.0, 2.0]).is_err());
        assert!(LodChain::from_factors(vec![0.5]).is_err());
        assert!(LodChain::from_factors(vec![f64::NAN]).is_err());
        assert!(LodChain::doubling(9).is_err());
        assert!(LodChain::from_triangles(vec![1000, 1000]).is_err());
        assert!(LodChain::from_triangles(vec![0]).is_err());
        assert!(LodChain::from_triangles(vec![5000, 1000]).is_ok());
    }

    #[test]
    fn levels_coarsen_chord_and_angle_but_stay_shapes() {
        let chain = LodChain::doubling(4).unwrap();
        let base = TessellationParams::default();
        let l1 = chain.params(&base, 100.0, 1);
        assert_eq!(l1.chord, Chord::Relative(0.004));
        assert_eq!(l1.angle_deg, 40.0);
        let l3 = chain.params(&base, 100.0, 3);
        assert_eq!(l3.angle_deg, MAX_LEVEL_ANGLE_DEG);
        let coarse = TessellationParams {
            chord: Chord::Relative(0.1),
            ..base
        };
        assert_eq!(chain.params(&coarse, 100.0, 3).chord, Chord::Relative(0.2));
        assert!(chain.params(&coarse, 100.0, 3).validate().is_ok());
    }

    #[test]
    fn coverage_falls_level_by_level_to_zero() {
        let chain = LodChain::doubling(3).unwrap();
        let base = TessellationParams::default();
        let errors: Vec<f64> = (1..3)
            .map(|k| relative_chord(&chain.params(&base, 100.0, k), 100.0))
            .collect();
        let c = screen_coverage(&errors);
        // 0.2 % doubled: 1 px of 1080 at 0.4 % and 0.8 % relative error.
        assert!((c[0] - 1.0 / (0.004 * 1080.0)).abs() < 1e-12, "{c:?}");
        assert!((c[1] - 1.0 / (0.008 * 1080.0)).abs() < 1e-12, "{c:?}");
        assert_eq!(c[2], 0.0);
        let absolute = TessellationParams {
            chord: Chord::Absolute(0.2),
            ..base
        };
        assert!((relative_chord(&chain.params(&absolute, 100.0, 1), 100.0) - 0.004).abs() < 1e-12);
    }

    #[test]
    fn a_fitted_level_gives_every_part_its_relative_chord() {
        let chain = LodChain::from_triangles(vec![1000])
            .unwrap()
            .with_relative(1, 0.01);
        let p = chain.params(&TessellationParams::default(), 50.0, 1);
        assert_eq!(p.chord, Chord::Relative(0.01));
        assert!(p.angle_deg > TessellationParams::default().angle_deg);
    }
}
