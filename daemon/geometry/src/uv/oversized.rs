//! Charts laid out far larger than their surface, laid out again triangle by triangle.
//!
//! A needle triangle of a face whose (u, v) degenerates (trj3 has hundreds in one B-spline
//! face, and a few of them came out up to 40,000 units long) can come out of flattening
//! thousands of times longer than it is in 3D. Packed at one
//! density with the rest, one such chart shrinks every other chart of the part to nothing (trj3
//! was packed at 0 % utilization). No flattening of a surface is longer than the sum of its
//! edges, so such a layout is wrong, not just stretched: each of its triangles becomes a chart
//! of its own, laid out isometrically.

use super::charts::Chart;
use super::pack;
use crate::mesh::Mesh;
use glam::{DVec2, DVec3};

/// A layout whose long side is more than this many times the sum of its triangles' 3D edge
/// lengths is oversized (an isometric one is at most half that sum long).
const OVERSIZED: f64 = 4.0;

/// `charts`, with every oversized chart replaced by one isometric chart per triangle; and how
/// many charts were replaced.
pub(super) fn relay(charts: Vec<Chart>, mesh: &Mesh) -> (Vec<Chart>, usize) {
    let mut replaced = 0;
    let mut out = Vec::with_capacity(charts.len());
    for chart in charts {
        let corners = |t: u32| mesh.triangles[t as usize].map(|v| point(mesh, v));
        let edges: f64 = chart
            .triangles
            .iter()
            .map(|&t| {
                let p = corners(t);
                (p[1] - p[0]).length() + (p[2] - p[1]).length() + (p[0] - p[2]).length()
            })
            .sum();
        // The tightest rectangle's long side is at most the bounding box's diagonal, which
        // costs no hull: only a chart over the bound by that measure needs the exact one.
        let (lo, hi) = chart.uv.iter().fold(
            (DVec2::splat(f64::INFINITY), DVec2::splat(f64::NEG_INFINITY)),
            |(lo, hi), &p| (lo.min(p), hi.max(p)),
        );
        let within = |long: f64| long <= OVERSIZED * edges;
        if chart.uv.is_empty() || within((hi - lo).length()) || within(pack::long_axis(&chart.uv).1)
        {
            out.push(chart);
            continue;
        }
        replaced += 1;
        out.extend(chart.triangles.iter().map(|&t| Chart {
            faces: vec![mesh.triangle_faces[t as usize]],
            triangles: vec![t],
            stretch: 1.0,
            corners: vec![[0, 1, 2]],
            uv: isometric(corners(t)).to_vec(),
        }));
    }
    (out, replaced)
}

fn point(mesh: &Mesh, vertex: u32) -> DVec3 {
    DVec3::from(mesh.points[mesh.vertex_points[vertex as usize] as usize].map(f64::from))
}

/// A triangle laid flat with its sides' lengths, counter-clockwise.
fn isometric(p: [DVec3; 3]) -> [DVec2; 3] {
    let (a, b) = (p[1] - p[0], p[2] - p[0]);
    let e = a.length();
    if e == 0.0 {
        return [DVec2::ZERO, DVec2::ZERO, DVec2::new(b.length(), 0.0)];
    }
    let x = a.dot(b) / e;
    let y = a.cross(b).length() / e;
    [DVec2::ZERO, DVec2::new(e, 0.0), DVec2::new(x, y)]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::uv::geom::signed_area;

    #[test]
    fn a_blown_up_layout_is_laid_out_per_triangle_with_its_own_lengths() {
        // Two triangles of one face, 1 unit across in 3D, laid out 10,000 units long.
        let mesh = Mesh {
            points: vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [1.0, 1.0, 0.0],
                [0.0, 1.0, 1.0],
            ],
            vertex_points: vec![0, 1, 2, 3],
            triangles: vec![[0, 1, 2], [0, 2, 3]],
            triangle_faces: vec![7, 7],
            ..Mesh::default()
        };
        let blown = Chart {
            faces: vec![7],
            triangles: vec![0, 1],
            stretch: 50.0,
            corners: vec![[0, 1, 2], [0, 2, 3]],
            uv: [[0.0, 0.0], [1e4, 0.0], [1e4, 1.0], [0.0, 1.0]]
                .map(DVec2::from)
                .to_vec(),
        };
        let sane = Chart {
            uv: [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]
                .map(DVec2::from)
                .to_vec(),
            ..blown.clone()
        };
        let (kept, replaced) = relay(vec![sane.clone()], &mesh);
        assert_eq!((kept, replaced), (vec![sane], 0));
        let (relaid, replaced) = relay(vec![blown], &mesh);
        assert_eq!(replaced, 1);
        assert_eq!(relaid.len(), 2);
        for c in &relaid {
            let t = c.triangles[0];
            let p = mesh.triangles[t as usize].map(|v| point(&mesh, v));
            let q = c.corners[0].map(|n| c.uv[n as usize]);
            assert!(signed_area(q) > 0.0);
            for k in 0..3 {
                let (a, b) = (
                    (p[(k + 1) % 3] - p[k]).length(),
                    (q[(k + 1) % 3] - q[k]).length(),
                );
                assert!((a - b).abs() < 1e-12, "{a} vs {b}");
            }
            assert_eq!(c.faces, [7]);
        }
    }
}
