//! Fewer triangles for a mesh its B-rep cannot make coarser: meshoptimizer's edge collapse
//! (the `meshopt` crate), within a distance bound.
//!
//! A level of detail is normally meshed again from the B-rep at a coarser chord; that does
//! nothing for faces that are already as coarse as their boundary allows (planes with many
//! small features), nor past the coarsest chord a level may take. Those meshes are simplified
//! here instead. What must survive a simplification survives as meshoptimizer's *seams*:
//! every vertex is first split by B-rep face and by UV chart, so a collapse may slide along a
//! face's boundary but never across it. The result keeps every triangle's face (colours,
//! hidden faces), its chart and the UVs of the vertices it keeps (a texture made for the
//! finer mesh still fits), and welds as before: both sides of an edge move together.

use crate::mesh::Mesh;
use std::collections::HashMap;

/// A simplified mesh and the distance it may be from the input.
#[derive(Debug, Clone, PartialEq)]
pub struct Simplified {
    /// The mesh, its vertices a subset of the input's.
    pub mesh: Mesh,
    /// meshoptimizer's error estimate, model units: how far the surface moved at most.
    pub error: f64,
}

/// `mesh` with at most about `target_triangles` triangles, moving the surface by at most
/// `max_error` model units (the bound wins over the count). `None` when nothing could be
/// collapsed within the bound.
pub fn simplify(mesh: &Mesh, target_triangles: usize, max_error: f64) -> Option<Simplified> {
    if mesh.triangles.is_empty() || target_triangles >= mesh.triangles.len() {
        return None;
    }
    // One vertex per (vertex, face, chart): a face's and a chart's boundaries become seams.
    let charts = mesh.triangle_charts.as_deref();
    let mut split: HashMap<(u32, u32, u32), u32> = HashMap::new();
    let mut origin: Vec<u32> = Vec::new();
    let mut indices: Vec<u32> = Vec::with_capacity(mesh.triangles.len() * 3);
    for (t, tri) in mesh.triangles.iter().enumerate() {
        let face = mesh.triangle_faces[t];
        let chart = charts.map_or(0, |c| c[t]);
        for &v in tri {
            let next = origin.len() as u32;
            let id = *split.entry((v, face, chart)).or_insert_with(|| {
                origin.push(v);
                next
            });
            indices.push(id);
        }
    }
    let positions: Vec<[f32; 3]> = origin
        .iter()
        .map(|&v| mesh.points[mesh.vertex_points[v as usize] as usize])
        .collect();
    let mut error = 0f32;
    let kept = meshopt::simplify_decoder(
        &indices,
        &positions,
        target_triangles * 3,
        max_error as f32,
        meshopt::SimplifyOptions::ErrorAbsolute,
        Some(&mut error),
    );
    if kept.len() / 3 >= mesh.triangles.len() {
        return None;
    }
    // Every split vertex belongs to one (face, chart): the triangles that keep it say which.
    let mut owner = vec![(0u32, 0u32); origin.len()];
    for (t, corners) in indices.chunks_exact(3).enumerate() {
        let chart = charts.map_or(0, |c| c[t]);
        for &c in corners {
            owner[c as usize] = (mesh.triangle_faces[t], chart);
        }
    }
    let mut reduced = Mesh {
        triangles: Vec::with_capacity(kept.len() / 3),
        triangle_faces: Vec::with_capacity(kept.len() / 3),
        triangle_charts: charts.map(|_| Vec::with_capacity(kept.len() / 3)),
        ..mesh.clone()
    };
    for corners in kept.chunks_exact(3) {
        let tri = [0, 1, 2].map(|k| origin[corners[k] as usize]);
        let points = tri.map(|v| mesh.vertex_points[v as usize]);
        if points[0] == points[1] || points[1] == points[2] || points[0] == points[2] {
            continue;
        }
        let (face, chart) = owner[corners[0] as usize];
        reduced.triangles.push(tri);
        reduced.triangle_faces.push(face);
        if let Some(c) = &mut reduced.triangle_charts {
            c.push(chart);
        }
    }
    // Drop the vertices and points no triangle uses any more.
    Some(Simplified {
        mesh: reduced.subset(|_| true),
        error: f64::from(error),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

    /// A cube of side 1, each face an `n`×`n` grid, one B-rep face (and chart) per side,
    /// points welded along the edges, normals per face.
    fn grid_cube(n: usize) -> Mesh {
        let mut mesh = Mesh {
            face_count: 6,
            triangle_charts: Some(Vec::new()),
            uvs: Some(Vec::new()),
            ..Mesh::default()
        };
        let mut points: HashMap<[i64; 3], u32> = HashMap::new();
        let axes = [Vec3::X, Vec3::Y, Vec3::Z];
        for (face, (axis, sign)) in (0..3).flat_map(|a| [(a, 1.0f32), (a, -1.0)]).enumerate() {
            let normal = axes[axis] * sign;
            let (u, v) = (axes[(axis + 1) % 3], axes[(axis + 2) % 3]);
            let (u, v) = if sign > 0.0 { (u, v) } else { (v, u) };
            let base = mesh.vertex_points.len() as u32;
            for i in 0..=n {
                for j in 0..=n {
                    let (s, t) = (i as f32 / n as f32, j as f32 / n as f32);
                    let p = (normal + u * (2.0 * s - 1.0) + v * (2.0 * t - 1.0)) * 0.5;
                    let key = p.to_array().map(|c| (c * 1e4).round() as i64);
                    let next = points.len() as u32;
                    let id = *points.entry(key).or_insert_with(|| {
                        mesh.points.push(p.to_array());
                        next
                    });
                    mesh.vertex_points.push(id);
                    mesh.normals.push(normal.to_array());
                    if let Some(uvs) = &mut mesh.uvs {
                        uvs.push([s, t]);
                    }
                }
            }
            let at = |i: usize, j: usize| base + (i * (n + 1) + j) as u32;
            for i in 0..n {
                for j in 0..n {
                    for tri in [
                        [at(i, j), at(i + 1, j), at(i + 1, j + 1)],
                        [at(i, j), at(i + 1, j + 1), at(i, j + 1)],
                    ] {
                        mesh.triangles.push(tri);
                        mesh.triangle_faces.push(face as u32);
                        if let Some(c) = &mut mesh.triangle_charts {
                            c.push(face as u32);
                        }
                    }
                }
            }
        }
        mesh
    }

    #[test]
    fn a_flat_sided_cube_collapses_to_few_triangles_and_stays_closed() {
        let cube = grid_cube(8);
        assert_eq!(cube.check().boundary_edges, 0);
        assert!(cube.check().signed_volume > 0.99);
        // meshoptimizer's estimate is not 0 for a flat collapse next to a seam (~3e-4 here).
        let s = simplify(&cube, 12, 1e-3).expect("flat faces collapse");
        let check = s.mesh.check();
        assert!(s.mesh.triangle_count() <= 24, "{}", s.mesh.triangle_count());
        assert_eq!(check.boundary_edges, 0, "{check:?}");
        assert_eq!(check.inconsistent_edges, 0, "{check:?}");
        assert!((check.signed_volume - 1.0).abs() < 1e-4, "{check:?}");
        assert!(s.error <= 1e-3, "{}", s.error);
        // Every triangle keeps its face: its corners' normals are that face's.
        for (t, tri) in s.mesh.triangles.iter().enumerate() {
            let face = s.mesh.triangle_faces[t];
            assert_eq!(s.mesh.triangle_charts.as_ref().unwrap()[t], face);
            let first = s.mesh.normals[tri[0] as usize];
            for &v in tri {
                assert_eq!(
                    s.mesh.normals[v as usize], first,
                    "triangle {t} spans faces"
                );
            }
        }
        // The UVs of the vertices kept are the input's (grid steps of 1/8).
        let uvs = s.mesh.uvs.as_ref().unwrap();
        assert!(uvs.iter().flatten().all(|c| (c * 8.0).fract() == 0.0));
    }

    #[test]
    fn the_distance_bound_wins_over_the_count() {
        // A bumpy face: every inner point lifted, so no collapse is free.
        let mut bumpy = grid_cube(6);
        for (k, p) in bumpy.points.iter_mut().enumerate() {
            let lift = if k % 2 == 0 { 1.02 } else { 0.98 };
            if p.iter().filter(|c| c.abs() > 0.499).count() == 1 {
                *p = p.map(|c| c * lift);
            }
        }
        let loose = simplify(&bumpy, 12, 0.5).expect("a loose bound collapses");
        let tight = simplify(&bumpy, 12, 1e-5);
        assert!(loose.mesh.triangle_count() < bumpy.triangle_count() / 4);
        match tight {
            None => {}
            Some(t) => {
                assert!(t.error <= 1e-5, "{}", t.error);
                assert!(t.mesh.triangle_count() > loose.mesh.triangle_count());
            }
        }
        assert!(simplify(&bumpy, bumpy.triangle_count(), 1.0).is_none());
    }
}
