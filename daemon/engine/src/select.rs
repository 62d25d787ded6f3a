//! Selecting parts of a scene: by id, by type, by material, or all.
//!
//! "Same type" is the same prototype plus prototypes whose geometric signature matches:
//! identical screws that a CAD system exported as separate products. The signature is the face
//! count per surface type (exact) and area, volume and sorted principal moments (each within
//! [`SIGNATURE_TOLERANCE`], relative); it ignores placement, since prototypes are compared in
//! their own frames and moments are taken about the centre of mass.

use crate::kernel::ShapeSummary;
use crate::scene::Scene;

/// Relative tolerance on area, volume and moments for two parts to be of the same type.
pub const SIGNATURE_TOLERANCE: f64 = 0.01;

/// Which parts an operation applies to.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Selector {
    /// These part ids.
    Parts(Vec<String>),
    /// Every part of the same type as this one.
    SameTypeAs(String),
    /// Every part with this part's colour.
    SameMaterialAs(String),
    /// The whole scene.
    All,
}

/// A selector that names a part the scene lacks.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("scene {scene} has no part with id {part}")]
pub struct UnknownPart {
    /// The scene.
    pub scene: String,
    /// The id.
    pub part: String,
}

fn close(a: f64, b: f64) -> bool {
    let scale = a.abs().max(b.abs());
    scale == 0.0 || (a - b).abs() <= SIGNATURE_TOLERANCE * scale
}

/// Whether two parts have the same geometric signature.
pub fn same_signature(a: &ShapeSummary, b: &ShapeSummary) -> bool {
    a.surface_types == b.surface_types
        && a.solids == b.solids
        && close(a.area, b.area)
        && close(a.volume, b.volume)
        && a.moments.iter().zip(&b.moments).all(|(x, y)| close(*x, *y))
}

impl Selector {
    /// The prototype indices selected, in scene order.
    pub fn resolve(&self, scene: &Scene) -> Result<Vec<usize>, UnknownPart> {
        let find = |id: &str| {
            scene
                .prototype_by_id(id)
                .map(|(i, _)| i)
                .ok_or_else(|| UnknownPart {
                    scene: scene.id.0.clone(),
                    part: id.to_owned(),
                })
        };
        let all = 0..scene.prototypes.len();
        Ok(match self {
            Selector::All => all.collect(),
            Selector::Parts(ids) => {
                let mut picked: Vec<usize> =
                    ids.iter().map(|id| find(id)).collect::<Result<_, _>>()?;
                picked.sort_unstable();
                picked.dedup();
                picked
            }
            Selector::SameTypeAs(id) => {
                let me = &scene.prototypes[find(id)?].shape;
                all.filter(|&i| same_signature(me, &scene.prototypes[i].shape))
                    .collect()
            }
            Selector::SameMaterialAs(id) => {
                let me = &scene.prototypes[find(id)?];
                let colours = |p: &crate::scene::Prototype| -> Vec<Option<u32>> {
                    let mut c: Vec<Option<u32>> =
                        p.face_materials.iter().map(|m| m.or(p.material)).collect();
                    c.sort_unstable();
                    c.dedup();
                    c
                };
                let mine = colours(me);
                all.filter(|&i| {
                    let theirs = colours(&scene.prototypes[i]);
                    theirs.iter().any(|c| c.is_some() && mine.contains(c))
                })
                .collect()
            }
        })
    }
}
