//! Placed copies of meshes combined into one: what merging parts into one draw call needs.
//!
//! Each piece is a mesh and an affine placement into the combined mesh's frame. Positions are
//! placed, normals turned by the inverse transpose (so a scaled placement keeps them
//! perpendicular), and a mirroring placement reverses its triangles' winding so they still
//! face outward. Faces and charts are renumbered so that the copies stay apart: two copies of
//! one part are two sets of faces and two sets of charts (a lightmap needs every copy its own
//! texels; [`crate::uv::repack`] then lays them out together).

use crate::mesh::Mesh;
use glam::{DAffine3, DMat3, DVec3};

/// One placed copy of a mesh.
#[derive(Debug, Clone, Copy)]
pub struct Piece<'a> {
    /// The mesh.
    pub mesh: &'a Mesh,
    /// Its placement in the combined frame.
    pub placement: DAffine3,
    /// Chart ids it may use (`0..charts`): the next piece's charts are numbered after them.
    /// Another tessellation of the same part (a level of detail, a subset of its triangles)
    /// gives its whole mesh's count, so every tessellation's charts get the same numbers.
    pub charts: u32,
}

impl<'a> Piece<'a> {
    /// `mesh` placed by `placement`, numbering charts by its own.
    pub fn new(mesh: &'a Mesh, placement: DAffine3) -> Piece<'a> {
        Piece {
            mesh,
            placement,
            charts: chart_count(mesh),
        }
    }
}

/// A placement given as a row-major 3 × 4 matrix (how scenes store them) as an affine map.
pub fn placement_from_rows(m: &[f64; 12]) -> DAffine3 {
    DAffine3::from_mat3_translation(
        DMat3::from_cols(
            DVec3::new(m[0], m[4], m[8]),
            DVec3::new(m[1], m[5], m[9]),
            DVec3::new(m[2], m[6], m[10]),
        ),
        DVec3::new(m[3], m[7], m[11]),
    )
}

/// One more than the largest chart id of `mesh` (0 without charts).
pub fn chart_count(mesh: &Mesh) -> u32 {
    mesh.triangle_charts
        .as_ref()
        .and_then(|c| c.iter().max())
        .map_or(0, |m| m + 1)
}

/// `pieces` placed and combined. UV sets (and charts) are kept when every piece has them.
pub fn combine(pieces: &[Piece]) -> Mesh {
    let all_have = |f: fn(&Mesh) -> bool| !pieces.is_empty() && pieces.iter().all(|p| f(p.mesh));
    let with_uvs = all_have(|m| m.uvs.is_some() && m.triangle_charts.is_some());
    let with_lightmap = with_uvs && all_have(|m| m.lightmap_uvs.is_some());
    let mut out = Mesh {
        uvs: with_uvs.then(Vec::new),
        lightmap_uvs: with_lightmap.then(Vec::new),
        triangle_charts: with_uvs.then(Vec::new),
        ..Mesh::default()
    };
    let (mut face_base, mut chart_base) = (0u32, 0u32);
    for &Piece {
        mesh,
        placement,
        charts,
    } in pieces
    {
        let point_base = out.points.len() as u32;
        let vertex_base = out.vertex_points.len() as u32;
        out.points.extend(mesh.points.iter().map(|p| {
            placement
                .transform_point3(DVec3::from(p.map(f64::from)))
                .as_vec3()
                .to_array()
        }));
        out.vertex_points
            .extend(mesh.vertex_points.iter().map(|p| p + point_base));
        let normal_matrix = placement.matrix3.inverse().transpose();
        out.normals.extend(mesh.normals.iter().map(|n| {
            (normal_matrix * DVec3::from(n.map(f64::from)))
                .normalize_or_zero()
                .as_vec3()
                .to_array()
        }));
        let mirrored = placement.matrix3.determinant() < 0.0;
        out.triangles.extend(mesh.triangles.iter().map(|t| {
            let [a, b, c] = t.map(|v| v + vertex_base);
            if mirrored {
                [a, c, b]
            } else {
                [a, b, c]
            }
        }));
        out.triangle_faces
            .extend(mesh.triangle_faces.iter().map(|f| f + face_base));
        if let (Some(to), Some(from)) = (&mut out.uvs, &mesh.uvs) {
            to.extend_from_slice(from);
        }
        if let (Some(to), Some(from)) = (&mut out.lightmap_uvs, &mesh.lightmap_uvs) {
            to.extend_from_slice(from);
        }
        if let (Some(to), Some(from)) = (&mut out.triangle_charts, &mesh.triangle_charts) {
            to.extend(from.iter().map(|c| c + chart_base));
        }
        chart_base += charts;
        face_base += mesh.face_count;
        out.failed_faces += mesh.failed_faces;
        out.faces_over_tolerance += mesh.faces_over_tolerance;
        out.uv_resolution = out.uv_resolution.max(mesh.uv_resolution);
    }
    out.face_count = face_base;
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The unit tetrahedron with a vertex per face corner carrying its face's normal.
    fn faceted_tetrahedron() -> Mesh {
        let mut tet = Mesh::unit_tetrahedron();
        let (mut vertex_points, mut normals) = (Vec::new(), Vec::new());
        for t in 0..tet.triangle_count() {
            let p = tet.corner_positions(t);
            let n = (p[1] - p[0]).cross(p[2] - p[0]).normalize().as_vec3();
            vertex_points.extend(tet.triangle_points(t));
            normals.extend([n.to_array(); 3]);
        }
        tet.triangles = (0..tet.triangle_count() as u32)
            .map(|t| [3 * t, 3 * t + 1, 3 * t + 2])
            .collect();
        (tet.vertex_points, tet.normals) = (vertex_points, normals);
        tet
    }

    #[test]
    fn placed_copies_stay_closed_and_outward_even_mirrored() {
        let tet = faceted_tetrahedron();
        let shifted = DAffine3::from_translation(DVec3::new(5.0, 0.0, 0.0));
        let mirrored = DAffine3::from_mat3_translation(
            DMat3::from_diagonal(DVec3::new(-1.0, 1.0, 1.0)),
            DVec3::new(-5.0, 0.0, 0.0),
        );
        let combined = combine(&[
            Piece::new(&tet, DAffine3::IDENTITY),
            Piece::new(&tet, shifted),
            Piece::new(&tet, mirrored),
        ]);
        assert_eq!(combined.triangle_count(), 3 * tet.triangle_count());
        assert_eq!(combined.face_count, 3 * tet.face_count);
        let check = combined.check();
        assert_eq!(check.boundary_edges, 0);
        assert_eq!(check.inconsistent_edges, 0);
        // Three outward tetrahedra: three times the volume, none negative.
        assert!((check.signed_volume - 3.0 / 6.0).abs() < 1e-6);
        // The mirrored copy's normals are mirrored too: each still points away from its body.
        let (lo, hi) = combined.bounds();
        assert_eq!((lo[0], hi[0]), (-6.0, 6.0));
        for (t, tri) in combined.triangles.iter().enumerate() {
            let p = combined.corner_positions(t);
            let face_normal = (p[1] - p[0]).cross(p[2] - p[0]).normalize();
            for &v in tri {
                let n = DVec3::from(combined.normals[v as usize].map(f64::from));
                assert!(
                    n.dot(face_normal) > 0.999,
                    "triangle {t}: the normal no longer matches the winding"
                );
            }
        }
    }

    #[test]
    fn copies_get_their_own_faces_and_charts() {
        let mut tet = Mesh::unit_tetrahedron();
        tet.uvs = Some(vec![[0.5, 0.5]; tet.vertex_points.len()]);
        tet.triangle_charts = Some((0..tet.triangle_count() as u32).collect());
        let once = Piece::new(&tet, DAffine3::IDENTITY);
        let combined = combine(&[once, once]);
        let charts = combined.triangle_charts.as_ref().unwrap();
        let n = tet.triangle_count();
        assert_eq!(
            &charts[n..],
            &(n as u32..2 * n as u32).collect::<Vec<_>>()[..]
        );
        assert_eq!(combined.triangle_faces[n], tet.face_count);
        // One piece without UVs: the combined mesh has none (a half-textured mesh is worse).
        let bare = Mesh::unit_tetrahedron();
        assert!(combine(&[once, Piece::new(&bare, DAffine3::IDENTITY)])
            .uvs
            .is_none());
    }
}
