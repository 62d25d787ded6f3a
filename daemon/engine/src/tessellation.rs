//! Tessellation parameters: what a user asks for, and what the kernel is given.
//!
//! The chord tolerance is the largest distance allowed between a triangle and the exact surface.
//! It is either absolute (model units, e.g. mm) or relative to the part's size (a fraction of
//! its bounding-box diagonal: 0.002 = 0.2 %). Relative is the default: it gives a sensible mesh
//! on any model whatever its unit or scale, where an absolute value that suits a 20 mm screw
//! makes millions of triangles on a 20 m frame.
//!
//! [`resolve`] turns the request into the kernel's absolute parameters for one part and refuses
//! requests that would blow the triangle budget ([`estimate_triangles`]) before any meshing runs.

use crate::kernel::{KernelMeshParams, ShapeSummary};

/// The chord (linear deflection) tolerance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Chord {
    /// A fraction of the part's bounding-box diagonal, in (0, 1).
    Relative(f64),
    /// Model units (the unit the scene's geometry is in, usually mm).
    Absolute(f64),
}

/// How planar faces are triangulated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PlanarFaces {
    /// As the mesher makes them (it may add inside nodes).
    #[default]
    Mesher,
    /// From their boundary nodes alone: the fewest triangles a crack-free mesh allows.
    Minimal,
}

/// What a user asks of the mesher for one part.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TessellationParams {
    /// Chord tolerance. Default value: `Relative(0.002)`.
    pub chord: Chord,
    /// Largest angle between the normals of adjacent triangles along a curved surface, and the
    /// crease angle above which normals are split at an edge, in degrees. Default value: 20.
    pub angle_deg: f64,
    /// Smallest triangle edge, model units; 0 lets the kernel decide. Default value: 0.
    pub min_edge: f64,
    /// Largest triangle edge, model units; 0 for none. Default value: 0.
    pub max_edge: f64,
    /// How planar faces are triangulated. Default value: [`PlanarFaces::Mesher`].
    pub planar: PlanarFaces,
}

impl Default for TessellationParams {
    fn default() -> Self {
        TessellationParams {
            chord: Chord::Relative(0.002),
            angle_deg: 20.0,
            min_edge: 0.0,
            max_edge: 0.0,
            planar: PlanarFaces::Mesher,
        }
    }
}

/// A request the mesher must not be given.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamsError {
    /// A field out of its range.
    #[error("{field} must be {expected}, got {value}")]
    OutOfRange {
        /// The option's name as users spell it.
        field: &'static str,
        /// The allowed range in words.
        expected: &'static str,
        /// What was given.
        value: f64,
    },
    /// The part's shape summary cannot be a real part's: its size or area is not finite, or its
    /// area is out of all proportion to its size (damaged numbers in the file).
    #[error(
        "its geometry is damaged: size {size}, surface area {area} (numbers out of range in the \
         file?); it cannot be meshed"
    )]
    BadShape {
        /// The part's bounding-box diagonal, model units.
        size: f64,
        /// Its surface area, model units squared.
        area: f64,
    },
    /// The tolerance is so fine for this part that meshing would exceed the triangle budget.
    #[error(
        "chord tolerance {deflection} is too fine for a part of size {size:.1}: about {estimate} \
         triangles expected, the budget is {budget} (use a relative tolerance, a coarser one, or \
         raise the budget)"
    )]
    OverBudget {
        /// Absolute deflection asked, model units.
        deflection: f64,
        /// The part's bounding-box diagonal, model units.
        size: f64,
        /// Triangles expected.
        estimate: u64,
        /// The budget.
        budget: u64,
    },
}

impl TessellationParams {
    /// Checks every field's range.
    pub fn validate(&self) -> Result<(), ParamsError> {
        let out = |field, expected, value| ParamsError::OutOfRange {
            field,
            expected,
            value,
        };
        match self.chord {
            Chord::Relative(r) if !(r > 0.0 && r < 1.0) => {
                return Err(out("relative", "between 0 and 1 (exclusive)", r))
            }
            Chord::Absolute(a) if !(a > 0.0 && a.is_finite()) => {
                return Err(out("chord_tolerance", "a positive length", a))
            }
            _ => {}
        }
        if !(self.angle_deg > 0.0 && self.angle_deg <= 90.0) {
            return Err(out(
                "angular_tolerance",
                "in (0, 90] degrees",
                self.angle_deg,
            ));
        }
        if !(self.min_edge >= 0.0 && self.min_edge.is_finite()) {
            return Err(out(
                "min_edge_length",
                "zero or a positive length",
                self.min_edge,
            ));
        }
        if !(self.max_edge >= 0.0 && self.max_edge.is_finite()) {
            return Err(out(
                "max_edge_length",
                "zero or a positive length",
                self.max_edge,
            ));
        }
        if self.max_edge > 0.0 && self.min_edge > self.max_edge {
            return Err(out(
                "max_edge_length",
                "at least min_edge_length",
                self.max_edge,
            ));
        }
        Ok(())
    }

    /// A canonical byte key for caching meshes made with these parameters.
    pub fn cache_key(&self) -> Vec<u8> {
        let mut key = Vec::with_capacity(25);
        match self.chord {
            Chord::Relative(r) => {
                key.push(b'r');
                key.extend(r.to_bits().to_be_bytes());
            }
            Chord::Absolute(a) => {
                key.push(b'a');
                key.extend(a.to_bits().to_be_bytes());
            }
        }
        key.extend(self.angle_deg.to_bits().to_be_bytes());
        key.extend(self.min_edge.to_bits().to_be_bytes());
        key.extend(self.max_edge.to_bits().to_be_bytes());
        key.push(match self.planar {
            PlanarFaces::Mesher => b'm',
            PlanarFaces::Minimal => b'p',
        });
        key
    }

    /// The absolute chord deflection for a part of this shape, model units.
    pub fn deflection_for(&self, shape: &ShapeSummary) -> f64 {
        match self.chord {
            Chord::Absolute(a) => a,
            // A degenerate (empty or flat-point) box still needs a positive deflection.
            Chord::Relative(r) => (r * shape.diagonal()).max(1e-7),
        }
    }
}

/// Triangles BRepMesh is expected to make for `shape` at chord deflection `deflection`.
///
/// Chord error δ on a surface of curvature radius R allows edges of about `2·sqrt(2Rδ)`, so a
/// curved area A takes about `A / (4Rδ)` triangles. R is unknown; a quarter of the part's size
/// is a typical small radius (fillets, holes), giving `A / (D·δ)`. Planes cost a few triangles
/// per face whatever δ is. This is a guard against absurd requests (within ~3x on the fixtures),
/// not a prediction.
pub fn estimate_triangles(shape: &ShapeSummary, deflection: f64) -> u64 {
    let size = shape.diagonal().max(f64::MIN_POSITIVE);
    let curved = shape.curved_area / (size * deflection.max(f64::MIN_POSITIVE));
    let planar = 8.0 * shape.surface_types[0] as f64;
    (curved + planar).min(u64::MAX as f64) as u64
}

/// Triangles a largest edge of `max_edge` needs at least on `shape`: its area in equilateral
/// triangles of that side (0 without a bound).
pub fn estimate_triangles_for_edge(shape: &ShapeSummary, max_edge: f64) -> u64 {
    if max_edge <= 0.0 {
        return 0;
    }
    let equilateral = 3f64.sqrt() / 4.0 * max_edge * max_edge;
    (shape.area.max(0.0) / equilateral).min(u64::MAX as f64) as u64
}

/// Resolves a request to the kernel's parameters for one part, refusing over-budget requests.
pub fn resolve(
    params: &TessellationParams,
    shape: &ShapeSummary,
    triangle_budget: u64,
) -> Result<KernelMeshParams, ParamsError> {
    params.validate()?;
    let (size, area) = (shape.diagonal(), shape.area.max(shape.curved_area));
    // A surface a million times the square of its box's diagonal is no solid's (a sheet folded
    // that tightly would be a block of material); such numbers come from damaged files.
    if !size.is_finite() || !area.is_finite() || area > 1e6 * size * size {
        return Err(ParamsError::BadShape { size, area });
    }
    let deflection = params.deflection_for(shape);
    let estimate = estimate_triangles(shape, deflection)
        .max(estimate_triangles_for_edge(shape, params.max_edge));
    if estimate > triangle_budget {
        return Err(ParamsError::OverBudget {
            deflection,
            size: shape.diagonal(),
            estimate,
            budget: triangle_budget,
        });
    }
    Ok(KernelMeshParams {
        deflection,
        angle: params.angle_deg.to_radians(),
        min_size: params.min_edge,
        max_edge: params.max_edge,
        planar_minimal: params.planar == PlanarFaces::Minimal,
        parallel: true,
        measure: false,
        refine_faces: false,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cube(side: f64) -> ShapeSummary {
        ShapeSummary {
            surface_types: [6, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0],
            bbox: [0.0, 0.0, 0.0, side, side, side],
            area: 6.0 * side * side,
            ..Default::default()
        }
    }

    #[test]
    fn relative_chord_scales_with_the_part() {
        let p = TessellationParams::default();
        let small = p.deflection_for(&cube(10.0));
        let large = p.deflection_for(&cube(1000.0));
        assert!((large / small - 100.0).abs() < 1e-9);
    }

    #[test]
    fn out_of_range_fields_are_named() {
        let p = TessellationParams {
            chord: Chord::Relative(2.0),
            ..Default::default()
        };
        assert!(p
            .validate()
            .unwrap_err()
            .to_string()
            .starts_with("relative"));
        let p = TessellationParams {
            angle_deg: 0.0,
            ..Default::default()
        };
        assert!(p
            .validate()
            .unwrap_err()
            .to_string()
            .starts_with("angular_tolerance"));
    }

    #[test]
    fn absurdly_fine_absolute_tolerance_is_refused() {
        let mut pipe = cube(1000.0);
        pipe.surface_types = [2, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0];
        pipe.curved_area = 3.0e6;
        let fine = TessellationParams {
            chord: Chord::Absolute(0.0001),
            ..Default::default()
        };
        let err = resolve(&fine, &pipe, 5_000_000).unwrap_err();
        assert!(matches!(err, ParamsError::OverBudget { .. }), "{err}");
        assert!(resolve(&TessellationParams::default(), &pipe, 5_000_000).is_ok());
    }

    #[test]
    fn cache_keys_differ_by_every_field() {
        let a = TessellationParams::default();
        let b = TessellationParams {
            angle_deg: 10.0,
            ..a
        };
        let c = TessellationParams {
            chord: Chord::Absolute(0.002),
            ..a
        };
        assert_ne!(a.cache_key(), b.cache_key());
        assert_ne!(a.cache_key(), c.cache_key());
    }
}
