//! Charts laid out far larger than their surface, laid out again triangle by triangle.
//!
//! A needle triangle of a face whose (u, v) degenerates (trj3 has hundreds in one B-spline
//! face, and a few of them came out up to 40,000 units long) can come out of flattening
//! thousands of times longer than it is in 3D. Packed at one
//! density with the rest, one such chart shrinks every other chart of the part to nothing (trj3
//! was packed at 0 % utilization). No flattening of a surface is longer than the sum of its
//! edges, so such a layout is wrong, not just stretched: its triangles are laid out again
//! isometrically, each with its own side lengths, and unfolded across the edges they share
//! into as few charts as that can make without overlap ([`unfold`]). So are one-triangle
//! charts, per face (see [`relay`]): trj3's face 42 came out of flattening as 361 of them.

use super::charts::Chart;
use super::geom::signed_area;
use super::pack;
use crate::mesh::Mesh;
use glam::{DVec2, DVec3};

/// A layout whose long side is more than this many times the sum of its triangles' 3D edge
/// lengths is oversized (an isometric one is at most half that sum long).
const OVERSIZED: f64 = 4.0;

/// `charts`, with every oversized chart and every one-triangle chart replaced by isometric
/// charts of those triangles, unfolded per face; and how many charts were replaced.
///
/// One-triangle charts are where a face's (u, v) failed it: flattening split it down to single
/// triangles (trj3's face 42 into 361), and merging them back refused every seam. Unfolded,
/// the triangles of one face join without any stretch wherever they do not overlap.
pub(super) fn relay(charts: Vec<Chart>, mesh: &Mesh) -> (Vec<Chart>, usize) {
    let mut replaced = 0;
    let mut out = Vec::with_capacity(charts.len());
    // Per face, the triangles to lay out again (a BTreeMap: the same charts every run).
    let mut loose = std::collections::BTreeMap::<u32, Vec<u32>>::new();
    let mut loosen = |triangles: &[u32]| {
        for &t in triangles {
            loose
                .entry(mesh.triangle_faces[t as usize])
                .or_default()
                .push(t);
        }
    };
    for chart in charts {
        if chart.triangles.len() == 1 {
            replaced += 1;
            loosen(&chart.triangles);
            continue;
        }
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
        loosen(&chart.triangles);
    }
    for triangles in loose.values() {
        out.extend(unfold(triangles, mesh));
    }
    (out, replaced)
}

/// At most this many triangles are unfolded into one chart: the overlap test is against every
/// triangle of the chart.
const MAX_UNFOLDED: usize = 256;
/// Two unfolded triangles overlap when they share more than this fraction of the smaller's
/// size across every separating direction (touching along an edge is not overlapping).
const OVERLAP_TOLERANCE: f64 = 1e-9;

/// Triangles `tris` laid out isometrically and unfolded: a chart grows from a triangle across
/// its edges, each neighbour (sharing the edge's two points) laid on the far side of the edge
/// with its own side lengths, while it keeps its orientation and overlaps none of the chart's
/// triangles. A strip or fan of triangles unfolds into one chart without any stretch; where
/// it would overlap itself, another chart starts.
fn unfold(tris: &[u32], mesh: &Mesh) -> Vec<Chart> {
    let points = |t: u32| mesh.triangles[t as usize].map(|v| mesh.vertex_points[v as usize]);
    let mut by_edge: rustc_hash::FxHashMap<(u32, u32), Vec<usize>> = Default::default();
    for (k, &t) in tris.iter().enumerate() {
        let p = points(t);
        for j in 0..3 {
            let (a, b) = (p[j], p[(j + 1) % 3]);
            by_edge.entry((a.min(b), a.max(b))).or_default().push(k);
        }
    }
    let mut placed = vec![false; tris.len()];
    let mut charts = Vec::new();
    for seed in 0..tris.len() {
        if placed[seed] {
            continue;
        }
        placed[seed] = true;
        let t = tris[seed];
        let mut chart = Chart {
            faces: vec![mesh.triangle_faces[t as usize]],
            triangles: vec![t],
            stretch: 1.0,
            corners: vec![[0, 1, 2]],
            uv: isometric(mesh.triangles[t as usize].map(|v| point(mesh, v))).to_vec(),
        };
        // Edges of the chart's triangles still to unfold across: (triangle in chart, side).
        let mut frontier: std::collections::VecDeque<(usize, usize)> =
            (0..3).map(|j| (0, j)).collect();
        while let Some((c, j)) = frontier.pop_front() {
            if chart.triangles.len() >= MAX_UNFOLDED {
                break;
            }
            let from = chart.triangles[c];
            let p = points(from);
            let (pa, pb) = (p[j], p[(j + 1) % 3]);
            let Some(next) = by_edge[&(pa.min(pb), pa.max(pb))]
                .iter()
                .copied()
                .find(|&k| !placed[k])
            else {
                continue;
            };
            let nodes = [chart.corners[c][j], chart.corners[c][(j + 1) % 3]];
            let across = chart.uv[chart.corners[c][(j + 2) % 3] as usize];
            let apex_node = chart.uv.len() as u32;
            let Some((corners, laid, apex)) = unfolded(
                mesh,
                tris[next],
                [pa, pb],
                nodes,
                apex_node,
                &chart.uv,
                across,
            ) else {
                continue;
            };
            if signed_area(laid) <= 0.0 || overlaps(&chart, laid) {
                continue;
            }
            placed[next] = true;
            chart.uv.push(laid[apex]);
            chart.corners.push(corners);
            chart.triangles.push(tris[next]);
            let added = chart.triangles.len() - 1;
            frontier.extend((0..3).map(|j| (added, j)));
        }
        charts.push(chart);
    }
    charts
}

/// Triangle `t` laid across the edge whose points are `edge` and whose chart nodes are
/// `nodes`, on the side away from `across`: its corners as chart nodes (the apex as
/// `apex_node`) and their positions, in `t`'s corner order, and which corner is the apex.
/// `None` when `t` does not have the edge.
fn unfolded(
    mesh: &Mesh,
    t: u32,
    edge: [u32; 2],
    nodes: [u32; 2],
    apex_node: u32,
    uv: &[DVec2],
    across: DVec2,
) -> Option<([u32; 3], [DVec2; 3], usize)> {
    let vertices = mesh.triangles[t as usize];
    let corner_points = vertices.map(|v| mesh.vertex_points[v as usize]);
    let ia = corner_points.iter().position(|&q| q == edge[0])?;
    let ib = corner_points.iter().position(|&q| q == edge[1])?;
    if ia == ib {
        // A degenerate edge (both ends one point): nothing to unfold across.
        return None;
    }
    let im = 3 - ia - ib;
    let (a, b) = (uv[nodes[0] as usize], uv[nodes[1] as usize]);
    let apex_3d = point(mesh, vertices[im]);
    let (to_a, to_b) = (
        (apex_3d - point(mesh, vertices[ia])).length(),
        (apex_3d - point(mesh, vertices[ib])).length(),
    );
    let side = b - a;
    let length = side.length();
    if length == 0.0 {
        return None;
    }
    let along = (to_a * to_a - to_b * to_b + length * length) / (2.0 * length);
    let height = (to_a * to_a - along * along).max(0.0).sqrt();
    let dir = side / length;
    let normal = dir.perp();
    // The far side of the edge from the triangle already laid.
    let sign = if normal.dot(across - a) > 0.0 {
        -1.0
    } else {
        1.0
    };
    let mut corners = [apex_node; 3];
    let mut laid = [a + dir * along + normal * (sign * height); 3];
    (corners[ia], laid[ia]) = (nodes[0], a);
    (corners[ib], laid[ib]) = (nodes[1], b);
    Some((corners, laid, im))
}

/// Whether triangle `q` overlaps the inside of any triangle of `chart` (separating axes: two
/// convex shapes are apart when their projections on some edge normal of either are).
fn overlaps(chart: &Chart, q: [DVec2; 3]) -> bool {
    let apart_on = |axis: DVec2, p: &[DVec2; 3], scale: f64| {
        let range = |t: &[DVec2; 3]| {
            let d = t.map(|v| v.dot(axis));
            (d[0].min(d[1]).min(d[2]), d[0].max(d[1]).max(d[2]))
        };
        let ((lo_p, hi_p), (lo_q, hi_q)) = (range(p), range(&q));
        hi_p.min(hi_q) - lo_p.max(lo_q) <= OVERLAP_TOLERANCE * scale
    };
    chart.corners.iter().any(|c| {
        let p = c.map(|n| chart.uv[n as usize]);
        let scale = [p[0], p[1], p[2], q[0], q[1], q[2]]
            .iter()
            .map(|v| v.abs().max_element())
            .fold(1e-300, f64::max);
        let edges = [
            p[1] - p[0],
            p[2] - p[1],
            p[0] - p[2],
            q[1] - q[0],
            q[2] - q[1],
            q[0] - q[2],
        ];
        !edges
            .iter()
            .filter(|e| e.length_squared() > 0.0)
            .any(|e| apart_on(e.perp().normalize(), &p, scale))
    })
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
        // The two triangles share an edge: unfolded into one chart.
        assert_eq!(relaid.len(), 1);
        assert_isometric(&relaid, &mesh, 2);
        assert_eq!(relaid[0].faces, [7]);
    }

    /// Every triangle of `charts` laid out with its 3D side lengths, unflipped, no two of a
    /// chart overlapping, and `count` triangles in all.
    fn assert_isometric(charts: &[Chart], mesh: &Mesh, count: usize) {
        assert_eq!(
            charts.iter().map(|c| c.triangles.len()).sum::<usize>(),
            count
        );
        for c in charts {
            for (k, &t) in c.triangles.iter().enumerate() {
                let p = mesh.triangles[t as usize].map(|v| point(mesh, v));
                let q = c.corners[k].map(|n| c.uv[n as usize]);
                assert!(signed_area(q) > 0.0);
                for j in 0..3 {
                    let (a, b) = (
                        (p[(j + 1) % 3] - p[j]).length(),
                        (q[(j + 1) % 3] - q[j]).length(),
                    );
                    assert!((a - b).abs() < 1e-9, "{a} vs {b}");
                }
                let others = Chart {
                    corners: c.corners[..k].to_vec(),
                    ..c.clone()
                };
                assert!(!overlaps(&others, q), "triangle {t} overlaps its chart");
            }
        }
    }

    #[test]
    fn a_fan_that_would_overlap_itself_unfolds_into_more_charts() {
        // Twelve triangles around an apex, each spanning 45° once flat: 540° in all, so one
        // chart cannot hold them without overlap (a saddle's fan).
        let mut points = vec![[0.0f32, 0.0, 0.0]];
        for k in 0..12 {
            let a = k as f32 * std::f32::consts::TAU / 12.0;
            // Up and down in turn: each 3D triangle is wider than its 30° in plan.
            let z = if k % 2 == 0 { 0.6 } else { -0.6 };
            points.push([a.cos(), a.sin(), z]);
        }
        let triangles: Vec<[u32; 3]> = (0..12u32).map(|k| [0, 1 + k, 1 + (k + 1) % 12]).collect();
        let mesh = Mesh {
            vertex_points: (0..points.len() as u32).collect(),
            points,
            triangle_faces: vec![3; triangles.len()],
            triangles,
            ..Mesh::default()
        };
        let tris: Vec<u32> = (0..12).collect();
        let charts = unfold(&tris, &mesh);
        assert!(charts.len() >= 2, "{} charts", charts.len());
        assert!(charts.len() <= 4, "{} charts", charts.len());
        assert_isometric(&charts, &mesh, 12);
    }
}
