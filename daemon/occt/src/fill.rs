//! Triangles for a face BRepMesh leaves empty, in the face's parameter plane: a constrained
//! Delaunay triangulation (spade) of its boundary loops, inner loops as holes.
//!
//! The kernel side (`cpp/fill.cpp`) gathers the boundary — the nodes the neighbouring faces'
//! meshes already put on the shared edges, so the filled face welds to them without a crack —
//! scales (u, v) to the surface's metric, and calls [`triangulate_uv`] once per refinement
//! round with the points it wants added (where a triangle strays from the surface). Here only
//! the plane geometry happens: no surface, no OpenCascade.

use crate::bridge::ffi::XUvTriangulation;
use spade::handles::FixedFaceHandle;
use spade::{
    AngleLimit, ConstrainedDelaunayTriangulation, HasPosition, Point2, RefinementParameters,
    Triangulation,
};
use std::collections::VecDeque;

/// A point of the triangulation and its index in the caller's list (`u32::MAX` for one that
/// spade's refinement added).
#[derive(Debug, Clone, Copy)]
struct Node {
    position: Point2<f64>,
    index: u32,
}

impl HasPosition for Node {
    type Scalar = f64;
    fn position(&self) -> Point2<f64> {
        self.position
    }
}

impl From<Point2<f64>> for Node {
    fn from(position: Point2<f64>) -> Node {
        Node {
            position,
            index: u32::MAX,
        }
    }
}

type Cdt = ConstrainedDelaunayTriangulation<Node>;

/// Triangles over `points` ((u, v) pairs) inside the boundary loops: the first
/// `loop_ends.last()` points are the loops, each closed implicitly (loop `i` runs from
/// `loop_ends[i - 1]` to `loop_ends[i]`), the rest are interior points to include. A point is
/// inside when it has an odd number of loops around it, so inner loops are holes whichever way
/// they run; where two loop segments cross, both are split at the crossing (a point added) and
/// the sliver between them is outside. With `refine_angle_deg` > 0, spade's Delaunay
/// refinement adds up to `max_added` points (never on the loops, which must stay as the
/// neighbours have them) until no inside triangle has an angle under it or, with a positive
/// `max_area`, an area over that. Returns every point (the given ones first, in their order —
/// a coordinate too close to zero for spade made zero — then the added ones) and the inside
/// triangles, counter-clockwise.
pub(crate) fn triangulate_uv(
    points: &[f64],
    loop_ends: &[u32],
    refine_angle_deg: f64,
    max_area: f64,
    max_added: u32,
) -> Result<XUvTriangulation, String> {
    // Called from C++: a panic must not unwind into it. spade asserts on some degenerate
    // constraint layouts (segments overlapping along a line); that face stays unfilled, and
    // the assertion is not printed as if the program had failed.
    quiet_panics();
    QUIET.with(|q| q.set(true));
    let result = std::panic::catch_unwind(|| {
        triangulate(points, loop_ends, refine_angle_deg, max_area, max_added)
    });
    QUIET.with(|q| q.set(false));
    result.unwrap_or_else(|_| Err("the triangulator gave up on its boundary".into()))
}

thread_local! {
    /// Set while this thread triangulates: its panics are answers, not crashes.
    static QUIET: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Puts a panic hook before the one there is that says nothing for a thread in [`QUIET`].
fn quiet_panics() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if !QUIET.with(|q| q.get()) {
                previous(info);
            }
        }));
    });
}

fn triangulate(
    points: &[f64],
    loop_ends: &[u32],
    refine_angle_deg: f64,
    max_area: f64,
    max_added: u32,
) -> Result<XUvTriangulation, String> {
    if !points.len().is_multiple_of(2) {
        return Err("an odd number of coordinates".into());
    }
    let count = points.len() / 2;
    let boundary = loop_ends.last().map_or(0, |&e| e as usize);
    if boundary > count || loop_ends.windows(2).any(|w| w[0] > w[1]) {
        return Err("loop ends out of order or past the points".into());
    }
    let mut cdt = Cdt::new();
    let mut handles = Vec::with_capacity(count);
    let mut out_points = points.to_vec();
    for (i, p) in out_points.chunks_exact_mut(2).enumerate() {
        if !(p[0].is_finite() && p[1].is_finite()) {
            return Err(format!("point {i} is not finite"));
        }
        // spade refuses magnitudes below its smallest (about 1e-43, where its exact predicates
        // would underflow): a parameter that close to zero is zero.
        for x in p.iter_mut() {
            if x.abs() < spade::MIN_ALLOWED_VALUE {
                *x = 0.0;
            }
        }
        let node = Node {
            position: Point2::new(p[0], p[1]),
            index: i as u32,
        };
        // A point at the place of an earlier one (a loop's closing node) is that one: spade
        // keeps one vertex per position.
        let handle = match cdt.locate_vertex(node.position) {
            Some(earlier) => earlier.fix(),
            None => cdt
                .insert(node)
                .map_err(|e| format!("point {i} ({}, {}): {e:?}", p[0], p[1]))?,
        };
        handles.push(handle);
    }
    let mut start = 0usize;
    for &end in loop_ends {
        let end = end as usize;
        for k in start..end {
            let (a, b) = (
                handles[k],
                handles[if k + 1 == end { start } else { k + 1 }],
            );
            if a == b {
                continue;
            }
            if cdt.can_add_constraint(a, b) {
                cdt.add_constraint(a, b);
            } else {
                // Two edges' discretizations cross in (u, v): a coarse chord cutting a
                // finely sampled edge it meets at a tangent (why BRepMesh gave up). Both are
                // split where they cross; the sliver between them is left out by parity.
                cdt.add_constraint_and_split(a, b, Node::from);
            }
        }
        start = end;
    }
    if refine_angle_deg > 0.0 && boundary > 0 {
        let mut parameters = RefinementParameters::new()
            .exclude_outer_faces(true)
            .keep_constraint_edges()
            .with_angle_limit(AngleLimit::from_deg(refine_angle_deg))
            .with_max_additional_vertices(max_added as usize);
        if max_area > 0.0 {
            parameters = parameters.with_max_allowed_area(max_area);
        }
        cdt.refine(parameters);
    }
    // Indices for the points refinement added, after the given ones.
    let fixed: Vec<_> = cdt.fixed_vertices().collect();
    for v in fixed {
        if cdt.vertex(v).data().index == u32::MAX {
            let p = cdt.vertex(v).position();
            cdt.vertex_data_mut(v).index = (out_points.len() / 2) as u32;
            out_points.extend([p.x, p.y]);
        }
    }
    let inside = inside_faces(&cdt);
    let mut triangles = Vec::with_capacity(3 * inside.len());
    for f in inside {
        for v in cdt.face(f).vertices() {
            triangles.push(v.data().index);
        }
    }
    Ok(XUvTriangulation {
        points: out_points,
        triangles,
    })
}

/// The inner faces with an odd number of constraint edges between them and the outside: a
/// flood fill from the convex hull that flips at every constraint it crosses.
fn inside_faces(cdt: &Cdt) -> Vec<FixedFaceHandle<spade::handles::InnerTag>> {
    let mut parity: Vec<Option<bool>> = vec![None; cdt.num_all_faces()];
    let mut queue = VecDeque::new();
    for edge in cdt.convex_hull() {
        // The hull edge's other side is an inner face, entered across the edge.
        if let Some(face) = edge.rev().face().as_inner() {
            let odd = edge.is_constraint_edge();
            let slot = &mut parity[face.fix().index()];
            if slot.is_none() {
                *slot = Some(odd);
                queue.push_back((face.fix(), odd));
            }
        }
    }
    while let Some((face, odd)) = queue.pop_front() {
        for edge in cdt.face(face).adjacent_edges() {
            let Some(next) = edge.rev().face().as_inner() else {
                continue;
            };
            let slot = &mut parity[next.fix().index()];
            if slot.is_none() {
                let flipped = odd ^ edge.is_constraint_edge();
                *slot = Some(flipped);
                queue.push_back((next.fix(), flipped));
            }
        }
    }
    cdt.fixed_inner_faces()
        .filter(|f| parity[f.index()] == Some(true))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn area(points: &[f64], t: &[u32]) -> f64 {
        let p = |i: u32| (points[2 * i as usize], points[2 * i as usize + 1]);
        let (a, b, c) = (p(t[0]), p(t[1]), p(t[2]));
        ((b.0 - a.0) * (c.1 - a.1) - (b.1 - a.1) * (c.0 - a.0)) / 2.0
    }

    /// A 4 × 4 square with a 2 × 2 hole, the hole's loop running the same way as the outer one
    /// (inside is by parity, not by direction).
    fn square_with_hole() -> (Vec<f64>, Vec<u32>) {
        let points = vec![
            0.0, 0.0, 4.0, 0.0, 4.0, 4.0, 0.0, 4.0, // outer
            1.0, 1.0, 3.0, 1.0, 3.0, 3.0, 1.0, 3.0, // hole
        ];
        (points, vec![4, 8])
    }

    #[test]
    fn a_face_with_a_hole_is_covered_but_for_the_hole() {
        let (points, ends) = square_with_hole();
        let out = triangulate_uv(&points, &ends, 0.0, 0.0, 0).unwrap();
        assert_eq!(out.points, points, "no point added without refinement");
        let total: f64 = out.triangles.chunks(3).map(|t| area(&out.points, t)).sum();
        assert!((total - 12.0).abs() < 1e-9, "area {total}");
        for t in out.triangles.chunks(3) {
            assert!(area(&out.points, t) > 0.0, "{t:?} not counter-clockwise");
        }
        // Every loop segment is an edge of exactly one inside triangle (the boundary of the
        // covered region is the loops, each once).
        let mut edges = std::collections::HashMap::new();
        for t in out.triangles.chunks(3) {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                *edges.entry((a.min(b), a.max(b))).or_insert(0) += 1;
            }
        }
        for (start, end) in [(0u32, 4u32), (4, 8)] {
            for k in start..end {
                let n = if k + 1 == end { start } else { k + 1 };
                assert_eq!(
                    edges.get(&(k.min(n), k.max(n))),
                    Some(&1),
                    "segment {k}-{n}"
                );
            }
        }
    }

    /// The smallest angle of the triangles, degrees.
    fn smallest_angle(points: &[f64], triangles: &[u32]) -> f64 {
        let p = |i: u32| (points[2 * i as usize], points[2 * i as usize + 1]);
        let mut smallest = 180f64;
        for t in triangles.chunks(3) {
            for k in 0..3 {
                let (a, b, c) = (p(t[k]), p(t[(k + 1) % 3]), p(t[(k + 2) % 3]));
                let (u, v) = ((b.0 - a.0, b.1 - a.1), (c.0 - a.0, c.1 - a.1));
                let cos = (u.0 * v.0 + u.1 * v.1) / (u.0.hypot(u.1) * v.0.hypot(v.1));
                smallest = smallest.min(cos.clamp(-1.0, 1.0).acos().to_degrees());
            }
        }
        smallest
    }

    #[test]
    fn refinement_adds_points_inside_and_keeps_the_loops() {
        // A 10 × 10 square with a node every unit along its sides, as a neighbour's mesh
        // leaves them: without inside points its triangles are fans of slivers.
        let mut points = Vec::new();
        for side in 0..4 {
            for k in 0..10 {
                let t = k as f64;
                points.extend(match side {
                    0 => [t, 0.0],
                    1 => [10.0, t],
                    2 => [10.0 - t, 10.0],
                    _ => [0.0, 10.0 - t],
                });
            }
        }
        let plain = triangulate_uv(&points, &[40], 0.0, 0.0, 0).unwrap();
        let out = triangulate_uv(&points, &[40], 25.0, 0.0, 1000).unwrap();
        assert_eq!(&out.points[..80], &points[..]);
        assert!(out.points.len() > 80, "refinement added nothing");
        let total: f64 = out.triangles.chunks(3).map(|t| area(&out.points, t)).sum();
        assert!((total - 100.0).abs() < 1e-9, "area {total}");
        // Nothing was put on or outside the loop: the neighbours' nodes stay the only ones.
        for p in out.points[80..].chunks(2) {
            assert!(p.iter().all(|&x| x > 1e-9 && x < 10.0 - 1e-9), "{p:?}");
        }
        let (before, after) = (
            smallest_angle(&plain.points, &plain.triangles),
            smallest_angle(&out.points, &out.triangles),
        );
        assert!(
            after > before && after >= 20.0,
            "smallest angle {before} -> {after}"
        );
    }

    #[test]
    fn interior_points_are_used_and_a_closing_duplicate_is_the_first_node() {
        // The loop repeats its first node at its end (as a wire walked round does).
        let points = vec![0.0, 0.0, 2.0, 0.0, 2.0, 2.0, 0.0, 2.0, 0.0, 0.0, 1.0, 1.0];
        let out = triangulate_uv(&points, &[5], 0.0, 0.0, 0).unwrap();
        assert_eq!(
            out.triangles.len() / 3,
            4,
            "the centre splits the square in four"
        );
        assert!(out.triangles.contains(&5));
        assert!(
            !out.triangles.contains(&4),
            "the duplicate stands for node 0"
        );
    }

    #[test]
    fn crossing_segments_are_split_and_bad_points_refused() {
        // A bow tie: its two triangles meet at the crossing, which is added.
        let points = vec![0.0, 0.0, 2.0, 2.0, 2.0, 0.0, 0.0, 2.0];
        let out = triangulate_uv(&points, &[4], 0.0, 0.0, 0).unwrap();
        assert_eq!(out.points.len(), 10, "{:?}", out.points);
        assert!((out.points[8] - 1.0).abs() < 1e-12 && (out.points[9] - 1.0).abs() < 1e-12);
        let total: f64 = out.triangles.chunks(3).map(|t| area(&out.points, t)).sum();
        assert!((total - 2.0).abs() < 1e-9, "area {total}");
        let err = triangulate_uv(&[0.0, f64::NAN], &[1], 0.0, 0.0, 0).unwrap_err();
        assert!(err.contains("point 0"), "{err}");
        assert!(triangulate_uv(&[0.0, 0.0], &[2], 0.0, 0.0, 0).is_err());
    }
}
