//! The triangle mesh of one part, as cached and exported.
//!
//! **Frame and winding**: positions are in the part's own frame, model units, right-handed;
//! triangles are counter-clockwise seen from outside the material, and normals point outside.
//! **Topology**: `points` are welded (one per distinct position on the B-rep's shared edges and
//! vertices); `vertices` pair a point with a normal, so a point has several vertices where the
//! surface creases. Every triangle traces back to its B-rep face (`triangle_faces`).

use glam::{DVec2, DVec3, Vec2, Vec3};
use std::collections::HashMap;

/// One part's mesh.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Mesh {
    /// Welded positions.
    pub points: Vec<[f32; 3]>,
    /// Per vertex, the index of its point.
    pub vertex_points: Vec<u32>,
    /// Per vertex, its unit normal.
    pub normals: Vec<[f32; 3]>,
    /// Per vertex, texture coordinates in [0,1]² when UVs were generated.
    pub uvs: Option<Vec<[f32; 2]>>,
    /// Per vertex, a second set packed for lightmaps, when asked for.
    pub lightmap_uvs: Option<Vec<[f32; 2]>>,
    /// Per triangle, its UV chart, when UVs were generated.
    pub triangle_charts: Option<Vec<u32>>,
    /// Width and height of the texture atlas the UVs were packed for, texels (0: none).
    pub uv_resolution: u32,
    /// Vertex triples, counter-clockwise seen from outside.
    pub triangles: Vec<[u32; 3]>,
    /// Per triangle, the B-rep face it came from (kernel face order).
    pub triangle_faces: Vec<u32>,
    /// Number of B-rep faces of the part (including any that produced no triangles).
    pub face_count: u32,
    /// Faces the kernel could not triangulate.
    pub failed_faces: u32,
    /// Faces whose measured chord error is still over the tolerance (refinement hit a bound).
    pub faces_over_tolerance: u32,
}

/// Counts that say whether a mesh is sound.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MeshCheck {
    /// Edges (point pairs) used by exactly one triangle: holes or open surfaces.
    pub boundary_edges: usize,
    /// Edges used by more than two triangles.
    pub non_manifold_edges: usize,
    /// Point pairs used twice in the same direction: neighbours wound inconsistently.
    pub inconsistent_edges: usize,
    /// Triangles with two equal points.
    pub degenerate_triangles: usize,
    /// Signed volume enclosed, model units³ (positive when the mesh faces outward).
    pub signed_volume: f64,
}

impl Mesh {
    /// Number of triangles.
    pub fn triangle_count(&self) -> usize {
        self.triangles.len()
    }

    /// The points of a triangle.
    pub fn triangle_points(&self, t: usize) -> [u32; 3] {
        let [a, b, c] = self.triangles[t];
        [
            self.vertex_points[a as usize],
            self.vertex_points[b as usize],
            self.vertex_points[c as usize],
        ]
    }

    /// The positions of triangle `t`'s corners, in double precision.
    pub fn corner_positions(&self, t: usize) -> [DVec3; 3] {
        self.triangles[t]
            .map(|v| Vec3::from(self.points[self.vertex_points[v as usize] as usize]).as_dvec3())
    }

    /// The texture coordinates `uvs` (one per vertex) of triangle `t`'s corners.
    pub fn corner_uvs(&self, uvs: &[[f32; 2]], t: usize) -> [DVec2; 3] {
        self.triangles[t].map(|v| Vec2::from(uvs[v as usize]).as_dvec2())
    }

    /// Axis-aligned bounds of the points: min, max. Zero for an empty mesh.
    pub fn bounds(&self) -> ([f32; 3], [f32; 3]) {
        if self.points.is_empty() {
            return ([0.0; 3], [0.0; 3]);
        }
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        for p in &self.points {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        (lo, hi)
    }

    /// Topology and orientation checks over the welded points. O(triangles).
    pub fn check(&self) -> MeshCheck {
        let mut directed: HashMap<(u32, u32), u32> =
            HashMap::with_capacity(self.triangles.len() * 3);
        let mut check = MeshCheck::default();
        let mut volume = 0.0f64;
        for t in 0..self.triangles.len() {
            let p = self.triangle_points(t);
            if p[0] == p[1] || p[1] == p[2] || p[0] == p[2] {
                check.degenerate_triangles += 1;
                continue;
            }
            for k in 0..3 {
                *directed.entry((p[k], p[(k + 1) % 3])).or_insert(0) += 1;
            }
            let [a, b, c] = p.map(|i| self.points[i as usize].map(f64::from));
            volume += a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0])
                + a[2] * (b[0] * c[1] - b[1] * c[0]);
        }
        check.signed_volume = volume / 6.0;
        let mut undirected: HashMap<(u32, u32), u32> = HashMap::with_capacity(directed.len());
        for (&(a, b), &n) in &directed {
            if n > 1 {
                check.inconsistent_edges += 1;
            }
            *undirected.entry((a.min(b), a.max(b))).or_insert(0) += n;
        }
        for &n in undirected.values() {
            match n {
                1 => check.boundary_edges += 1,
                2 => {}
                _ => check.non_manifold_edges += 1,
            }
        }
        check
    }

    /// The mesh without the triangles of the B-rep faces `drop` marks (`drop[f]`; faces past
    /// its end are kept), its vertices and points renumbered so none is left unused. Charts,
    /// UVs and the face numbering stay as they were: what remains maps onto the same texture.
    pub fn without_faces(&self, drop: &[bool]) -> Mesh {
        let dropped = |f: u32| drop.get(f as usize).copied().unwrap_or(false);
        self.subset(|t| !dropped(self.triangle_faces[t]))
    }

    /// The triangles `keep(t)` says yes to, with only the points and vertices they use
    /// (compacted, in order of first use); everything per triangle kept in step.
    pub fn subset(&self, keep: impl Fn(usize) -> bool) -> Mesh {
        let mut vertex_map = vec![u32::MAX; self.vertex_points.len()];
        let mut point_map = vec![u32::MAX; self.points.len()];
        let mut out = Mesh {
            uvs: self.uvs.as_ref().map(|_| Vec::new()),
            lightmap_uvs: self.lightmap_uvs.as_ref().map(|_| Vec::new()),
            triangle_charts: self.triangle_charts.as_ref().map(|_| Vec::new()),
            uv_resolution: self.uv_resolution,
            face_count: self.face_count,
            failed_faces: self.failed_faces,
            faces_over_tolerance: self.faces_over_tolerance,
            ..Mesh::default()
        };
        for (t, (tri, &face)) in self.triangles.iter().zip(&self.triangle_faces).enumerate() {
            if !keep(t) {
                continue;
            }
            let corners = tri.map(|v| {
                let v = v as usize;
                if vertex_map[v] == u32::MAX {
                    let p = self.vertex_points[v] as usize;
                    if point_map[p] == u32::MAX {
                        point_map[p] = out.points.len() as u32;
                        out.points.push(self.points[p]);
                    }
                    vertex_map[v] = out.vertex_points.len() as u32;
                    out.vertex_points.push(point_map[p]);
                    out.normals.push(self.normals[v]);
                    if let (Some(to), Some(from)) = (&mut out.uvs, &self.uvs) {
                        to.push(from[v]);
                    }
                    if let (Some(to), Some(from)) = (&mut out.lightmap_uvs, &self.lightmap_uvs) {
                        to.push(from[v]);
                    }
                }
                vertex_map[v]
            });
            out.triangles.push(corners);
            out.triangle_faces.push(face);
            if let (Some(to), Some(from)) = (&mut out.triangle_charts, &self.triangle_charts) {
                to.push(from[t]);
            }
        }
        out
    }
}

impl Mesh {
    /// A unit tetrahedron (corners at the origin and on the three axes), wound outward, one
    /// face per triangle: the smallest closed mesh, for examples and tests.
    pub fn unit_tetrahedron() -> Mesh {
        Mesh {
            points: vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
                [0.0, 0.0, 1.0],
            ],
            vertex_points: vec![0, 1, 2, 3],
            normals: vec![[0.0, 0.0, 1.0]; 4],
            uvs: None,
            triangles: vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
            triangle_faces: vec![0, 1, 2, 3],
            face_count: 4,
            failed_faces: 0,
            ..Mesh::default()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::Mesh;
    fn tetrahedron() -> Mesh {
        Mesh::unit_tetrahedron()
    }

    #[test]
    fn dropping_faces_keeps_the_rest_and_no_unused_vertex() {
        let mut m = tetrahedron();
        m.uvs = Some(
            (0..m.vertex_points.len())
                .map(|v| [v as f32, 0.0])
                .collect(),
        );
        m.triangle_charts = Some((0..m.triangles.len() as u32).collect());
        let kept = m.without_faces(&[true, false]);
        assert_eq!(kept.triangles.len(), m.triangles.len() - 1);
        assert_eq!(kept.triangle_faces, m.triangle_faces[1..]);
        assert_eq!(kept.triangle_charts.as_deref(), Some(&[1, 2, 3][..]));
        assert_eq!(kept.face_count, m.face_count);
        for (t, tri) in kept.triangles.iter().enumerate() {
            let before = m.triangles[t + 1];
            for k in 0..3 {
                let (v, w) = (tri[k] as usize, before[k] as usize);
                assert_eq!(
                    kept.points[kept.vertex_points[v] as usize],
                    m.points[m.vertex_points[w] as usize]
                );
                assert_eq!(kept.uvs.as_ref().unwrap()[v], m.uvs.as_ref().unwrap()[w]);
            }
        }
        let used: std::collections::HashSet<u32> =
            kept.triangles.iter().flatten().copied().collect();
        assert_eq!(used.len(), kept.vertex_points.len());
        assert!(m.without_faces(&[true; 4]).triangles.is_empty());
    }

    #[test]
    fn closed_outward_tetrahedron_checks_clean() {
        let c = tetrahedron().check();
        assert_eq!(c.boundary_edges, 0);
        assert_eq!(c.inconsistent_edges, 0);
        assert!((c.signed_volume - 1.0 / 6.0).abs() < 1e-9);
    }

    #[test]
    fn a_missing_or_flipped_triangle_is_seen() {
        let mut open = tetrahedron();
        open.triangles.pop();
        open.triangle_faces.pop();
        assert_eq!(open.check().boundary_edges, 3);
        let mut flipped = tetrahedron();
        flipped.triangles[0] = [0, 1, 2];
        assert!(flipped.check().inconsistent_edges > 0);
    }
}
