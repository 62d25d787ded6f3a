//! T-junctions removed before welding: where the copies of one B-rep edge in its faces disagree
//! — a node in one face's copy that the other's lacks (the fallback triangulation splits both
//! edges where their discretizations cross in (u, v), and the neighbour keeps the edge whole) —
//! the node is added to the copy that lacks it, on the segment it lies on, and the triangle on
//! that segment is split in two there. Then every copy has the same nodes, [`crate::weld`] pairs
//! them, and the mesh has no crack where the copies met.
//!
//! Input: a [`RawPartMesh`] in model units and how far a node may lie from a segment and still
//! be on it. Cost: O(k²) per edge whose copies disagree (k nodes), nothing for the others.

use crate::raw::RawPartMesh;
use glam::DVec3;
use std::collections::HashMap;

/// Adds to each copy of an edge the nodes another copy has and it lacks (within `tolerance` of
/// one of its segments, and not at one of its nodes), splitting the triangles on those
/// segments. Returns how many nodes were added. Copies whose nodes are out
/// of range, and degenerated edges (all one point), are left alone.
pub fn conform_edges(raw: &mut RawPartMesh, tolerance: f64) -> usize {
    let mut by_edge: HashMap<u32, Vec<usize>> = HashMap::new();
    for (i, e) in raw.edges.iter().enumerate() {
        let Some(face) = raw.faces.get(e.face as usize) else {
            continue;
        };
        let in_range = e.nodes.iter().all(|&n| (n as usize) < face.positions.len());
        if !e.degenerated && e.nodes.len() >= 2 && in_range {
            by_edge.entry(e.edge).or_default().push(i);
        }
    }
    let mut ids: Vec<u32> = by_edge.keys().copied().collect();
    ids.sort_unstable();
    let mut added = 0;
    for id in ids {
        let copies = &by_edge[&id];
        if copies.len() < 2 {
            continue;
        }
        let counts: Vec<usize> = copies.iter().map(|&c| raw.edges[c].nodes.len()).collect();
        if counts.iter().all(|&n| n == counts[0]) {
            continue;
        }
        for &to in copies {
            for &from in copies {
                if from != to {
                    added += add_missing(raw, from, to, tolerance);
                }
            }
        }
    }
    added
}

/// Two nodes closer than this share of the tolerance are one.
const SAME: f64 = 1e-6;
/// A node this close to a segment's end (as a share of the segment) is not put on it: the
/// triangles it would split off are slivers, which flatten badly; the weld matches it to the
/// end by position instead.
const ENDS: f64 = 0.05;

fn node_position(raw: &RawPartMesh, copy: usize, k: usize) -> DVec3 {
    let e = &raw.edges[copy];
    DVec3::from(raw.faces[e.face as usize].positions[e.nodes[k] as usize])
}

/// Adds to copy `to` the nodes of copy `from` it lacks; returns how many.
fn add_missing(raw: &mut RawPartMesh, from: usize, to: usize, tolerance: f64) -> usize {
    let wanted: Vec<DVec3> = (0..raw.edges[from].nodes.len())
        .map(|k| node_position(raw, from, k))
        .collect();
    let mut added = 0;
    for q in wanted {
        let n = raw.edges[to].nodes.len();
        let nodes: Vec<DVec3> = (0..n).map(|k| node_position(raw, to, k)).collect();
        // Shared nodes are copies of one point; a node merely near another (within the chord
        // of a tangency) is a different one, which matching by position would stitch to it.
        if nodes.iter().any(|p| p.distance(q) <= SAME * tolerance) {
            continue;
        }
        // The segment it lies on, and where along it.
        let on = (0..n - 1)
            .map(|k| {
                let (a, b) = (nodes[k], nodes[k + 1]);
                let ab = b - a;
                let t =
                    ((q - a).dot(ab) / ab.length_squared().max(f64::MIN_POSITIVE)).clamp(0.0, 1.0);
                (k, t, q.distance(a + t * ab))
            })
            .filter(|&(_, t, d)| d <= tolerance && t > ENDS && t < 1.0 - ENDS)
            .min_by(|x, y| x.2.total_cmp(&y.2));
        if let Some((k, t, _)) = on {
            if split_segment(raw, to, k, q, t) {
                added += 1;
            }
        }
    }
    added
}

/// Puts a node at `q` (a fraction `t` along segment `k` of copy `copy`) into the copy's face and
/// the copy, splitting each triangle of the face on that segment; false when no triangle has
/// the segment (the node would weld to nothing).
fn split_segment(raw: &mut RawPartMesh, copy: usize, k: usize, q: DVec3, t: f64) -> bool {
    let (f, a, b) = {
        let e = &raw.edges[copy];
        (e.face as usize, e.nodes[k], e.nodes[k + 1])
    };
    let face = &mut raw.faces[f];
    let sides: Vec<usize> = face
        .triangles
        .iter()
        .enumerate()
        .filter(|(_, tri)| tri.contains(&a) && tri.contains(&b))
        .map(|(i, _)| i)
        .collect();
    if sides.is_empty() {
        return false;
    }
    let m = face.positions.len() as u32;
    face.positions.push(q.to_array());
    let (na, nb) = (
        glam::Vec3::from(face.normals[a as usize]),
        glam::Vec3::from(face.normals[b as usize]),
    );
    let n = na.lerp(nb, t as f32).try_normalize().unwrap_or(na);
    face.normals.push(n.to_array());
    let (ua, ub) = (face.uvs[a as usize], face.uvs[b as usize]);
    face.uvs
        .push([ua[0] + (ub[0] - ua[0]) * t, ua[1] + (ub[1] - ua[1]) * t]);
    for i in sides {
        let tri = face.triangles[i];
        // Rotated so the segment comes first in the triangle's own winding.
        let r = (0..3)
            .find(|&r| {
                let (p, s) = (tri[r], tri[(r + 1) % 3]);
                (p == a && s == b) || (p == b && s == a)
            })
            .unwrap_or(0);
        let (p, s, o) = (tri[r], tri[(r + 1) % 3], tri[(r + 2) % 3]);
        face.triangles[i] = [p, m, o];
        face.triangles.push([m, s, o]);
    }
    raw.edges[copy].nodes.insert(k + 1, m);
    true
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::raw::{RawEdgeNodes, RawFace};
    use crate::weld::weld;

    /// Two faces sharing the edge (0,0,0)–(2,0,0): face 0's copy has a middle node, face 1's
    /// not.
    fn t_junction() -> RawPartMesh {
        let up = [0.0f32, 0.0, 1.0];
        let face0 = RawFace {
            positions: vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [2.0, 0.0, 0.0],
                [1.0, 1.0, 0.0],
            ],
            normals: vec![up; 4],
            uvs: vec![[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [1.0, 1.0]],
            triangles: vec![[0, 1, 3], [1, 2, 3]],
            ..RawFace::default()
        };
        let face1 = RawFace {
            positions: vec![[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [1.0, -1.0, 0.0]],
            normals: vec![up; 3],
            uvs: vec![[0.0, 0.0], [4.0, 0.0], [2.0, -2.0]],
            triangles: vec![[0, 2, 1]],
            ..RawFace::default()
        };
        RawPartMesh {
            faces: vec![face0, face1],
            edges: vec![
                RawEdgeNodes {
                    face: 0,
                    edge: 7,
                    degenerated: false,
                    nodes: vec![0, 1, 2],
                },
                RawEdgeNodes {
                    face: 1,
                    edge: 7,
                    degenerated: false,
                    nodes: vec![0, 1],
                },
            ],
            ..RawPartMesh::default()
        }
    }

    #[test]
    fn a_node_one_copy_lacks_is_added_and_its_triangle_split() {
        let mut raw = t_junction();
        // Welded as they are, the middle node hangs: the long edge of face 1 and the two
        // halves of face 0 are all boundary.
        let before = weld(&raw, 30.0, 1e-9).check().boundary_edges;
        assert_eq!(conform_edges(&mut raw, 1e-6), 1);
        assert_eq!(raw.edges[1].nodes, vec![0, 3, 1]);
        let face1 = &raw.faces[1];
        assert_eq!(face1.triangles, vec![[1, 3, 2], [3, 0, 2]]);
        // Winding kept, position and (u, v) where the segment says.
        assert_eq!(face1.positions[3], [1.0, 0.0, 0.0]);
        assert_eq!(face1.uvs[3], [2.0, 0.0]);
        let after = weld(&raw, 30.0, 1e-9).check().boundary_edges;
        assert_eq!((before, after), (7, 4), "the outline only is left open");
        // A second pass finds nothing to add.
        assert_eq!(conform_edges(&mut raw, 1e-6), 0);
    }

    #[test]
    fn copies_that_agree_or_nodes_off_the_edge_change_nothing() {
        let mut raw = t_junction();
        raw.faces[0].positions[1] = [1.0, 0.5, 0.0];
        let unchanged = raw.clone();
        assert_eq!(conform_edges(&mut raw, 1e-6), 0);
        assert_eq!(raw, unchanged);
    }

    #[test]
    fn a_node_near_another_within_the_tolerance_is_still_added() {
        // Near a tangency two different points lie within the chord of each other: the middle
        // node moved to 0.2 from the end is added (tolerance 0.5), not taken for the end...
        let mut raw = t_junction();
        raw.faces[0].positions[1] = [0.2, 0.0, 0.0];
        assert_eq!(conform_edges(&mut raw, 0.5), 1);
        assert_eq!(raw.faces[1].positions[3], [0.2, 0.0, 0.0]);
        assert_eq!(raw.edges[1].nodes, vec![0, 3, 1]);
        // ...but one at 2 % of the segment would split off slivers: left to the weld.
        let mut raw = t_junction();
        raw.faces[0].positions[1] = [0.04, 0.0, 0.0];
        assert_eq!(conform_edges(&mut raw, 0.5), 0);
    }
}
