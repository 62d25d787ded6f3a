//! What a kernel's mesher hands over for one part: per-face triangulations in the part's frame,
//! and, per face, the nodes of each B-rep edge (what [`crate::weld`] joins faces along).
//!
//! **Frame and winding**: positions are in model units, right-handed; triangles are
//! counter-clockwise seen from outside (the side the normals point to). Indices may be out of
//! range in data from outside: every consumer checks them.

/// The triangulation of one B-rep face, in the part's frame.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RawFace {
    /// The face's surface type.
    pub surface_type: u8,
    /// The face is `TopAbs_REVERSED` in the shape; its triangles and normals are already flipped.
    pub reversed: bool,
    /// Node positions.
    pub positions: Vec<[f64; 3]>,
    /// Unit normal per node, pointing out of the material.
    pub normals: Vec<[f32; 3]>,
    /// The surface's own (u, v) per node.
    pub uvs: Vec<[f64; 2]>,
    /// Node triples, counter-clockwise seen from outside (the side the normals point to).
    pub triangles: Vec<[u32; 3]>,
}

impl RawFace {
    /// A face from flat arrays (xyz, xyz, uv and node triples, as kernels and wires carry them);
    /// `None` when a length is not a whole number of items.
    pub fn from_flat(
        surface_type: u8,
        reversed: bool,
        positions: &[f64],
        normals: &[f32],
        uvs: &[f64],
        triangles: &[u32],
    ) -> Option<RawFace> {
        fn triples<T: Copy>(v: &[T]) -> Option<Vec<[T; 3]>> {
            v.len()
                .is_multiple_of(3)
                .then(|| v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
        }
        Some(RawFace {
            surface_type,
            reversed,
            positions: triples(positions)?,
            normals: triples(normals)?,
            uvs: uvs
                .len()
                .is_multiple_of(2)
                .then(|| uvs.chunks_exact(2).map(|c| [c[0], c[1]]).collect())?,
            triangles: triples(triangles)?,
        })
    }
}

/// The nodes of one B-rep edge's discretization inside one face's triangulation.
#[derive(Debug, Clone, PartialEq)]
pub struct RawEdgeNodes {
    /// The face, index into [`RawPartMesh::faces`].
    pub face: u32,
    /// The edge, in the kernel's edge order (shared by every face that bounds it).
    pub edge: u32,
    /// A degenerated edge (a sphere's pole, a cone's apex): all its nodes are one point.
    pub degenerated: bool,
    /// Node indices into that face, in the edge's parameter order.
    pub nodes: Vec<u32>,
}

/// One face's triangles measured against its exact surface (by the kernel, which has it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaceCheck {
    /// The largest distance from the triangles to the surface, model units.
    pub chord_error: f64,
    /// The largest angle between a triangle's normal and the surface's normal under it, degrees.
    pub normal_deviation_deg: f64,
}

impl FaceCheck {
    /// Per face, from the two arrays kernels and wires carry (chord errors and normal
    /// deviations, -1 for a face without triangles).
    pub fn from_arrays(chord_errors: &[f64], normal_deviations: &[f64]) -> Vec<Option<FaceCheck>> {
        chord_errors
            .iter()
            .zip(normal_deviations)
            .map(|(&chord_error, &normal_deviation_deg)| {
                (chord_error >= 0.0).then_some(FaceCheck {
                    chord_error,
                    normal_deviation_deg,
                })
            })
            .collect()
    }
}

/// Per-face triangulations of one part, plus what is needed to weld them.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RawPartMesh {
    /// One entry per B-rep face, empty where meshing failed.
    pub faces: Vec<RawFace>,
    /// Edge polylines per face.
    pub edges: Vec<RawEdgeNodes>,
    /// Faces the kernel could not triangulate.
    pub failed_faces: u32,
    /// Faces its mesher gave no triangles for that the kernel's fallback triangulated.
    pub filled_faces: u32,
    /// Faces without triangles that need none: slivers whose boundary nodes meet each other
    /// (no opening in the weld), measured within the chord tolerance. Not in `failed_faces`.
    pub collapsed_faces: u32,
    /// Faces whose mesher's triangles folded over the surface that the kernel's fallback
    /// triangulated again, with fewer folds.
    pub unfolded_faces: u32,
    /// When the kernel was asked to measure: per face, its check, None for a face left a hole
    /// (a collapsed face has one, without triangles). Empty otherwise.
    pub checks: Vec<Option<FaceCheck>>,
}
