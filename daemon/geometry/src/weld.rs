//! Welding per-face triangulations into one crack-free part mesh, with crease-aware normals.
//!
//! BRepMesh discretizes each B-rep edge once and reuses those nodes in every face the edge
//! bounds; the kernel reports, per face and edge, which face nodes lie on the edge, in the
//! edge's parameter order ([`RawEdgeNodes`]). Welding unites the k-th node of every copy of an
//! edge (a union-find over all face nodes), so faces meet exactly and a closed solid gives a
//! mesh without boundary edges. Seam edges (a cylinder's) appear twice in one face and weld the
//! same way; all nodes of a degenerated edge (a cone's apex) become one point. A part the kernel
//! reports no edges for (faces read from a file's tessellated geometry) is welded where nodes of
//! different faces have the same coordinates ([`weld_coincident`]).
//!
//! Normals stay smooth inside a face (they are the exact surface normals) and are split where
//! faces meet at an angle above the crease angle: at each welded point, face corners whose
//! normals are within the crease angle share one vertex.
//!
//! Input: a [`RawPartMesh`] in model units. Output: a [`Mesh`]. Cost: O(n α(n)) for n face
//! nodes, plus O(k²) per edge whose copies disagree in node count (then matched by position).

use crate::mesh::Mesh;
use crate::raw::{RawEdgeNodes, RawFace, RawPartMesh};
use glam::{DVec3, Vec3};
use petgraph::unionfind::UnionFind;
use std::collections::HashMap;

/// Welds `raw` into one mesh. `crease_deg` is the angle above which normals split; `tolerance`
/// (model units) is how far apart two copies of an edge node may be and still be matched when
/// their counts disagree.
pub fn weld(raw: &RawPartMesh, crease_deg: f64, tolerance: f64) -> Mesh {
    weld_with_map(raw, crease_deg, tolerance).0
}

/// How a welded mesh relates to the kernel's per-face nodes (what UV charts are built from).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct WeldMap {
    /// Per face, the global index of its first node (plus the total at the end).
    pub offsets: Vec<usize>,
    /// Per welded triangle, the global face-node index of each corner.
    pub triangle_nodes: Vec<[u32; 3]>,
    /// Per global face node, its vertex in the welded mesh.
    pub node_vertex: Vec<u32>,
}

impl WeldMap {
    /// The face and its local node index of global node `g`.
    pub fn face_node(&self, g: u32) -> (usize, usize) {
        let g = g as usize;
        let f = self.offsets.partition_point(|&o| o <= g) - 1;
        (f, g - self.offsets[f])
    }
}

/// For a part whose kernel reported no edges (faces read from a file's tessellated geometry):
/// nodes of different faces at bit-identical coordinates are united, as the file's
/// tessellation gave neighbouring faces the very same boundary points. Nothing is matched
/// within a tolerance: without edges there is no telling a crack from a gap.
fn weld_coincident(raw: &RawPartMesh, offsets: &[usize], sets: &mut UnionFind<usize>) {
    let mut first: HashMap<[u64; 3], (usize, usize)> = HashMap::new();
    for (f, face) in raw.faces.iter().enumerate() {
        for (k, p) in face.positions.iter().enumerate() {
            let g = offsets[f] + k;
            // + 0.0 makes −0.0 the same key as 0.0.
            match first.entry(p.map(|x| (x + 0.0).to_bits())) {
                std::collections::hash_map::Entry::Occupied(e) => {
                    let &(face_of_first, g_first) = e.get();
                    if face_of_first != f {
                        sets.union(g_first, g);
                    }
                }
                std::collections::hash_map::Entry::Vacant(e) => {
                    e.insert((f, g));
                }
            }
        }
    }
}

/// [`weld`], also returning the [`WeldMap`].
pub fn weld_with_map(raw: &RawPartMesh, crease_deg: f64, tolerance: f64) -> (Mesh, WeldMap) {
    let mut offsets = Vec::with_capacity(raw.faces.len() + 1);
    let mut total = 0usize;
    for face in &raw.faces {
        offsets.push(total);
        total += face.positions.len();
    }
    offsets.push(total);
    let position = |g: usize| -> DVec3 {
        let f = offsets.partition_point(|&o| o <= g) - 1;
        DVec3::from(raw.faces[f].positions[g - offsets[f]])
    };

    let mut sets = UnionFind::<usize>::new(total);
    let mut by_edge: HashMap<u32, Vec<&RawEdgeNodes>> = HashMap::new();
    for e in &raw.edges {
        if (e.face as usize) >= raw.faces.len() {
            continue;
        }
        by_edge.entry(e.edge).or_default().push(e);
    }
    let global = |e: &RawEdgeNodes, k: usize| offsets[e.face as usize] + e.nodes[k] as usize;
    let valid = |e: &RawEdgeNodes| {
        let n = raw.faces[e.face as usize].positions.len();
        e.nodes.iter().all(|&i| (i as usize) < n)
    };
    let mut edge_ids: Vec<_> = by_edge.keys().copied().collect();
    edge_ids.sort_unstable();
    for id in edge_ids {
        let copies: Vec<&RawEdgeNodes> =
            by_edge[&id].iter().copied().filter(|e| valid(e)).collect();
        for e in &copies {
            if e.degenerated {
                for k in 1..e.nodes.len() {
                    sets.union(global(e, 0), global(e, k));
                }
            }
        }
        let Some((first, rest)) = copies.split_first() else {
            continue;
        };
        for other in rest {
            if other.nodes.len() == first.nodes.len() && !other.nodes.is_empty() {
                // Same discretization: pair in order, or reversed if the ends say so.
                let n = first.nodes.len();
                let start = position(global(first, 0));
                let forward = start.distance(position(global(other, 0)))
                    <= start.distance(position(global(other, n - 1)));
                for k in 0..n {
                    let j = if forward { k } else { n - 1 - k };
                    sets.union(global(first, k), global(other, j));
                }
            } else {
                for j in 0..other.nodes.len() {
                    let p = position(global(other, j));
                    let nearest = (0..first.nodes.len())
                        .map(|k| (k, p.distance(position(global(first, k)))))
                        .min_by(|a, b| a.1.total_cmp(&b.1));
                    if let Some((k, d)) = nearest {
                        if d <= tolerance {
                            sets.union(global(first, k), global(other, j));
                        }
                    }
                }
            }
        }
    }

    if raw.edges.is_empty() {
        weld_coincident(raw, &offsets, &mut sets);
    }

    // Points: one per set, in order of first appearance; a point's position is its first
    // node's, so it comes from the first face that has it.
    let mut point_of_root = vec![u32::MAX; total];
    let mut points = Vec::new();
    let mut node_point = vec![0u32; total];
    for (g, slot) in node_point.iter_mut().enumerate() {
        let root = sets.find_mut(g);
        if point_of_root[root] == u32::MAX {
            point_of_root[root] = points.len() as u32;
            points.push(position(g).as_vec3().to_array());
        }
        *slot = point_of_root[root];
    }

    // Vertices: per point, clusters of corner normals within the crease angle.
    let cos_crease = crease_deg.to_radians().cos() as f32;
    let mut clusters: Vec<Vec<u32>> = vec![Vec::new(); points.len()];
    let mut vertex_points = Vec::new();
    let mut normal_sums: Vec<Vec3> = Vec::new();
    let mut first_normals: Vec<Vec3> = Vec::new();
    let mut node_vertex = vec![0u32; total];
    for (f, face) in raw.faces.iter().enumerate() {
        let face_normals = usable_normals(face);
        for (i, n) in face_normals.iter().enumerate() {
            let g = offsets[f] + i;
            let p = node_point[g] as usize;
            let found = clusters[p]
                .iter()
                .copied()
                .find(|&v| first_normals[v as usize].dot(*n) >= cos_crease);
            let v = match found {
                Some(v) => v,
                None => {
                    let v = vertex_points.len() as u32;
                    vertex_points.push(p as u32);
                    normal_sums.push(Vec3::ZERO);
                    first_normals.push(*n);
                    clusters[p].push(v);
                    v
                }
            };
            normal_sums[v as usize] += *n;
            node_vertex[g] = v;
        }
    }
    let normals = normal_sums
        .iter()
        .zip(&first_normals)
        .map(|(s, first)| s.try_normalize().unwrap_or(*first).to_array())
        .collect();

    let mut triangles = Vec::new();
    let mut triangle_faces = Vec::new();
    let mut triangle_nodes = Vec::new();
    for (f, face) in raw.faces.iter().enumerate() {
        let n = face.positions.len();
        for t in &face.triangles {
            if t.iter().any(|&i| i as usize >= n) {
                continue;
            }
            let g = t.map(|i| offsets[f] + i as usize);
            let p = g.map(|i| node_point[i]);
            if p[0] == p[1] || p[1] == p[2] || p[0] == p[2] {
                continue;
            }
            triangles.push(g.map(|i| node_vertex[i]));
            triangle_faces.push(f as u32);
            triangle_nodes.push(g.map(|i| i as u32));
        }
    }

    let mesh = Mesh {
        points,
        vertex_points,
        normals,
        uvs: None,
        triangles,
        triangle_faces,
        face_count: raw.faces.len() as u32,
        failed_faces: raw.failed_faces,
        ..Mesh::default()
    };
    let map = WeldMap {
        offsets,
        triangle_nodes,
        node_vertex,
    };
    (mesh, map)
}

/// The face's normals, with any zero or non-finite one replaced by the normal of a triangle
/// that uses the node (exporters and validators require unit normals).
fn usable_normals(face: &RawFace) -> Vec<Vec3> {
    let mut normals: Vec<Vec3> = face
        .normals
        .iter()
        .map(|&n| Vec3::from(n).try_normalize().unwrap_or(Vec3::ZERO))
        .collect();
    normals.resize(face.positions.len(), Vec3::ZERO);
    if normals.iter().all(|n| *n != Vec3::ZERO) {
        return normals;
    }
    for t in &face.triangles {
        if t.iter().any(|&i| i as usize >= face.positions.len()) {
            continue;
        }
        let [a, b, c] = t.map(|i| DVec3::from(face.positions[i as usize]));
        if let Some(n) = (b - a).cross(c - a).as_vec3().try_normalize() {
            for &i in t {
                if normals[i as usize] == Vec3::ZERO {
                    normals[i as usize] = n;
                }
            }
        }
    }
    for n in &mut normals {
        if *n == Vec3::ZERO {
            *n = Vec3::Z;
        }
    }
    normals
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two faces of a unit cube's corner meeting at a right angle along edge 0 (x axis).
    fn folded_pair() -> RawPartMesh {
        let bottom = RawFace {
            surface_type: 0,
            reversed: false,
            positions: vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [1.0, 1.0, 0.0],
                [0.0, 1.0, 0.0],
            ],
            normals: vec![[0.0, 0.0, -1.0]; 4],
            uvs: vec![[0.0, 0.0]; 4],
            triangles: vec![[0, 2, 1], [0, 3, 2]],
        };
        let side = RawFace {
            surface_type: 0,
            reversed: false,
            positions: vec![
                [1.0, 0.0, 0.0],
                [0.0, 0.0, 0.0],
                [0.0, 0.0, 1.0],
                [1.0, 0.0, 1.0],
            ],
            normals: vec![[0.0, -1.0, 0.0]; 4],
            uvs: vec![[0.0, 0.0]; 4],
            triangles: vec![[0, 1, 2], [0, 2, 3]],
        };
        RawPartMesh {
            faces: vec![bottom, side],
            edges: vec![
                RawEdgeNodes {
                    face: 0,
                    edge: 0,
                    degenerated: false,
                    nodes: vec![0, 1],
                },
                RawEdgeNodes {
                    face: 1,
                    edge: 0,
                    degenerated: false,
                    nodes: vec![0, 1],
                },
            ],
            failed_faces: 0,
            filled_faces: 0,
            collapsed_faces: 0,
            unfolded_faces: 0,
            checks: Vec::new(),
        }
    }

    #[test]
    fn shared_edge_nodes_become_one_point() {
        let mesh = weld(&folded_pair(), 20.0, 1e-6);
        assert_eq!(mesh.points.len(), 6, "8 face nodes, 2 shared");
        // The copies were listed in opposite directions; matching follows the positions.
        assert_eq!(mesh.check().boundary_edges, 6);
        assert_eq!(mesh.check().non_manifold_edges, 0);
    }

    #[test]
    fn without_edges_faces_weld_where_their_nodes_coincide() {
        let mut raw = folded_pair();
        raw.edges.clear();
        let mesh = weld(&raw, 20.0, 1e-6);
        assert_eq!(
            mesh.points.len(),
            6,
            "the two corners they share are one point each"
        );
        assert_eq!(mesh.check().boundary_edges, 6);
        // −0.0 is 0.0.
        raw.faces[1].positions[1][1] = -0.0;
        assert_eq!(weld(&raw, 20.0, 1e-6).points.len(), 6);
        // A node a hair away is not welded: without edges there is no telling a gap.
        raw.faces[1].positions[0][0] += 1e-9;
        assert_eq!(weld(&raw, 20.0, 1e-6).points.len(), 7);
    }

    #[test]
    fn normals_split_at_creases_and_merge_when_smooth() {
        let sharp = weld(&folded_pair(), 20.0, 1e-6);
        assert_eq!(
            sharp.vertex_points.len(),
            8,
            "a 90° crease keeps both normals"
        );
        let smooth = weld(&folded_pair(), 95.0, 1e-6);
        assert_eq!(
            smooth.vertex_points.len(),
            6,
            "under the crease angle they merge"
        );
        for n in &smooth.normals {
            let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
            assert!((len - 1.0).abs() < 1e-5);
        }
    }

    #[test]
    fn degenerated_edges_collapse_and_their_triangles_go() {
        let mut raw = folded_pair();
        // Pretend nodes 2 and 3 of the bottom face are a degenerated edge (a pole).
        raw.edges.push(RawEdgeNodes {
            face: 0,
            edge: 9,
            degenerated: true,
            nodes: vec![2, 3],
        });
        let mesh = weld(&raw, 20.0, 1e-6);
        assert_eq!(
            mesh.triangle_count(),
            3,
            "the triangle spanning the pole is degenerate"
        );
    }
}
