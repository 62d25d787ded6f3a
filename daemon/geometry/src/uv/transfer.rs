//! UVs for another tessellation of the same B-rep, taken from one that has them: what makes
//! a texture painted on LOD0 fit every coarser level.
//!
//! Both meshes lie on the same exact surfaces, so a point of the coarse mesh has a nearest
//! point on the fine one within the two chord errors. Each coarse triangle joins the chart of
//! the nearest fine triangle among the charts of its own B-rep face; each of its corners gets
//! the UVs of its nearest point on that chart, interpolated in the fine triangle there. Charts,
//! seams and the atlas stay the fine mesh's: a coarse corner on a B-rep vertex or on a seam
//! lands on the same point of the same chart as the fine mesh's node there, and so on the same
//! texel.

use crate::mesh::Mesh;
use bvh::aabb::{Aabb, Bounded};
use bvh::bounding_hierarchy::BHShape;
use bvh::bvh::Bvh;
use bvh::point_query::PointDistance;
use glam::{DVec2, DVec3, Vec2};
use nalgebra::Point3;
use std::collections::HashMap;

/// One triangle of the fine mesh, for the search structure.
struct Triangle {
    corners: [DVec3; 3],
    /// Its index in the fine mesh.
    index: u32,
    node: usize,
}

impl Bounded<f64, 3> for Triangle {
    fn aabb(&self) -> Aabb<f64, 3> {
        let [a, b, c] = self.corners;
        let (lo, hi) = (a.min(b).min(c), a.max(b).max(c));
        Aabb::with_bounds(Point3::new(lo.x, lo.y, lo.z), Point3::new(hi.x, hi.y, hi.z))
    }
}

impl BHShape<f64, 3> for Triangle {
    fn set_bh_node_index(&mut self, node: usize) {
        self.node = node;
    }

    fn bh_node_index(&self) -> usize {
        self.node
    }
}

impl PointDistance<f64, 3> for Triangle {
    fn distance_squared(&self, p: Point3<f64>) -> f64 {
        let p = DVec3::new(p.x, p.y, p.z);
        let w = closest_barycentric(self.corners, p);
        let [a, b, c] = self.corners;
        (a * w[0] + b * w[1] + c * w[2]).distance_squared(p)
    }
}

/// The barycentric coordinates of the point of triangle `t` nearest to `p` (Ericson,
/// Real-Time Collision Detection, 5.1.5: the Voronoi regions of the corners, then of the
/// edges, then the inside).
fn closest_barycentric(t: [DVec3; 3], p: DVec3) -> [f64; 3] {
    let [a, b, c] = t;
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(ap), ac.dot(ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return [1.0, 0.0, 0.0];
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(bp), ac.dot(bp));
    if d3 >= 0.0 && d4 <= d3 {
        return [0.0, 1.0, 0.0];
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return [1.0 - v, v, 0.0];
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(cp), ac.dot(cp));
    if d6 >= 0.0 && d5 <= d6 {
        return [0.0, 0.0, 1.0];
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return [1.0 - w, 0.0, w];
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return [0.0, 1.0 - w, w];
    }
    let sum = va + vb + vc;
    if sum.abs() < f64::MIN_POSITIVE || !sum.is_finite() {
        // A degenerate triangle: its first corner is as near as any.
        return [1.0, 0.0, 0.0];
    }
    let (v, w) = (vb / sum, vc / sum);
    [1.0 - v - w, v, w]
}

/// The fine mesh's charts, each with a search structure over its triangles.
struct Charts<'a> {
    fine: &'a Mesh,
    triangles: Vec<Vec<Triangle>>,
    trees: Vec<Bvh<f64, 3>>,
    /// Per B-rep face, the charts holding its triangles.
    of_face: HashMap<u32, Vec<u32>>,
}

impl<'a> Charts<'a> {
    fn new(fine: &'a Mesh, chart_of: &[u32]) -> Charts<'a> {
        let count = chart_of.iter().max().map_or(0, |&c| c as usize + 1);
        let mut triangles: Vec<Vec<Triangle>> = (0..count).map(|_| Vec::new()).collect();
        let mut of_face: HashMap<u32, Vec<u32>> = HashMap::new();
        for (t, &chart) in chart_of.iter().enumerate() {
            triangles[chart as usize].push(Triangle {
                corners: fine.corner_positions(t),
                index: t as u32,
                node: 0,
            });
            let charts = of_face.entry(fine.triangle_faces[t]).or_default();
            if !charts.contains(&chart) {
                charts.push(chart);
            }
        }
        let trees = triangles.iter_mut().map(|t| Bvh::build(t)).collect();
        Charts {
            fine,
            triangles,
            trees,
            of_face,
        }
    }

    /// The fine triangle of `chart` nearest to `p`, and its distance.
    fn nearest(&self, chart: u32, p: DVec3) -> Option<(&Triangle, f64)> {
        let c = chart as usize;
        self.trees[c].nearest_to(Point3::new(p.x, p.y, p.z), &self.triangles[c])
    }

    /// The chart a coarse triangle of `face` with centroid `centroid` belongs to.
    fn chart_for(&self, face: u32, centroid: DVec3) -> Option<u32> {
        let all: Vec<u32>;
        let candidates = match self.of_face.get(&face) {
            Some(charts) if charts.len() == 1 => return Some(charts[0]),
            Some(charts) => charts.as_slice(),
            // A face the fine mesh has no triangles for: the nearest chart of any.
            None => {
                all = (0..self.trees.len() as u32).collect();
                &all
            }
        };
        candidates
            .iter()
            .filter_map(|&c| Some((c, self.nearest(c, centroid)?.1)))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(c, _)| c)
    }

    /// The fine triangle of `chart` that holds corner `p` of a coarse triangle: the one nearest
    /// to a point just inside that triangle from `p`, towards `centroid`. Nearest to `p`
    /// itself would be ambiguous where a chart meets itself in space (a cylinder's seam: both
    /// sides are one chart, at one place), and the side the triangle lies on decides.
    fn holder(&self, chart: u32, p: DVec3, centroid: DVec3) -> Option<&Triangle> {
        Some(self.nearest(chart, p + (centroid - p) * INSIDE)?.0)
    }

    /// `uvs` (one per fine vertex) at the point of `t` nearest to `p`.
    fn uv_at(&self, t: &Triangle, p: DVec3, uvs: &[[f32; 2]]) -> [f32; 2] {
        self.mix(t, closest_barycentric(t.corners, p), uvs)
    }

    /// `uvs` at `p` by `t`'s own linear map, extended past its edges (`None` for a degenerate
    /// `t`).
    fn uv_extended(&self, t: &Triangle, p: DVec3, uvs: &[[f32; 2]]) -> Option<[f32; 2]> {
        Some(self.mix(t, plane_barycentric(t.corners, p)?, uvs))
    }

    fn mix(&self, t: &Triangle, w: [f64; 3], uvs: &[[f32; 2]]) -> [f32; 2] {
        let corners = self.fine.triangles[t.index as usize];
        let uv: DVec2 = (0..3)
            .map(|k| Vec2::from(uvs[corners[k] as usize]).as_dvec2() * w[k])
            .sum();
        uv.as_vec2().to_array()
    }
}

/// The barycentric coordinates of the projection of `p` onto the plane of `t`, not clamped to
/// the triangle (beyond an edge a weight is negative); `None` for a degenerate `t`.
fn plane_barycentric(t: [DVec3; 3], p: DVec3) -> Option<[f64; 3]> {
    let [a, b, c] = t;
    let (e0, e1, ep) = (b - a, c - a, p - a);
    let (d00, d01, d11) = (e0.dot(e0), e0.dot(e1), e1.dot(e1));
    let (d20, d21) = (ep.dot(e0), ep.dot(e1));
    let det = d00 * d11 - d01 * d01;
    // Also refuses NaN: a comparison with it is false.
    let sound = det.abs() > f64::EPSILON * d00 * d11;
    if !sound {
        return None;
    }
    let v = (d11 * d20 - d01 * d21) / det;
    let w = (d00 * d21 - d01 * d20) / det;
    Some([1.0 - v - w, v, w])
}

/// The lengths of a triangle's edges in the texture.
fn uv_edges(uv: &[[f32; 2]; 3]) -> [f64; 3] {
    [0, 1, 2].map(|k| {
        Vec2::from(uv[k])
            .as_dvec2()
            .distance(Vec2::from(uv[(k + 1) % 3]).as_dvec2())
    })
}

/// A coarse triangle with an edge this many times longer in the texture, its corners' positions
/// each from their own nearest fine point, than by the fine map under its centre extended:
/// its corners lie on both sides of a cut inside the chart.
const ACROSS_A_CUT: f64 = 4.0;

/// How far inside a coarse triangle, from a corner towards the centroid, the point is that
/// picks the fine triangle holding the corner (a fraction of the way).
const INSIDE: f64 = 1e-3;

/// Corners of one coarse vertex in one chart whose UVs are this close (in texels) are one
/// vertex; farther apart they are the two sides of a seam inside the chart.
const SAME_VERTEX_TEXELS: f64 = 0.5;

/// `coarse` (another tessellation of `fine`'s B-rep, welded, without UVs) with UVs, lightmap
/// UVs and charts from `fine`'s; `None` when `fine` has none (or no triangles to take them
/// from). Vertices are split where the charts meet, as in an unwrap.
pub fn transfer(fine: &Mesh, coarse: &Mesh) -> Option<Mesh> {
    let (uvs, chart_of) = (fine.uvs.as_deref()?, fine.triangle_charts.as_deref()?);
    if fine.triangles.is_empty() {
        return None;
    }
    let charts = Charts::new(fine, chart_of);
    let mut out = coarse.clone();
    out.vertex_points.clear();
    out.normals.clear();
    let mut out_uvs = Vec::new();
    let mut out_lightmap = fine.lightmap_uvs.as_ref().map(|_| Vec::new());
    let mut triangle_charts = Vec::with_capacity(coarse.triangles.len());
    // Per (coarse vertex, chart), the vertices made for it so far and their UVs.
    let mut vertices_of: HashMap<(u32, u32), Vec<u32>> = HashMap::new();
    let tolerance = SAME_VERTEX_TEXELS / f64::from(fine.uv_resolution.max(1));
    for (t, corners) in coarse.triangles.iter().enumerate() {
        let positions = coarse.corner_positions(t);
        let centroid = (positions[0] + positions[1] + positions[2]) / 3.0;
        let chart = charts.chart_for(coarse.triangle_faces[t], centroid)?;
        triangle_charts.push(chart);
        let mut holders = Vec::with_capacity(3);
        for &p in &positions {
            holders.push(charts.holder(chart, p, centroid)?);
        }
        let mut corner_uvs = [0, 1, 2].map(|k| charts.uv_at(holders[k], positions[k], uvs));
        let mut corner_lightmap = fine
            .lightmap_uvs
            .as_deref()
            .map(|lm| [0, 1, 2].map(|k| charts.uv_at(holders[k], positions[k], lm)));
        // A chart cut open inside a face (a ring unrolled along fine edges the coarse mesh
        // does not have) puts a coarse triangle's corners on both sides of the cut: each
        // nearest point gives a texture position from the other end of the chart and the
        // triangle spans the atlas. Then all three take the fine map under the centre,
        // extended: the triangle overhangs the cut a little, as a mesh's seams do.
        if let Some((centre, _)) = charts.nearest(chart, centroid) {
            let extended = [0, 1, 2].map(|k| charts.uv_extended(centre, positions[k], uvs));
            if let [Some(a), Some(b), Some(c)] = extended {
                let extended = [a, b, c];
                let (own, by_centre) = (uv_edges(&corner_uvs), uv_edges(&extended));
                if (0..3).any(|k| own[k] > ACROSS_A_CUT * by_centre[k] + tolerance) {
                    corner_uvs = extended;
                    if let (Some(list), Some(lm)) = (&mut corner_lightmap, &fine.lightmap_uvs) {
                        for (k, uv) in list.iter_mut().enumerate() {
                            *uv = charts.uv_extended(centre, positions[k], lm).unwrap_or(*uv);
                        }
                    }
                }
            }
        }
        for (k, &v) in corners.iter().enumerate() {
            let uv = corner_uvs[k];
            let made = vertices_of.entry((v, chart)).or_default();
            let near = |&&n: &&u32| {
                Vec2::from(out_uvs[n as usize])
                    .as_dvec2()
                    .distance(Vec2::from(uv).as_dvec2())
                    <= tolerance
            };
            let vertex = match made.iter().find(near) {
                Some(&n) => n,
                None => {
                    let n = out.vertex_points.len() as u32;
                    out.vertex_points.push(coarse.vertex_points[v as usize]);
                    out.normals.push(coarse.normals[v as usize]);
                    out_uvs.push(uv);
                    if let (Some(list), Some(lm)) = (&mut out_lightmap, &corner_lightmap) {
                        list.push(lm[k]);
                    }
                    made.push(n);
                    n
                }
            };
            out.triangles[t][k] = vertex;
        }
    }
    out.uvs = Some(out_uvs);
    out.lightmap_uvs = out_lightmap;
    out.triangle_charts = Some(triangle_charts);
    out.uv_resolution = fine.uv_resolution;
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A cylinder's side, `n` segments around and `m` along, as one face with one chart whose
    /// UVs are its unrolling (u along the circumference, v along the axis, both in [0, 1]).
    fn cylinder(n: u32, m: u32, with_uv: bool) -> Mesh {
        let mut mesh = Mesh::default();
        for j in 0..=m {
            for i in 0..=n {
                let a = std::f64::consts::TAU * i as f64 / n as f64;
                let z = j as f64 / m as f64;
                mesh.points.push([a.cos() as f32, a.sin() as f32, z as f32]);
                mesh.vertex_points.push(mesh.points.len() as u32 - 1);
                mesh.normals.push([a.cos() as f32, a.sin() as f32, 0.0]);
            }
        }
        let at = |i: u32, j: u32| j * (n + 1) + i;
        for j in 0..m {
            for i in 0..n {
                mesh.triangles
                    .push([at(i, j), at(i + 1, j), at(i + 1, j + 1)]);
                mesh.triangles
                    .push([at(i, j), at(i + 1, j + 1), at(i, j + 1)]);
            }
        }
        mesh.triangle_faces = vec![0; mesh.triangles.len()];
        mesh.face_count = 1;
        if with_uv {
            let uvs = (0..=m)
                .flat_map(|j| (0..=n).map(move |i| [i as f32 / n as f32, j as f32 / m as f32]))
                .collect();
            mesh.uvs = Some(uvs);
            mesh.triangle_charts = Some(vec![0; mesh.triangles.len()]);
            mesh.uv_resolution = 512;
        }
        mesh
    }

    #[test]
    fn a_coarser_mesh_gets_the_fine_mesh_s_texture_positions() {
        let fine = cylinder(64, 8, true);
        // Welded across the seam, as the welder leaves a closed face: one vertex on both sides.
        let mut coarse = cylinder(16, 2, false);
        for t in &mut coarse.triangles {
            for v in t.iter_mut() {
                if *v % 17 == 16 {
                    *v -= 16;
                }
            }
        }
        let out = transfer(&fine, &coarse).unwrap();
        // The seam's three vertices are split, one per side.
        let used: std::collections::HashSet<u32> =
            out.triangles.iter().flatten().copied().collect();
        assert_eq!(used.len(), 17 * 3);
        let uvs = out.uvs.as_ref().unwrap();
        assert_eq!(out.triangles.len(), coarse.triangles.len());
        assert_eq!(out.uv_resolution, 512);
        // Every coarse node is a fine node (16 divides 64, 2 divides 8): its UV is the fine
        // node's exactly, up to f32; and u grows with the angle except at the seam.
        for (v, &p) in out.vertex_points.iter().enumerate() {
            let [x, y, z] = out.points[p as usize];
            let angle = (y as f64).atan2(x as f64).rem_euclid(std::f64::consts::TAU);
            let u = uvs[v][0] as f64;
            let expected_u = angle / std::f64::consts::TAU;
            assert!(
                (u - expected_u).abs() < 1e-4 || (u - 1.0).abs() < 1e-4 && expected_u < 1e-4,
                "u {u} at angle {angle}"
            );
            assert!((uvs[v][1] - z).abs() < 1e-5, "v {} at z {z}", uvs[v][1]);
        }
        // No coarse triangle is flipped in the texture.
        for t in 0..out.triangles.len() {
            let [a, b, c] = out.corner_uvs(uvs, t);
            assert!((b - a).perp_dot(c - a) > 0.0, "triangle {t} flipped");
        }
    }

    #[test]
    fn a_coarse_triangle_across_a_cut_inside_the_chart_does_not_span_the_atlas() {
        // The fine chart is cut open at angle 0; the coarse mesh's nodes sit half a segment
        // off, so its triangles there have corners on both sides of the cut.
        let fine = cylinder(64, 8, true);
        let (n, m) = (16u32, 2u32);
        let mut coarse = Mesh::default();
        for j in 0..=m {
            for i in 0..n {
                let a = std::f64::consts::TAU * (i as f64 + 0.5) / n as f64;
                let z = j as f64 / m as f64;
                coarse
                    .points
                    .push([a.cos() as f32, a.sin() as f32, z as f32]);
                coarse.vertex_points.push(coarse.points.len() as u32 - 1);
                coarse.normals.push([a.cos() as f32, a.sin() as f32, 0.0]);
            }
        }
        let at = |i: u32, j: u32| j * n + i % n;
        for j in 0..m {
            for i in 0..n {
                coarse
                    .triangles
                    .push([at(i, j), at(i + 1, j), at(i + 1, j + 1)]);
                coarse
                    .triangles
                    .push([at(i, j), at(i + 1, j + 1), at(i, j + 1)]);
            }
        }
        coarse.triangle_faces = vec![0; coarse.triangles.len()];
        coarse.face_count = 1;
        let out = transfer(&fine, &coarse).unwrap();
        let uvs = out.uvs.as_ref().unwrap();
        for t in 0..out.triangles.len() {
            // u is the angle over 2π, v the height: a texture edge is never longer than its
            // edge on the part.
            let [a, b, c] = out.corner_uvs(uvs, t);
            let p = out.corner_positions(t);
            let on_part = (0..3).map(|k| p[k].distance(p[(k + 1) % 3])).sum::<f64>();
            let in_texture = a.distance(b) + b.distance(c) + c.distance(a);
            assert!(
                in_texture <= on_part * 1.01,
                "triangle {t}: {in_texture} in the texture, {on_part} on the part"
            );
            assert!((b - a).perp_dot(c - a) > 0.0, "triangle {t} flipped");
        }
    }

    #[test]
    fn the_chart_of_each_coarse_triangle_is_the_one_of_its_face_nearby() {
        // The fine mesh split into two charts by angle, as a face halved to its stretch bound.
        let mut fine = cylinder(32, 4, true);
        let charts: Vec<u32> = (0..fine.triangles.len())
            .map(|t| {
                let c = fine.corner_positions(t);
                u32::from((c[0] + c[1] + c[2]).y < 0.0)
            })
            .collect();
        fine.triangle_charts = Some(charts);
        let out = transfer(&fine, &cylinder(8, 1, false)).unwrap();
        for (t, &chart) in out.triangle_charts.as_ref().unwrap().iter().enumerate() {
            let c = out.corner_positions(t);
            assert_eq!(
                chart,
                u32::from((c[0] + c[1] + c[2]).y < 0.0),
                "triangle {t}"
            );
        }
    }

    #[test]
    fn the_nearest_point_of_a_triangle() {
        let t = [DVec3::ZERO, DVec3::X, DVec3::Y];
        assert_eq!(
            closest_barycentric(t, DVec3::new(-1.0, -1.0, 0.0)),
            [1.0, 0.0, 0.0]
        );
        assert_eq!(
            closest_barycentric(t, DVec3::new(0.5, -1.0, 0.0)),
            [0.5, 0.5, 0.0]
        );
        let inside = closest_barycentric(t, DVec3::new(0.25, 0.25, 3.0));
        assert!((inside[1] - 0.25).abs() < 1e-12 && (inside[2] - 0.25).abs() < 1e-12);
    }

    #[test]
    fn no_uvs_to_give_no_result() {
        assert!(transfer(&cylinder(8, 1, false), &cylinder(8, 1, false)).is_none());
    }
}
