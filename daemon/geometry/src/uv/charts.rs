//! Charts: B-rep faces, split where they cannot be flattened well, merged across smooth edges.

use super::flatten::{lscm, ChartMesh};
use super::geom::{area3, l2_stretch, segments_cross, signed_area};
use super::{UvEdits, UvOptions};
use crate::mesh::Mesh;
use crate::raw::RawPartMesh;
use crate::weld::WeldMap;
use std::collections::{BinaryHeap, HashMap, HashSet};

/// One chart of a part.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Chart {
    /// The B-rep faces it covers (sorted); a face split for stretch appears in several charts.
    pub faces: Vec<u32>,
    /// Its triangles (indices into the mesh's triangles).
    pub triangles: Vec<u32>,
    /// Area-weighted L2 stretch of its flattening, 1 = none.
    pub stretch: f64,
    /// Per triangle, the chart's node at each corner.
    pub(crate) corners: Vec<[u32; 3]>,
    /// Per chart node, its flattened position, model units.
    pub(crate) uv: Vec<[f64; 2]>,
}

pub(super) struct Built {
    pub charts: Vec<Chart>,
    pub warnings: Vec<String>,
}

/// Faces that share a B-rep edge, and the node pairs along it.
struct Adjacent {
    other: u32,
    /// Global face-node indices: (this face's, the other face's).
    pairs: Vec<(u32, u32)>,
    smooth: bool,
    length: f64,
}

struct Ctx<'a> {
    raw: &'a RawPartMesh,
    map: &'a WeldMap,
    options: &'a UvOptions,
    face_triangles: Vec<Vec<u32>>,
    adjacent: Vec<Vec<Adjacent>>,
}

/// A chart's geometry before flattening.
struct Geometry {
    positions: Vec<[f64; 3]>,
    corners: Vec<[u32; 3]>,
    /// Per chart node, its global face node (the first one united into it).
    nodes: Vec<u32>,
    components: usize,
}

/// A flattened chart.
struct Flat {
    triangles: Vec<u32>,
    geometry: Geometry,
    uv: Vec<[f64; 2]>,
    stretch: f64,
}

impl Flat {
    fn faces(&self, mesh: &Mesh) -> Vec<u32> {
        let mut faces: Vec<u32> = self
            .triangles
            .iter()
            .map(|&t| mesh.triangle_faces[t as usize])
            .collect();
        faces.sort_unstable();
        faces.dedup();
        faces
    }
}

fn find(parent: &mut [usize], mut i: usize) -> usize {
    while parent[i] != i {
        parent[i] = parent[parent[i]];
        i = parent[i];
    }
    i
}

impl Ctx<'_> {
    fn position(&self, g: u32) -> [f64; 3] {
        let (f, i) = self.map.face_node(g);
        self.raw.faces[f].positions[i]
    }

    fn face_of(&self, t: u32, mesh: &Mesh) -> u32 {
        mesh.triangle_faces[t as usize]
    }

    /// The chart made of triangles `tris`: face nodes united along edges shared by two of its
    /// faces (never along a seam inside one face, which stays cut).
    fn geometry(&self, tris: &[u32], mesh: &Mesh) -> Geometry {
        let mut local: HashMap<u32, usize> = HashMap::new();
        let mut globals = Vec::new();
        for &t in tris {
            for g in self.map.triangle_nodes[t as usize] {
                local.entry(g).or_insert_with(|| {
                    globals.push(g);
                    globals.len() - 1
                });
            }
        }
        let mut parent: Vec<usize> = (0..globals.len()).collect();
        let faces: HashSet<u32> = tris.iter().map(|&t| self.face_of(t, mesh)).collect();
        for &f in &faces {
            for adj in &self.adjacent[f as usize] {
                if adj.other <= f || !faces.contains(&adj.other) {
                    continue;
                }
                for &(a, b) in &adj.pairs {
                    if let (Some(&la), Some(&lb)) = (local.get(&a), local.get(&b)) {
                        let (ra, rb) = (find(&mut parent, la), find(&mut parent, lb));
                        parent[ra] = rb;
                    }
                }
            }
        }
        let mut compact = vec![u32::MAX; globals.len()];
        let mut nodes = Vec::new();
        for i in 0..globals.len() {
            let r = find(&mut parent, i);
            if compact[r] == u32::MAX {
                compact[r] = nodes.len() as u32;
                nodes.push(globals[r]);
            }
            compact[i] = compact[r];
        }
        let mut corners: Vec<[u32; 3]> = tris
            .iter()
            .map(|&t| self.map.triangle_nodes[t as usize].map(|g| compact[local[&g]]))
            .collect();
        split_pinched_nodes(&mut corners, &mut nodes);
        let positions = nodes.iter().map(|&g| self.position(g)).collect();
        // Components, through shared nodes.
        let mut tp: Vec<usize> = (0..nodes.len()).collect();
        for c in &corners {
            let r0 = find(&mut tp, c[0] as usize);
            for &k in &c[1..] {
                let rk = find(&mut tp, k as usize);
                tp[rk] = r0;
            }
        }
        let components = (0..nodes.len()).filter(|&i| find(&mut tp, i) == i).count();
        Geometry {
            positions,
            corners,
            nodes,
            components,
        }
    }

    /// The surface's own (u, v) when every node is of one face, turned counter-clockwise and
    /// scaled to the 3D area.
    fn surface_uv(&self, g: &Geometry) -> Option<Vec<[f64; 2]>> {
        let face = self.map.face_node(*g.nodes.first()?).0;
        let raw = &self.raw.faces[face];
        let mut uv = Vec::with_capacity(g.nodes.len());
        for &n in &g.nodes {
            let (f, i) = self.map.face_node(n);
            if f != face {
                return None;
            }
            uv.push(*raw.uvs.get(i)?);
        }
        let mut a2 = 0.0;
        let mut a3 = 0.0;
        for c in &g.corners {
            a2 += signed_area(c.map(|i| uv[i as usize]));
            a3 += area3(c.map(|i| g.positions[i as usize]));
        }
        if !(a2.abs() > 0.0 && a3 > 0.0) {
            return None;
        }
        let s = (a3 / a2.abs()).sqrt();
        let flip = if a2 < 0.0 { -1.0 } else { 1.0 };
        Some(uv.iter().map(|p| [flip * p[0] * s, p[1] * s]).collect())
    }

    /// Flattens triangles `tris` into one valid chart, or `None`.
    fn flatten(&self, tris: &[u32], mesh: &Mesh, fallback: bool) -> Option<Flat> {
        self.flatten_from(tris, mesh, fallback, None)
    }

    /// Flattens the union of two flattened charts, starting from `a`'s layout with `b`'s laid
    /// against it along their shared nodes: near the answer when the union unfolds well, so
    /// the solver takes a few steps instead of thousands.
    fn flatten_merged(&self, a: &Flat, b: &Flat, mesh: &Mesh) -> Option<Flat> {
        let tris: Vec<u32> = a.triangles.iter().chain(&b.triangles).copied().collect();
        self.flatten_from(&tris, mesh, false, Some((a, b)))
    }

    fn flatten_from(
        &self,
        tris: &[u32],
        mesh: &Mesh,
        fallback: bool,
        parts: Option<(&Flat, &Flat)>,
    ) -> Option<Flat> {
        let geometry = self.geometry(tris, mesh);
        if geometry.components != 1 {
            return None;
        }
        let warm = match parts {
            Some((a, b)) => {
                let (layout, misfit) = aligned(a, b, &geometry)?;
                // Laid side by side, they already unfold together: nothing to solve.
                if misfit < 1e-6 {
                    if let Some(stretch) = valid_stretch(&geometry, &layout) {
                        return Some(Flat {
                            triangles: tris.to_vec(),
                            geometry,
                            uv: layout,
                            stretch,
                        });
                    }
                }
                // Shared edges that do not match rigidly within a tenth would have to be
                // bent into each other: more stretch than the bound allows, so do not try.
                if misfit > 0.1 {
                    return None;
                }
                Some(layout)
            }
            None => self.surface_uv(&geometry),
        };
        let chart = ChartMesh {
            positions: &geometry.positions,
            triangles: &geometry.corners,
        };
        let mut candidates = Vec::new();
        if let Some(uv) = lscm(&chart, warm.as_deref()) {
            candidates.push(uv);
        }
        if fallback {
            candidates.extend(warm);
        }
        for uv in candidates {
            if let Some(stretch) = valid_stretch(&geometry, &uv) {
                return Some(Flat {
                    triangles: tris.to_vec(),
                    geometry,
                    uv,
                    stretch,
                });
            }
        }
        None
    }

    /// Charts for triangles `tris`: one if it flattens within the bound, else its halves.
    fn split(&self, tris: Vec<u32>, mesh: &Mesh, depth: u32, out: &mut Vec<Flat>) {
        let flat = self.flatten(&tris, mesh, true);
        let good = flat
            .as_ref()
            .is_some_and(|f| f.stretch <= self.options.max_stretch);
        if good || depth >= 6 || tris.len() <= 8 {
            match flat {
                Some(f) => out.push(f),
                None if tris.len() > 1 => {
                    // Even the smallest piece folds: one chart per triangle always flattens.
                    for t in tris {
                        self.split(vec![t], mesh, 6, out);
                    }
                }
                None => {
                    if let Some(f) = self.flatten(&tris, mesh, true) {
                        out.push(f);
                    }
                }
            }
            return;
        }
        // Cut across the longer extent: of the flattening if there is one, else of the part.
        let centroid = |t: u32| -> [f64; 3] {
            let g = self.map.triangle_nodes[t as usize].map(|g| self.position(g));
            std::array::from_fn(|k| (g[0][k] + g[1][k] + g[2][k]) / 3.0)
        };
        let cs: Vec<[f64; 3]> = tris.iter().map(|&t| centroid(t)).collect();
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for c in &cs {
            for k in 0..3 {
                lo[k] = lo[k].min(c[k]);
                hi[k] = hi[k].max(c[k]);
            }
        }
        let axis = (0..3)
            .max_by(|&a, &b| (hi[a] - lo[a]).total_cmp(&(hi[b] - lo[b])))
            .unwrap_or(0);
        let mut keys: Vec<f64> = cs.iter().map(|c| c[axis]).collect();
        keys.sort_by(f64::total_cmp);
        let median = keys[keys.len() / 2];
        let (mut a, mut b) = (Vec::new(), Vec::new());
        for (&t, c) in tris.iter().zip(&cs) {
            if c[axis] < median {
                a.push(t);
            } else {
                b.push(t);
            }
        }
        if a.is_empty() || b.is_empty() {
            if let Some(f) = flat.or_else(|| self.flatten(&tris, mesh, true)) {
                out.push(f);
            }
            return;
        }
        for half in [a, b] {
            for part in self.components(half, mesh) {
                self.split(part, mesh, depth + 1, out);
            }
        }
    }

    /// Triangles `tris` grouped into connected pieces.
    fn components(&self, tris: Vec<u32>, mesh: &Mesh) -> Vec<Vec<u32>> {
        let g = self.geometry(&tris, mesh);
        if g.components <= 1 {
            return vec![tris];
        }
        let mut parent: Vec<usize> = (0..g.nodes.len()).collect();
        for c in &g.corners {
            let r0 = find(&mut parent, c[0] as usize);
            for &k in &c[1..] {
                let rk = find(&mut parent, k as usize);
                parent[rk] = r0;
            }
        }
        let mut groups: HashMap<usize, Vec<u32>> = HashMap::new();
        for (k, &t) in tris.iter().enumerate() {
            let r = find(&mut parent, g.corners[k][0] as usize);
            groups.entry(r).or_default().push(t);
        }
        let mut out: Vec<Vec<u32>> = groups.into_values().collect();
        out.sort();
        out
    }
}

/// A start for flattening the union of `a` and `b` (triangles in that order in `union`): `a`'s
/// layout, and `b`'s turned and moved onto it where they share nodes (a rigid fit: both are
/// already at the surface's scale). `None` when they share fewer than two nodes.
fn aligned(a: &Flat, b: &Flat, union: &Geometry) -> Option<(Vec<[f64; 2]>, f64)> {
    let n = union.nodes.len();
    let mut from_a: Vec<Option<[f64; 2]>> = vec![None; n];
    let mut from_b: Vec<Option<[f64; 2]>> = vec![None; n];
    for (k, c) in union.corners.iter().enumerate() {
        let (flat, local, slot) = if k < a.triangles.len() {
            (a, k, &mut from_a)
        } else {
            (b, k - a.triangles.len(), &mut from_b)
        };
        for j in 0..3 {
            let node = flat.geometry.corners[local][j] as usize;
            slot[c[j] as usize] = Some(flat.uv[node]);
        }
    }
    let pairs: Vec<([f64; 2], [f64; 2])> = (0..n)
        .filter_map(|u| Some((from_a[u]?, from_b[u]?)))
        .collect();
    if pairs.len() < 2 {
        return None;
    }
    let m = pairs.len() as f64;
    let ca = pairs
        .iter()
        .fold([0.0; 2], |s, (p, _)| [s[0] + p[0] / m, s[1] + p[1] / m]);
    let cb = pairs
        .iter()
        .fold([0.0; 2], |s, (_, q)| [s[0] + q[0] / m, s[1] + q[1] / m]);
    let (mut cos, mut sin) = (0.0, 0.0);
    for (p, q) in &pairs {
        let (x, y) = ([p[0] - ca[0], p[1] - ca[1]], [q[0] - cb[0], q[1] - cb[1]]);
        cos += y[0] * x[0] + y[1] * x[1];
        sin += y[0] * x[1] - y[1] * x[0];
    }
    let angle = sin.atan2(cos);
    let (c, s) = (angle.cos(), angle.sin());
    let place = |q: [f64; 2]| {
        let d = [q[0] - cb[0], q[1] - cb[1]];
        [c * d[0] - s * d[1] + ca[0], s * d[0] + c * d[1] + ca[1]]
    };
    // How far the shared nodes land from their partners, relative to the shared stretch's size.
    let spread = pairs
        .iter()
        .map(|(p, _)| ((p[0] - ca[0]).powi(2) + (p[1] - ca[1]).powi(2)).sqrt())
        .fold(0.0, f64::max)
        .max(1e-300);
    let misfit = pairs
        .iter()
        .map(|(p, q)| {
            let r = place(*q);
            ((r[0] - p[0]).powi(2) + (r[1] - p[1]).powi(2)).sqrt()
        })
        .fold(0.0, f64::max)
        / spread;
    let layout = (0..n)
        .map(|u| match (from_a[u], from_b[u]) {
            (Some(p), _) => p,
            (None, Some(q)) => place(q),
            (None, None) => ca,
        })
        .collect();
    Some((layout, misfit))
}

/// Gives every fan of triangles around a node its own copy of the node, so that two parts of
/// a chart that touch at a single point (where faces meet at a vertex only) are not pinned
/// together there: pinned, they could overlap around that point unseen by the boundary test.
fn split_pinched_nodes(corners: &mut [[u32; 3]], nodes: &mut Vec<u32>) {
    let mut incident: Vec<Vec<(usize, usize)>> = vec![Vec::new(); nodes.len()];
    for (t, c) in corners.iter().enumerate() {
        for (j, &n) in c.iter().enumerate() {
            incident[n as usize].push((t, j));
        }
    }
    for (n, around) in incident.iter().enumerate() {
        if around.len() < 2 {
            continue;
        }
        // Triangles around the node are in one fan when they share a second node.
        let mut fan: Vec<usize> = (0..around.len()).collect();
        for x in 0..around.len() {
            for y in x + 1..around.len() {
                let (a, b) = (corners[around[x].0], corners[around[y].0]);
                let shared = a
                    .iter()
                    .filter(|&&m| m != n as u32 && b.contains(&m))
                    .count();
                if shared > 0 {
                    let (rx, ry) = (find(&mut fan, x), find(&mut fan, y));
                    fan[rx] = ry;
                }
            }
        }
        let first = find(&mut fan, 0);
        let mut copies: HashMap<usize, u32> = HashMap::new();
        for (x, &(t, j)) in around.iter().enumerate() {
            let r = find(&mut fan, x);
            if r == first {
                continue;
            }
            let copy = *copies.entry(r).or_insert_with(|| {
                nodes.push(nodes[n]);
                (nodes.len() - 1) as u32
            });
            corners[t][j] = copy;
        }
    }
}

/// The chart's area-weighted L2 stretch if it has no flipped triangle and no crossing
/// boundary; `None` otherwise.
fn valid_stretch(g: &Geometry, uv: &[[f64; 2]]) -> Option<f64> {
    let mut a2 = 0.0;
    let mut a3 = 0.0;
    let total3: f64 = g
        .corners
        .iter()
        .map(|c| area3(c.map(|i| g.positions[i as usize])))
        .sum();
    let a2_total: f64 = g
        .corners
        .iter()
        .map(|c| signed_area(c.map(|i| uv[i as usize])).abs())
        .sum();
    let eps = 1e-12 * total3.max(1e-300);
    for c in &g.corners {
        let t2 = signed_area(c.map(|i| uv[i as usize]));
        let t3 = area3(c.map(|i| g.positions[i as usize]));
        // A triangle squashed a millionfold would flip once rounded to f32 in the atlas.
        if t3 > eps && t2 <= 1e-6 * t3 * (a2_total / total3) {
            return None;
        }
        a2 += t2.max(0.0);
        a3 += t3;
    }
    if !(a2 > 0.0 && a3 > 0.0) || boundary_crosses(g, uv) {
        return None;
    }
    let k = (a3 / a2).sqrt();
    let mut sum = 0.0;
    for c in &g.corners {
        let q = c.map(|i| g.positions[i as usize]);
        let t3 = area3(q);
        if t3 <= eps {
            continue;
        }
        let p = c.map(|i| {
            let p = uv[i as usize];
            [p[0] * k, p[1] * k]
        });
        let s = l2_stretch(q, p)?;
        sum += s * s * t3;
    }
    Some((sum / a3).sqrt())
}

/// Whether two boundary edges of the chart cross in the plane (a chart laid over itself).
fn boundary_crosses(g: &Geometry, uv: &[[f64; 2]]) -> bool {
    let mut count: HashMap<(u32, u32), u32> = HashMap::new();
    for c in &g.corners {
        for k in 0..3 {
            let (a, b) = (c[k], c[(k + 1) % 3]);
            *count.entry((a.min(b), a.max(b))).or_default() += 1;
        }
    }
    let edges: Vec<(u32, u32)> = count
        .into_iter()
        .filter(|&(_, n)| n == 1)
        .map(|(e, _)| e)
        .collect();
    if edges.len() < 4 {
        return false;
    }
    // A uniform grid over the boundary's bounds, about one edge per cell.
    let mut lo = [f64::INFINITY; 2];
    let mut hi = [f64::NEG_INFINITY; 2];
    for &(a, b) in &edges {
        for p in [uv[a as usize], uv[b as usize]] {
            for k in 0..2 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
    }
    let cells = (edges.len() as f64).sqrt().ceil().max(1.0) as usize;
    let size = [
        ((hi[0] - lo[0]) / cells as f64).max(1e-300),
        ((hi[1] - lo[1]) / cells as f64).max(1e-300),
    ];
    let cell = |p: [f64; 2], k: usize| (((p[k] - lo[k]) / size[k]) as usize).min(cells - 1);
    let mut grid: Vec<Vec<u32>> = vec![Vec::new(); cells * cells];
    for (i, &(a, b)) in edges.iter().enumerate() {
        let (pa, pb) = (uv[a as usize], uv[b as usize]);
        let (x0, x1) = (cell(pa, 0).min(cell(pb, 0)), cell(pa, 0).max(cell(pb, 0)));
        let (y0, y1) = (cell(pa, 1).min(cell(pb, 1)), cell(pa, 1).max(cell(pb, 1)));
        for x in x0..=x1 {
            for y in y0..=y1 {
                grid[y * cells + x].push(i as u32);
            }
        }
    }
    for bucket in &grid {
        for (k, &i) in bucket.iter().enumerate() {
            let (a, b) = edges[i as usize];
            for &j in &bucket[k + 1..] {
                let (c, d) = edges[j as usize];
                if a == c || a == d || b == c || b == d {
                    continue;
                }
                if segments_cross(
                    uv[a as usize],
                    uv[b as usize],
                    uv[c as usize],
                    uv[d as usize],
                ) {
                    return true;
                }
            }
        }
    }
    false
}

fn adjacency(raw: &RawPartMesh, map: &WeldMap, smooth_deg: f64) -> Vec<Vec<Adjacent>> {
    let mut by_edge: HashMap<u32, Vec<usize>> = HashMap::new();
    for (i, e) in raw.edges.iter().enumerate() {
        if (e.face as usize) < raw.faces.len() && !e.degenerated {
            by_edge.entry(e.edge).or_default().push(i);
        }
    }
    let cos = smooth_deg.to_radians().cos() as f32;
    let mut out: Vec<Vec<Adjacent>> = (0..raw.faces.len()).map(|_| Vec::new()).collect();
    let mut ids: Vec<u32> = by_edge.keys().copied().collect();
    ids.sort_unstable();
    for id in ids {
        let copies = &by_edge[&id];
        for (x, &i) in copies.iter().enumerate() {
            for &j in &copies[x + 1..] {
                let (a, b) = (&raw.edges[i], &raw.edges[j]);
                if a.face == b.face || a.nodes.len() != b.nodes.len() || a.nodes.is_empty() {
                    continue;
                }
                let (fa, fb) = (&raw.faces[a.face as usize], &raw.faces[b.face as usize]);
                let ok = |f: &crate::raw::RawFace, n: &[u32]| {
                    n.iter().all(|&k| (k as usize) < f.positions.len())
                };
                if !ok(fa, &a.nodes) || !ok(fb, &b.nodes) {
                    continue;
                }
                let n = a.nodes.len();
                let d = |p: [f64; 3], q: [f64; 3]| super::geom::norm(super::geom::sub(p, q));
                let pa0 = fa.positions[a.nodes[0] as usize];
                let forward = d(pa0, fb.positions[b.nodes[0] as usize])
                    <= d(pa0, fb.positions[b.nodes[n - 1] as usize]);
                let mut pairs = Vec::with_capacity(n);
                let mut smooth = true;
                let mut length = 0.0;
                for k in 0..n {
                    let kb = if forward { k } else { n - 1 - k };
                    let (na, nb) = (a.nodes[k] as usize, b.nodes[kb] as usize);
                    pairs.push((
                        (map.offsets[a.face as usize] + na) as u32,
                        (map.offsets[b.face as usize] + nb) as u32,
                    ));
                    match (fa.normals.get(na), fb.normals.get(nb)) {
                        (Some(u), Some(v)) => {
                            let dot = u[0] * v[0] + u[1] * v[1] + u[2] * v[2];
                            if dot < cos {
                                smooth = false;
                            }
                        }
                        _ => smooth = false,
                    }
                    if k > 0 {
                        length += d(fa.positions[a.nodes[k - 1] as usize], fa.positions[na]);
                    }
                }
                let reversed: Vec<(u32, u32)> = pairs.iter().map(|&(p, q)| (q, p)).collect();
                out[b.face as usize].push(Adjacent {
                    other: a.face,
                    pairs: reversed,
                    smooth,
                    length,
                });
                out[a.face as usize].push(Adjacent {
                    other: b.face,
                    pairs,
                    smooth,
                    length,
                });
            }
        }
    }
    out
}

pub(super) fn build(
    raw: &RawPartMesh,
    mesh: &Mesh,
    map: &WeldMap,
    options: &UvOptions,
    edits: &UvEdits,
) -> Built {
    let mut face_triangles: Vec<Vec<u32>> = vec![Vec::new(); raw.faces.len()];
    for (t, &f) in mesh.triangle_faces.iter().enumerate() {
        if let Some(list) = face_triangles.get_mut(f as usize) {
            list.push(t as u32);
        }
    }
    let ctx = Ctx {
        raw,
        map,
        options,
        adjacent: adjacency(raw, map, options.smooth_angle_deg),
        face_triangles,
    };
    let mut warnings = Vec::new();

    // Per face: one chart, or several where it had to be split.
    let mut charts: Vec<Option<Flat>> = Vec::new();
    let mut chart_of_face: Vec<Option<usize>> = vec![None; raw.faces.len()];
    for (f, tris) in ctx.face_triangles.iter().enumerate() {
        if tris.is_empty() {
            continue;
        }
        let mut pieces = Vec::new();
        for part in ctx.components(tris.clone(), mesh) {
            ctx.split(part, mesh, 0, &mut pieces);
        }
        if pieces.len() == 1 {
            chart_of_face[f] = Some(charts.len());
        }
        charts.extend(pieces.into_iter().map(Some));
    }

    // The user's merges first: kept where they flatten without folding.
    let isolated: HashSet<u32> = edits.isolated.iter().copied().collect();
    let mut merged_by_user: HashSet<usize> = HashSet::new();
    for group in &edits.merges {
        let members: Vec<usize> = group
            .iter()
            .filter_map(|&f| chart_of_face.get(f as usize).copied().flatten())
            .collect::<HashSet<_>>()
            .into_iter()
            .collect();
        if members.len() < 2 {
            continue;
        }
        let tris: Vec<u32> = members
            .iter()
            .filter_map(|&c| charts[c].as_ref())
            .flat_map(|c| c.triangles.iter().copied())
            .collect();
        match ctx.flatten(&tris, mesh, false) {
            Some(flat) => {
                let keep = members[0];
                for &c in &members[1..] {
                    charts[c] = None;
                }
                for f in flat.faces(mesh) {
                    chart_of_face[f as usize] = Some(keep);
                }
                charts[keep] = Some(flat);
                merged_by_user.insert(keep);
            }
            None => warnings.push(format!(
                "faces {group:?} do not flatten as one chart without folding or are not connected; kept apart"
            )),
        }
    }

    // Then smooth neighbours, longest shared edge first, within the stretch bound.
    let mut version = vec![0u32; charts.len()];
    let mut heap: BinaryHeap<Candidate> = BinaryHeap::new();
    let neighbours = |c: usize, charts: &[Option<Flat>], chart_of_face: &[Option<usize>]| {
        let mut shared: HashMap<usize, f64> = HashMap::new();
        let Some(chart) = &charts[c] else {
            return shared;
        };
        for f in chart.faces(mesh) {
            if isolated.contains(&f) {
                continue;
            }
            for adj in &ctx.adjacent[f as usize] {
                if !adj.smooth || isolated.contains(&adj.other) {
                    continue;
                }
                if let Some(o) = chart_of_face[adj.other as usize] {
                    if o != c {
                        *shared.entry(o).or_default() += adj.length;
                    }
                }
            }
        }
        shared
    };
    for c in 0..charts.len() {
        if chart_of_face.contains(&Some(c)) {
            for (o, length) in neighbours(c, &charts, &chart_of_face) {
                if o > c {
                    heap.push(Candidate {
                        length,
                        a: c,
                        b: o,
                        va: 0,
                        vb: 0,
                    });
                }
            }
        }
    }
    while let Some(cand) = heap.pop() {
        let (a, b) = (cand.a, cand.b);
        if version[a] != cand.va || version[b] != cand.vb {
            continue;
        }
        let (Some(ca), Some(cb)) = (&charts[a], &charts[b]) else {
            continue;
        };
        if ca.triangles.len() + cb.triangles.len() > 60_000 {
            continue;
        }
        let Some(flat) = ctx.flatten_merged(ca, cb, mesh) else {
            continue;
        };
        if flat.stretch > options.max_stretch {
            continue;
        }
        for f in flat.faces(mesh) {
            chart_of_face[f as usize] = Some(a);
        }
        charts[a] = Some(flat);
        charts[b] = None;
        version[a] += 1;
        version[b] += 1;
        for (o, length) in neighbours(a, &charts, &chart_of_face) {
            let (x, y) = (a.min(o), a.max(o));
            heap.push(Candidate {
                length,
                a: x,
                b: y,
                va: version[x],
                vb: version[y],
            });
        }
    }

    let mut out: Vec<Chart> = charts
        .into_iter()
        .flatten()
        .map(|f| {
            let faces = f.faces(mesh);
            Chart {
                faces,
                triangles: f.triangles.clone(),
                stretch: f.stretch,
                corners: f.geometry.corners,
                uv: f.uv,
            }
        })
        .collect();
    out.sort_by(|a, b| {
        (a.faces.first(), a.triangles.first()).cmp(&(b.faces.first(), b.triangles.first()))
    });
    Built {
        charts: out,
        warnings,
    }
}

#[derive(Debug, PartialEq)]
struct Candidate {
    length: f64,
    a: usize,
    b: usize,
    va: u32,
    vb: u32,
}

impl Eq for Candidate {}

impl PartialOrd for Candidate {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for Candidate {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.length
            .total_cmp(&other.length)
            .then_with(|| other.a.cmp(&self.a))
            .then_with(|| other.b.cmp(&self.b))
    }
}
