//! A triangle budget: one relative chord error for every part, chosen so the scene draws about
//! the number of triangles asked for.
//!
//! A common relative error (chord / part diagonal) spends triangles where a fixed chord would
//! look worst: a big curved housing gets more than a small one, a bolt no more than it needs.
//! The search only needs a count at a given error ([`search`] takes it as a closure, so it is
//! tested here without a kernel): triangles fall roughly as a power of the chord (about 1/r on
//! curved faces, flat on planar ones), so each step is a secant in log–log space, kept inside
//! the bracket found so far (a bisection of the logarithm when the secant leaves it).

use crate::tessellation::{Chord, TessellationParams};
use std::time::Duration;

/// How close a budget is met: within 5 % counts as reached.
pub const TOLERANCE: f64 = 0.05;
/// How close the search aims: inside 2 %, so that the meshing's own spread stays within 5 %.
pub const AIM: f64 = 0.02;
/// Counts the search may ask for before it settles for the closest.
pub const MAX_EVALUATIONS: usize = 10;
/// The finest relative chord it tries.
pub const FINEST: f64 = 1e-5;
/// The coarsest relative chord it tries (as coarse as a level of detail may go).
pub const COARSEST: f64 = 0.2;

/// The largest budget accepted (triangles drawn).
pub const MAX_TARGET: u64 = 1_000_000_000;

/// What a budgeted export found.
#[derive(Debug, Clone, PartialEq)]
pub struct BudgetReport {
    /// Triangles asked for (drawn, each occurrence counted); with `per_part`, per part.
    pub target: u64,
    /// Triangles the chosen error gives, as counted by the search; with `per_part`, over the
    /// parts, each once.
    pub triangles: u64,
    /// The relative chord every part got; with `per_part`, the median of the parts'.
    pub relative_chord: f64,
    /// Each part searched on its own, for `target` triangles of its own mesh.
    pub per_part: bool,
    /// Counts made.
    pub evaluations: usize,
    /// False when no error in [`FINEST`, `COARSEST`] comes within 5 % (with `per_part`: for
    /// some part): the planar faces alone need more, or the curves cannot use that many.
    pub reached: bool,
    /// Per part: its id, name and the chord it ended at, model units.
    pub parts: Vec<(String, String, f64)>,
    /// Wall time of the search.
    pub elapsed: Duration,
}

/// A triangle count for each part's own mesh: its chord searched as a budget's is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PartCount {
    /// Triangles each part's mesh should have.
    pub triangles: u64,
    /// The parameters other than the chord; each part's own without them.
    pub base: Option<TessellationParams>,
}

/// Validates a requested budget.
pub fn validate(target: u64) -> Result<(), String> {
    if target == 0 || target > MAX_TARGET {
        return Err(format!(
            "target triangles must be 1 to {MAX_TARGET}, not {target}"
        ));
    }
    Ok(())
}

/// The widest angle tolerance a budget may give, as for a level of detail.
pub const MAX_ANGLE_DEG: f64 = 60.0;

/// `base` with its chord replaced by the common relative one; where that is coarser than the
/// part's own (`base`'s chord over `diagonal`), the angle tolerance widens by the same factor
/// up to [`MAX_ANGLE_DEG`], as a level of detail's does: at a coarse chord the angle, not the
/// chord, sets how many triangles a curved face gets, and a budget below that could not be
/// met. (The angle is also the crease angle of the normals, so a coarse budget shades edges
/// under it smoothly.) The minimum edge stays the user's.
pub fn params_at(base: &TessellationParams, diagonal: f64, relative: f64) -> TessellationParams {
    let own = match base.chord {
        Chord::Relative(r) => r,
        Chord::Absolute(a) if diagonal > 0.0 => a / diagonal,
        Chord::Absolute(_) => relative,
    };
    let coarser = if own > 0.0 { relative / own } else { 1.0 };
    TessellationParams {
        chord: Chord::Relative(relative),
        angle_deg: if coarser > 1.0 {
            (base.angle_deg * coarser).min(MAX_ANGLE_DEG.max(base.angle_deg))
        } else {
            base.angle_deg
        },
        ..*base
    }
}

/// One count the search made.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// The relative chord tried.
    pub relative: f64,
    /// Triangles it gave.
    pub triangles: u64,
}

/// Finds the relative chord whose count is closest to `target`, starting at `start`. `count`
/// answers the triangles at a relative chord, or an error that ends the search.
pub fn search<E>(
    target: u64,
    start: f64,
    mut count: impl FnMut(f64) -> Result<u64, E>,
) -> Result<(Sample, Vec<Sample>), E> {
    let target_f = target as f64;
    let miss = |s: &Sample| (s.triangles as f64 / target_f).ln().abs();
    let mut samples: Vec<Sample> = Vec::new();
    // Bracket: `fine` gives more than the target, `coarse` fewer.
    let (mut fine, mut coarse): (Option<Sample>, Option<Sample>) = (None, None);
    let mut r = start.clamp(FINEST, COARSEST);
    for _ in 0..MAX_EVALUATIONS {
        let s = Sample {
            relative: r,
            triangles: count(r)?,
        };
        samples.push(s);
        if (s.triangles as f64 / target_f - 1.0).abs() <= AIM {
            break;
        }
        if s.triangles > target {
            fine = Some(fine.map_or(s, |f| if s.relative > f.relative { s } else { f }));
        } else {
            coarse = Some(coarse.map_or(s, |c| if s.relative < c.relative { s } else { c }));
        }
        // Both ends of the range tried and still on one side: nothing closer exists.
        if (s.triangles > target && r >= COARSEST) || (s.triangles < target && r <= FINEST) {
            break;
        }
        r = next(&samples, fine, coarse, target_f);
        if samples.iter().any(|s| s.relative == r) {
            break;
        }
    }
    let best = samples
        .iter()
        .copied()
        // Equally close: the finer chord (the same triangles, a truer surface).
        .min_by(|a, b| {
            miss(a)
                .total_cmp(&miss(b))
                .then(a.relative.total_cmp(&b.relative))
        })
        .expect("at least one count");
    Ok((best, samples))
}

/// The next relative chord to try: a secant through the two latest counts in log–log space
/// (slope −1 with one), kept strictly inside the bracket.
fn next(samples: &[Sample], fine: Option<Sample>, coarse: Option<Sample>, target: f64) -> f64 {
    let ln = |s: &Sample| ((s.relative).ln(), (s.triangles.max(1) as f64).ln());
    let last = samples[samples.len() - 1];
    let (x1, y1) = ln(&last);
    let slope = match samples.len() {
        1 => -1.0,
        n => {
            let (x0, y0) = ln(&samples[n - 2]);
            let s = (y1 - y0) / (x1 - x0);
            // Counts that do not fall with the chord (all planar, or a bound hit): step as 1/r.
            if s.is_finite() && s < -0.05 {
                s
            } else {
                -1.0
            }
        }
    };
    let mut x = x1 + (target.ln() - y1) / slope;
    let (lo, hi) = (
        fine.map_or(FINEST.ln(), |f| f.relative.ln()),
        coarse.map_or(COARSEST.ln(), |c| c.relative.ln()),
    );
    if x >= hi && coarse.is_none() {
        // Past the coarsest end with nothing found below the target yet: try the end itself
        // (still over it: nothing coarser exists, and the search stops).
        return COARSEST;
    }
    if x <= lo && fine.is_none() {
        return FINEST;
    }
    if !(x > lo && x < hi) {
        x = 0.5 * (lo + hi);
    }
    x.exp().clamp(FINEST, COARSEST)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A scene of curved parts (`curved / r`) and planar ones (`flat`, whatever the chord).
    fn scene(curved: f64, flat: f64) -> impl FnMut(f64) -> Result<u64, ()> {
        move |r| Ok((curved / r + flat).round() as u64)
    }

    #[test]
    fn a_power_law_is_met_within_two_percent_in_a_few_counts() {
        for target in [20_000, 150_000, 1_000_000] {
            let (best, samples) = search(target, 0.002, scene(100.0, 5_000.0)).unwrap();
            let miss = (best.triangles as f64 / target as f64 - 1.0).abs();
            assert!(miss <= AIM, "{target}: {best:?} after {samples:?}");
            assert!(samples.len() <= 5, "{target}: {samples:?}");
        }
    }

    #[test]
    fn a_staircase_count_still_converges_by_bisection() {
        // Counts that jump (a mesher's refinement levels): 10 % steps.
        let stairs = |r: f64| -> Result<u64, ()> {
            let exact = 1e3 / r;
            Ok((1.1f64.powf(exact.log(1.1).floor())) as u64)
        };
        let (best, _) = search(400_000, 0.002, stairs).unwrap();
        let miss = (best.triangles as f64 / 400_000.0 - 1.0).abs();
        assert!(miss <= 0.1, "{best:?}");
    }

    #[test]
    fn an_unreachable_budget_settles_at_the_coarsest_chord() {
        // Planar faces alone need 50,000.
        let (best, samples) = search(10_000, 0.002, scene(1.0, 50_000.0)).unwrap();
        assert_eq!(best.relative, COARSEST, "{samples:?}");
        assert!(samples.len() <= MAX_EVALUATIONS);
        // A count the chord does not move at all: the finest of the equals.
        let (best, _) = search(10, 0.002, |_| Ok::<u64, ()>(3_000)).unwrap();
        assert_eq!(best.relative, 0.002);
    }

    #[test]
    fn a_count_that_fails_ends_the_search_with_its_error() {
        let failing = |_r: f64| -> Result<u64, &str> { Err("kernel") };
        assert_eq!(search(1_000, 0.002, failing).unwrap_err(), "kernel");
    }

    #[test]
    fn the_chord_changes_and_the_angle_widens_only_when_coarser() {
        let base = TessellationParams {
            chord: Chord::Absolute(0.5),
            angle_deg: 12.0,
            min_edge: 0.1,
            ..TessellationParams::default()
        };
        // 0.5 of a 100-unit part is 0.005 relative: finer keeps the angle, coarser widens it.
        let p = params_at(&base, 100.0, 0.004);
        assert_eq!(p.chord, Chord::Relative(0.004));
        assert_eq!((p.angle_deg, p.min_edge), (12.0, 0.1));
        assert_eq!(params_at(&base, 100.0, 0.01).angle_deg, 24.0);
        assert_eq!(params_at(&base, 100.0, 0.2).angle_deg, MAX_ANGLE_DEG);
        assert!(validate(0).is_err() && validate(10).is_ok());
    }
}
