//! Counts for a scene or a selection of its parts: what a designer watches while tuning.

use crate::scene::Scene;
use crate::tessellation::TessellationParams;
use cadmesh_geometry::mesh::Mesh;

/// How big one part's mesh is: what statistics need, kept beside every cached mesh so that
/// counting a scene never decodes its meshes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct MeshCounts {
    /// Triangles.
    pub triangles: u64,
    /// Vertices (points split at creases and seams).
    pub vertices: u64,
    /// B-rep faces left without triangles (holes).
    pub holes: u32,
    /// B-rep faces whose measured chord error stayed over the tolerance.
    pub faces_over_tolerance: u32,
}

impl MeshCounts {
    /// The counts of `mesh`.
    pub fn of(mesh: &Mesh) -> MeshCounts {
        MeshCounts {
            triangles: mesh.triangles.len() as u64,
            vertices: mesh.vertex_points.len() as u64,
            holes: mesh.failed_faces,
            faces_over_tolerance: mesh.faces_over_tolerance,
        }
    }
}

/// One part's counts.
#[derive(Debug, Clone, PartialEq)]
pub struct PartStats {
    /// Prototype index.
    pub prototype: usize,
    /// Occurrences in the scene.
    pub instances: u32,
    /// Triangles of one occurrence (0 when not tessellated).
    pub triangles: u64,
    /// Vertices of one occurrence.
    pub vertices: u64,
    /// B-rep faces of its mesh without triangles (holes).
    pub holes: u32,
    /// B-rep faces of its mesh whose measured chord error stayed over the tolerance.
    pub faces_over_tolerance: u32,
    /// The part's current parameters.
    pub params: TessellationParams,
}

/// Totals over a selection.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Stats {
    /// Parts selected.
    pub parts: u32,
    /// Their occurrences.
    pub instances: u32,
    /// Triangles over all occurrences.
    pub triangles: u64,
    /// Vertices over all occurrences.
    pub vertices: u64,
    /// Selected parts without a mesh at their current parameters.
    pub untessellated: u32,
    /// B-rep faces without triangles, over the selected parts' meshes (each part once).
    pub holes: u32,
    /// B-rep faces over the chord tolerance, likewise.
    pub faces_over_tolerance: u32,
    /// Per part.
    pub per_part: Vec<PartStats>,
}

/// Counts for the prototypes `selected` of `scene`; `meshes[i]` is the size of prototype i's
/// mesh at its current parameters, if there is one.
pub fn stats(scene: &Scene, selected: &[usize], meshes: &[Option<MeshCounts>]) -> Stats {
    let counts = scene.instance_counts();
    let mut s = Stats::default();
    for &i in selected {
        let instances = counts[i];
        let m = meshes.get(i).copied().flatten().unwrap_or_else(|| {
            s.untessellated += 1;
            MeshCounts::default()
        });
        let (triangles, vertices) = (m.triangles, m.vertices);
        s.holes += m.holes;
        s.faces_over_tolerance += m.faces_over_tolerance;
        s.parts += 1;
        s.instances += instances;
        s.triangles += triangles * instances as u64;
        s.vertices += vertices * instances as u64;
        s.per_part.push(PartStats {
            prototype: i,
            instances,
            triangles,
            vertices,
            holes: m.holes,
            faces_over_tolerance: m.faces_over_tolerance,
            params: scene.prototypes[i].params,
        });
    }
    s
}
