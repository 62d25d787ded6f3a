//! Charts: B-rep faces, split where they cannot be flattened well, merged across smooth edges.
//!
//! [`build`] runs in named steps, each a function with its inputs and outputs stated:
//! 1. [`Ctx::face_pieces`]: each B-rep face's triangles, in connected pieces;
//! 2. [`Ctx::split_to_bound`]: each piece flattened as one chart, or halved until its pieces
//!    flatten within the stretch bound;
//! 3. [`Ctx::user_merges`]: the user's face groups, each made one chart where it flattens
//!    without folding;
//! 4. [`Ctx::smooth_merges`]: neighbouring charts across smooth edges, longest shared edge
//!    first, while the merged chart stays within the stretch bound;
//! 5. [`Atlas::finish`]: the charts in a stable order.

use super::flatten::{lscm, relax, ChartMesh};
use super::geom::{area3, l2_stretch, segments_cross, signed_area};
use super::pack::aspect;
use super::{UnwrapProfile, UvEdits, UvOptions};
use crate::mesh::Mesh;
use crate::raw::{RawFace, RawPartMesh};
use crate::weld::WeldMap;
use glam::{DVec2, DVec3};
use petgraph::unionfind::UnionFind;
use rustc_hash::{FxHashMap as HashMap, FxHashSet as HashSet};
use std::cell::RefCell;
use std::collections::{BTreeSet, BinaryHeap};
use std::time::Instant;

/// A face is halved at most this many times (into at most 64 pieces) before its pieces are
/// taken as they flatten: a face that still exceeds the stretch bound then is better as a few
/// stretched charts than as a confetti of tiny ones.
const MAX_SPLIT_DEPTH: u32 = 6;
/// Pieces this small are not halved further, for the same reason.
const MIN_SPLIT_TRIANGLES: usize = 8;
/// Merges into charts larger than this are not tried: each attempt solves the whole chart, and
/// a chart this large is no longer where seams cost utilization.
const MAX_MERGED_TRIANGLES: usize = 60_000;
/// Two layouts rigidly aligned on their shared nodes within this fraction of the shared
/// stretch's size already unfold together: nothing to solve.
const ALIGNED_EXACTLY: f64 = 1e-6;
/// Shared edges that do not match rigidly within this fraction would have to be bent into each
/// other, more stretch than the bound allows: the merge is not tried.
const MAX_ALIGNMENT_MISFIT: f64 = 0.1;
/// Charts under this fraction of the part's area after smooth merging join a neighbour across
/// any edge where they can ([`Ctx::absorb_small`]).
const SMALL_CHART: f64 = 0.005;
/// A layout with an area-weighted L2 stretch this close to 1 is isometric (rounding aside).
const ISOMETRIC: f64 = 1.0 + 1e-6;
/// A merge may not make a chart more elongated than this (long side over short side of its
/// tightest rectangle) unless one of its two charts already was: packed at one texel density
/// with the rest of the part, a chart much thinner than it is long gets a width under a texel,
/// and its triangles collapse (and flip) once rounded to f32.
const MAX_CHART_ASPECT: f64 = 24.0;
/// A merge relaxes the nodes this many steps from the seam (measured on plant-215: a band of 12
/// rescued 33 of 1,040 merges that folded at 4, for a third of the time);
/// the rest of each chart keeps its own layout.
const RELAX_RINGS: [usize; 1] = [4];
/// A texture triangle squashed to this fraction of its share of the chart's area (a
/// millionfold) would flip once rounded to f32 in the atlas: the layout is refused.
const MIN_TEXTURE_AREA_RATIO: f64 = 1e-6;
/// Triangles below this fraction of the chart's surface area are treated as degenerate: they
/// have no shape to keep, so they neither count for stretch nor can they flip.
const DEGENERATE_AREA_RATIO: f64 = 1e-12;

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
    pub(crate) uv: Vec<DVec2>,
}

/// The charts of a part and what could not be honoured.
pub(super) struct Built {
    pub charts: Vec<Chart>,
    pub warnings: Vec<String>,
    pub profile: UnwrapProfile,
    /// The merges made, in order: see [`Ctx::replay`].
    pub plan: Vec<[u32; 2]>,
}

/// Faces that share a B-rep edge, and the node pairs along it.
struct Adjacent {
    other: u32,
    /// Global face-node indices: (this face's, the other face's).
    pairs: Vec<(u32, u32)>,
    smooth: bool,
    length: f64,
}

/// What every step reads: the part, its welding, the options, and per face its triangles and
/// its neighbours.
struct Ctx<'a> {
    raw: &'a RawPartMesh,
    mesh: &'a Mesh,
    map: &'a WeldMap,
    options: &'a UvOptions,
    face_triangles: Vec<Vec<u32>>,
    adjacent: Vec<Vec<Adjacent>>,
    profile: RefCell<UnwrapProfile>,
    /// The merges made (a face of each chart, in order): the plan for the next unwrap.
    merges: RefCell<Vec<[u32; 2]>>,
    /// Asked between merge attempts: true ends the work early.
    stop: &'a dyn Fn() -> bool,
}

/// A chart's geometry before flattening.
struct Geometry {
    positions: Vec<DVec3>,
    corners: Vec<[u32; 3]>,
    /// Per chart node, its global face node (the first one united into it).
    nodes: Vec<u32>,
    /// Per global face node of the chart's triangles, its chart node.
    node_of: HashMap<u32, u32>,
    components: usize,
}

/// A flattened chart.
struct Flat {
    triangles: Vec<u32>,
    /// The B-rep faces of its triangles, sorted.
    faces: Vec<u32>,
    geometry: Geometry,
    uv: Vec<DVec2>,
    stretch: f64,
    /// Whether the conformal solver made the layout (else it was laid out directly).
    solved: bool,
}

/// The charts while they are built: merged charts leave `None` behind, so ids stay valid.
struct Atlas {
    charts: Vec<Option<Flat>>,
    /// Per B-rep face, the chart that holds it whole; `None` for a face split into pieces
    /// (those are never merged) or without triangles.
    chart_of_face: Vec<Option<usize>>,
}

/// Charts of a part: step by step, as the module says.
pub(super) fn build(
    raw: &RawPartMesh,
    mesh: &Mesh,
    map: &WeldMap,
    options: &UvOptions,
    edits: &UvEdits,
    plan: Option<&[[u32; 2]]>,
    stop: &dyn Fn() -> bool,
) -> Option<Built> {
    let ctx = Ctx::new(raw, mesh, map, options, stop);
    let mut atlas = Atlas {
        charts: Vec::new(),
        chart_of_face: vec![None; raw.faces.len()],
    };
    let started = Instant::now();
    for (face, pieces) in ctx.face_pieces() {
        if stop() {
            return None;
        }
        let mut flats = Vec::new();
        for piece in pieces {
            ctx.split_to_bound(piece, 0, &mut flats);
        }
        if flats.len() == 1 {
            atlas.chart_of_face[face] = Some(atlas.charts.len());
        }
        atlas.charts.extend(flats.into_iter().map(Some));
    }
    let faces_done = Instant::now();
    let warnings = ctx.user_merges(&mut atlas, &edits.merges);
    let user_done = Instant::now();
    let isolated: HashSet<u32> = edits.isolated.iter().copied().collect();
    match plan {
        // The merges an earlier unwrap of this B-rep with these options made: only they are
        // made again (a denser or coarser mesh of the same faces flattens alike), not the
        // search for them.
        Some(plan) => ctx.replay(&mut atlas, plan),
        None => {
            ctx.smooth_merges(&mut atlas, &isolated);
            ctx.absorb_small(&mut atlas, &isolated);
        }
    }
    if stop() {
        return None;
    }
    let plan = ctx.merges.take();
    let mut profile = ctx.profile.into_inner();
    profile.face_charts_seconds = (faces_done - started).as_secs_f64();
    profile.user_merge_seconds = (user_done - faces_done).as_secs_f64();
    profile.smooth_merge_seconds = user_done.elapsed().as_secs_f64();
    Some(Built {
        charts: atlas.finish(),
        warnings,
        profile,
        plan,
    })
}

impl<'a> Ctx<'a> {
    fn new(
        raw: &'a RawPartMesh,
        mesh: &'a Mesh,
        map: &'a WeldMap,
        options: &'a UvOptions,
        stop: &'a dyn Fn() -> bool,
    ) -> Self {
        let mut face_triangles: Vec<Vec<u32>> = vec![Vec::new(); raw.faces.len()];
        for (t, &f) in mesh.triangle_faces.iter().enumerate() {
            if let Some(list) = face_triangles.get_mut(f as usize) {
                list.push(t as u32);
            }
        }
        Ctx {
            raw,
            mesh,
            map,
            options,
            adjacent: if raw.edges.is_empty() {
                adjacency_of_mesh(raw, mesh, map, options.smooth_angle_deg)
            } else {
                adjacency(raw, map, options.smooth_angle_deg)
            },
            face_triangles,
            profile: RefCell::new(UnwrapProfile::default()),
            merges: RefCell::new(Vec::new()),
            stop,
        }
    }

    /// Step 1. In: the part's faces. Out: per face with triangles, its connected pieces.
    fn face_pieces(&self) -> Vec<(usize, Vec<Vec<u32>>)> {
        self.face_triangles
            .iter()
            .enumerate()
            .filter(|(_, tris)| !tris.is_empty())
            .map(|(f, tris)| (f, self.components(tris.clone())))
            .collect()
    }

    /// Step 2. In: connected triangles `tris`, how often they were halved already. Out: into
    /// `out`, one chart if they flatten within the bound, else the charts of their halves.
    fn split_to_bound(&self, tris: Vec<u32>, depth: u32, out: &mut Vec<Flat>) {
        let flat = self.flatten(&tris, true);
        let good = flat
            .as_ref()
            .is_some_and(|f| f.stretch <= self.options.max_stretch);
        if good || depth >= MAX_SPLIT_DEPTH || tris.len() <= MIN_SPLIT_TRIANGLES {
            match flat {
                Some(f) => out.push(f),
                None if tris.len() > 1 => {
                    // Even the smallest piece folds: a chart per triangle.
                    for t in tris {
                        self.split_to_bound(vec![t], MAX_SPLIT_DEPTH, out);
                    }
                }
                // One triangle that did not flatten (degenerate, or with no usable surface
                // parameters): laid out as it is.
                None => out.extend(tris.first().map(|&t| self.alone(t))),
            }
            return;
        }
        let Some((a, b)) = self.halves(&tris) else {
            // No cut separates them (all centroids at one median): as they flatten, else a
            // chart per triangle.
            match flat {
                Some(f) => out.push(f),
                None => {
                    for t in tris {
                        self.split_to_bound(vec![t], MAX_SPLIT_DEPTH, out);
                    }
                }
            }
            return;
        };
        for half in [a, b] {
            for piece in self.components(half) {
                self.split_to_bound(piece, depth + 1, out);
            }
        }
    }

    /// Triangle `t` as a chart of its own, laid out with its own shape (isometric, counter-
    /// clockwise). Every triangle gets a chart this way, even a degenerate one (its layout is
    /// then degenerate too: it covers no texel and counts as neither stretched nor flipped).
    fn alone(&self, t: u32) -> Flat {
        let geometry = self.geometry(&[t]);
        let [a, b, c] = geometry.corners[0].map(|i| geometry.positions[i as usize]);
        let (e1, e2) = (b - a, c - a);
        let x = e1.try_normalize().unwrap_or(DVec3::X);
        let normal = e1.cross(e2);
        let y = normal.cross(x).try_normalize().unwrap_or(DVec3::ZERO);
        let mut uv = vec![DVec2::ZERO; geometry.positions.len()];
        for (&node, p) in geometry.corners[0].iter().zip([a, b, c]) {
            uv[node as usize] = DVec2::new((p - a).dot(x), (p - a).dot(y));
        }
        Flat {
            triangles: vec![t],
            faces: self.faces_of(&[t]),
            geometry,
            uv,
            stretch: 1.0,
            solved: false,
        }
    }

    /// `tris` cut at the median of their centroids across the longest extent; `None` when one
    /// side would be empty.
    fn halves(&self, tris: &[u32]) -> Option<(Vec<u32>, Vec<u32>)> {
        let centroid = |t: u32| -> DVec3 {
            let g = self.map.triangle_nodes[t as usize].map(|g| self.position(g));
            (g[0] + g[1] + g[2]) / 3.0
        };
        let cs: Vec<DVec3> = tris.iter().map(|&t| centroid(t)).collect();
        let lo = cs.iter().copied().fold(DVec3::INFINITY, DVec3::min);
        let hi = cs.iter().copied().fold(DVec3::NEG_INFINITY, DVec3::max);
        let extent = hi - lo;
        let axis = (0..3)
            .max_by(|&a, &b| extent[a].total_cmp(&extent[b]))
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
        (!a.is_empty() && !b.is_empty()).then_some((a, b))
    }

    /// Step 3. In: the face-charts, the user's face groups. Out: each group's charts made one
    /// where the union flattens without folding (else left apart, with a warning).
    fn user_merges(&self, atlas: &mut Atlas, groups: &[Vec<u32>]) -> Vec<String> {
        let mut warnings = Vec::new();
        for group in groups {
            // In a fixed order, so that the layout is the same in every process.
            let members: Vec<usize> = group
                .iter()
                .filter_map(|&f| atlas.chart_of_face.get(f as usize).copied().flatten())
                .collect::<BTreeSet<_>>()
                .into_iter()
                .collect();
            if members.len() < 2 {
                continue;
            }
            let tris: Vec<u32> = members
                .iter()
                .filter_map(|&c| atlas.charts[c].as_ref())
                .flat_map(|c| c.triangles.iter().copied())
                .collect();
            match self.flatten(&tris, false) {
                Some(flat) => {
                    let keep = members[0];
                    for &c in &members[1..] {
                        atlas.charts[c] = None;
                    }
                    atlas.put(keep, flat);
                }
                None => warnings.push(format!(
                    "faces {group:?} do not flatten as one chart without folding or are not connected; kept apart"
                )),
            }
        }
        warnings
    }

    /// Step 4. In: whole-face charts (after the user's merges); faces the user isolated. Out:
    /// neighbours across smooth edges merged, longest shared edge first, while the merged chart
    /// flattens without flips or crossings and within the stretch bound.
    fn smooth_merges(&self, atlas: &mut Atlas, isolated: &HashSet<u32>) {
        // A candidate is stale once either chart changed; versions tell.
        let mut version = vec![0u32; atlas.charts.len()];
        let mut heap: BinaryHeap<Candidate> = BinaryHeap::new();
        let mut whole = vec![false; atlas.charts.len()];
        for c in atlas.chart_of_face.iter().flatten() {
            whole[*c] = true;
        }
        for (c, _) in whole.iter().enumerate().filter(|(_, &w)| w) {
            for (o, length) in self.smooth_neighbours(atlas, c, isolated) {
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
        while let Some(cand) = heap.pop() {
            if (self.stop)() {
                return;
            }
            let (a, b) = (cand.a, cand.b);
            if version[a] != cand.va || version[b] != cand.vb {
                continue;
            }
            if !self.try_merge(atlas, a, b) {
                continue;
            }
            version[a] += 1;
            version[b] += 1;
            for (o, length) in self.smooth_neighbours(atlas, a, isolated) {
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
    }

    /// Step 4, from a plan. In: the face-charts, and the merges an earlier unwrap made, in
    /// its order (each as a face of either chart). Out: each merge made again where it is still
    /// valid and within the bound at this tessellation; the rest stay apart.
    fn replay(&self, atlas: &mut Atlas, plan: &[[u32; 2]]) {
        for &[fa, fb] in plan {
            if (self.stop)() {
                return;
            }
            let chart = |f: u32| atlas.chart_of_face.get(f as usize).copied().flatten();
            if let (Some(a), Some(b)) = (chart(fa), chart(fb)) {
                if a != b {
                    self.try_merge(atlas, a, b);
                }
            }
        }
    }

    /// Merges chart `other` into chart `into` if the union flattens validly within the
    /// stretch bound (and is not too large to try); records the merge for the plan. Returns
    /// whether it merged.
    fn try_merge(&self, atlas: &mut Atlas, into: usize, other: usize) -> bool {
        let (Some(a), Some(b)) = (&atlas.charts[into], &atlas.charts[other]) else {
            return false;
        };
        if a.triangles.len() + b.triangles.len() > MAX_MERGED_TRIANGLES {
            return false;
        }
        let faces = [a.faces[0], b.faces[0]];
        self.profile.borrow_mut().merge_attempts += 1;
        let Some(flat) = self.flatten_merged(a, b) else {
            return false;
        };
        {
            let mut p = self.profile.borrow_mut();
            if flat.stretch > self.options.max_stretch {
                p.refused_stretch += 1;
                return false;
            }
            if flat.solved {
                p.merged_solved += 1;
            } else {
                p.merged_aligned += 1;
            }
        }
        atlas.put(into, flat);
        atlas.charts[other] = None;
        self.merges.borrow_mut().push(faces);
        true
    }

    /// Step 4b. In: the charts after smooth merging. Out: charts that stayed small (a fillet
    /// strip, a chamfer, a thread's flank: under [`SMALL_CHART`] of the part's area) joined to
    /// a neighbour across any edge, longest shared edge first, when the merged chart still
    /// flattens within the stretch bound. A small seam-bounded chart costs padding on every
    /// side in the atlas, more than the texels it holds.
    fn absorb_small(&self, atlas: &mut Atlas, isolated: &HashSet<u32>) {
        let area = |f: &Flat| -> f64 {
            f.geometry
                .corners
                .iter()
                .map(|c| area3(c.map(|i| f.geometry.positions[i as usize])))
                .sum()
        };
        let total: f64 = atlas.charts.iter().flatten().map(area).sum();
        if total <= 0.0 {
            return;
        }
        let mut sizes: Vec<(f64, usize)> = atlas
            .charts
            .iter()
            .enumerate()
            .filter_map(|(c, f)| Some((area(f.as_ref()?), c)))
            .filter(|&(a, c)| a < SMALL_CHART * total && atlas.chart_of_face.contains(&Some(c)))
            .collect();
        sizes.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)));
        for (_, c) in sizes {
            if (self.stop)() {
                return;
            }
            let Some(small) = &atlas.charts[c] else {
                continue;
            };
            if area(small) >= SMALL_CHART * total {
                continue;
            }
            let mut around: Vec<(usize, f64)> = self
                .neighbours(atlas, c, isolated, false)
                .into_iter()
                .collect();
            around.sort_by(|x, y| y.1.total_cmp(&x.1).then(x.0.cmp(&y.0)));
            for (o, _) in around {
                if self.try_merge(atlas, o, c) {
                    break;
                }
            }
        }
    }

    /// Chart `c`'s neighbours across smooth edges (not through isolated faces), with the
    /// length of edge they share.
    fn smooth_neighbours(
        &self,
        atlas: &Atlas,
        c: usize,
        isolated: &HashSet<u32>,
    ) -> HashMap<usize, f64> {
        self.neighbours(atlas, c, isolated, true)
    }

    /// Chart `c`'s neighbours (across smooth edges only when `smooth`; never through isolated
    /// faces), with the length of edge they share.
    fn neighbours(
        &self,
        atlas: &Atlas,
        c: usize,
        isolated: &HashSet<u32>,
        smooth: bool,
    ) -> HashMap<usize, f64> {
        let mut shared: HashMap<usize, f64> = HashMap::default();
        let Some(chart) = &atlas.charts[c] else {
            return shared;
        };
        for &f in &chart.faces {
            if isolated.contains(&f) {
                continue;
            }
            for adj in &self.adjacent[f as usize] {
                if (smooth && !adj.smooth) || isolated.contains(&adj.other) {
                    continue;
                }
                if let Some(o) = atlas.chart_of_face[adj.other as usize] {
                    if o != c {
                        *shared.entry(o).or_default() += adj.length;
                    }
                }
            }
        }
        shared
    }

    fn position(&self, g: u32) -> DVec3 {
        let (f, i) = self.map.face_node(g);
        DVec3::from(self.raw.faces[f].positions[i])
    }

    fn faces_of(&self, tris: &[u32]) -> Vec<u32> {
        let mut faces: Vec<u32> = tris
            .iter()
            .map(|&t| self.mesh.triangle_faces[t as usize])
            .collect();
        faces.sort_unstable();
        faces.dedup();
        faces
    }

    /// The chart made of triangles `tris`: face nodes united along edges shared by two of its
    /// faces (never along a seam inside one face, which stays cut).
    fn geometry(&self, tris: &[u32]) -> Geometry {
        let started = Instant::now();
        let g = self.geometry_of(tris);
        self.profile.borrow_mut().geometry_seconds += started.elapsed().as_secs_f64();
        g
    }

    fn geometry_of(&self, tris: &[u32]) -> Geometry {
        let mut local: HashMap<u32, usize> = HashMap::default();
        let mut globals = Vec::new();
        for &t in tris {
            for g in self.map.triangle_nodes[t as usize] {
                local.entry(g).or_insert_with(|| {
                    globals.push(g);
                    globals.len() - 1
                });
            }
        }
        let mut united = UnionFind::<usize>::new(globals.len());
        let faces: HashSet<u32> = tris
            .iter()
            .map(|&t| self.mesh.triangle_faces[t as usize])
            .collect();
        for &f in &faces {
            for adj in &self.adjacent[f as usize] {
                if adj.other <= f || !faces.contains(&adj.other) {
                    continue;
                }
                for &(a, b) in &adj.pairs {
                    if let (Some(&la), Some(&lb)) = (local.get(&a), local.get(&b)) {
                        united.union(la, lb);
                    }
                }
            }
        }
        // Chart nodes in order of first appearance, each named by its first face node.
        let mut compact_of_root = vec![u32::MAX; globals.len()];
        let mut compact = vec![0u32; globals.len()];
        let mut nodes = Vec::new();
        for (i, &g) in globals.iter().enumerate() {
            let r = united.find_mut(i);
            if compact_of_root[r] == u32::MAX {
                compact_of_root[r] = nodes.len() as u32;
                nodes.push(g);
            }
            compact[i] = compact_of_root[r];
        }
        let mut corners: Vec<[u32; 3]> = tris
            .iter()
            .map(|&t| self.map.triangle_nodes[t as usize].map(|g| compact[local[&g]]))
            .collect();
        split_pinched_nodes(&mut corners, &mut nodes);
        let positions = nodes.iter().map(|&g| self.position(g)).collect();
        let components = connected(nodes.len(), &corners).1;
        let node_of = local.iter().map(|(&g, &i)| (g, compact[i])).collect();
        Geometry {
            positions,
            corners,
            nodes,
            node_of,
            components,
        }
    }

    /// The surface's own (u, v) when every node is of one face, turned counter-clockwise and
    /// scaled to the 3D area.
    fn surface_uv(&self, g: &Geometry) -> Option<Vec<DVec2>> {
        let face = self.map.face_node(*g.nodes.first()?).0;
        let raw: &RawFace = &self.raw.faces[face];
        let mut uv = Vec::with_capacity(g.nodes.len());
        for &n in &g.nodes {
            let (f, i) = self.map.face_node(n);
            if f != face {
                return None;
            }
            uv.push(DVec2::from(*raw.uvs.get(i)?));
        }
        // The surface's metric, fitted: (u, v) mapped by A with AᵀA = G, where G best gives
        // every edge its 3D length (Δuvᵀ G Δuv = |Δp|², least squares over the edges). On a
        // surface of constant metric — a plane, a cylinder (G = diag(r², 1)), an extrusion
        // along arc length — that is the isometric unrolling, so no solve is needed.
        if let Some(a) = metric_fit(&uv, &g.positions, &g.corners) {
            for p in &mut uv {
                *p = a * *p;
            }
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
        Some(
            uv.iter()
                .map(|p| DVec2::new(flip * p.x * s, p.y * s))
                .collect(),
        )
    }

    /// Flattens triangles `tris` into one valid chart, or `None`. With `fallback`, the
    /// surface's own (u, v) is taken when the conformal map is not valid.
    fn flatten(&self, tris: &[u32], fallback: bool) -> Option<Flat> {
        self.flatten_from(tris, fallback)
    }

    /// Flattens the union of two flattened charts. Their layouts are laid side by side by
    /// the rigid motion that best matches their shared edges, found from those edges alone (a
    /// misfit too large refuses the merge before anything is built); a union that already
    /// unfolds is taken as it is; otherwise only a band of nodes around the seam is relaxed
    /// ([`relax`]), wider if the first band folds. Far from the seam each chart keeps its own
    /// layout, which was conformal already, so the work is proportional to the seam, not to
    /// the charts.
    fn flatten_merged(&self, a: &Flat, b: &Flat) -> Option<Flat> {
        let fit = self.seam_fit(a, b)?;
        if fit.misfit > MAX_ALIGNMENT_MISFIT {
            self.profile.borrow_mut().refused_misfit += 1;
            return None;
        }
        let tris: Vec<u32> = a.triangles.iter().chain(&b.triangles).copied().collect();
        let geometry = self.geometry(&tris);
        if geometry.components != 1 {
            return None;
        }
        let (layout, seam) = fit.layout(a, b, &geometry);
        let flat = |geometry, uv, stretch, solved| Flat {
            triangles: tris.clone(),
            faces: self.faces_of(&tris),
            geometry,
            uv,
            stretch,
            solved,
        };
        let bound = MAX_CHART_ASPECT.max(aspect(&a.uv)).max(aspect(&b.uv));
        let slender = |uv: &[DVec2]| aspect(uv) > bound;
        if fit.misfit < ALIGNED_EXACTLY {
            if slender(&layout) {
                self.profile.borrow_mut().refused_slender += 1;
                return None;
            }
            if let Some(stretch) = self.valid_stretch(&geometry, &layout) {
                return Some(flat(geometry, layout, stretch, false));
            }
        }
        for rings in RELAX_RINGS {
            let free = band(&geometry, &seam, rings);
            // Relaxing moves only the band: where two boundary edges outside it already cross,
            // they cross after it too, and the merge is refused as folded without a solve (on
            // plant-215 most folds are a chart wrapping round onto itself, far from the seam).
            let held = |i: u32| !free[i as usize];
            if free.iter().filter(|&&f| !f).count() >= 2
                && boundary_crosses_among(&geometry, &layout, |a, b| held(a) && held(b))
            {
                continue;
            }
            let Some(uv) = self.relax_seam(&geometry, &layout, &free) else {
                continue;
            };
            if slender(&uv) {
                self.profile.borrow_mut().refused_slender += 1;
                return None;
            }
            if let Some(stretch) = self.valid_stretch(&geometry, &uv) {
                return Some(flat(geometry, uv, stretch, true));
            }
        }
        self.profile.borrow_mut().refused_folded += 1;
        None
    }

    /// The rigid motion laying `b`'s layout onto `a`'s along the B-rep edges they share, from
    /// the node pairs of those edges. `None` when they share fewer than two nodes.
    fn seam_fit(&self, a: &Flat, b: &Flat) -> Option<RigidFit> {
        let mut pairs = Vec::new();
        for &f in &a.faces {
            for adj in &self.adjacent[f as usize] {
                if b.faces.binary_search(&adj.other).is_err() {
                    continue;
                }
                for &(ga, gb) in &adj.pairs {
                    let (na, nb) = (a.geometry.node_of.get(&ga), b.geometry.node_of.get(&gb));
                    if let (Some(&na), Some(&nb)) = (na, nb) {
                        pairs.push((a.uv[na as usize], b.uv[nb as usize]));
                    }
                }
            }
        }
        RigidFit::of(&pairs)
    }

    /// `layout` with the `free` nodes (a [`band`]) relaxed to a conformal fit, the rest held;
    /// the whole chart solved (from `layout`) when the band covers it.
    fn relax_seam(&self, g: &Geometry, layout: &[DVec2], free: &[bool]) -> Option<Vec<DVec2>> {
        let n = g.positions.len();
        let started = Instant::now();
        let mut iterations = 0;
        // Fewer than two held nodes cannot hold the band's scale: solve the whole chart then.
        let held = free.iter().filter(|&&f| !f).count();
        let solved = if held < 2 {
            let chart = ChartMesh {
                positions: &g.positions,
                triangles: &g.corners,
            };
            lscm(&chart, Some(layout), &mut iterations)
        } else {
            // The band's triangles, with the held nodes around it, as a chart of their own.
            let mut local = vec![u32::MAX; n];
            let mut nodes = Vec::new();
            let mut corners = Vec::new();
            for c in &g.corners {
                if !c.iter().any(|&i| free[i as usize]) {
                    continue;
                }
                corners.push(c.map(|i| {
                    if local[i as usize] == u32::MAX {
                        local[i as usize] = nodes.len() as u32;
                        nodes.push(i);
                    }
                    local[i as usize]
                }));
            }
            let positions: Vec<DVec3> = nodes.iter().map(|&i| g.positions[i as usize]).collect();
            let start: Vec<DVec2> = nodes.iter().map(|&i| layout[i as usize]).collect();
            let fixed: Vec<bool> = nodes.iter().map(|&i| !free[i as usize]).collect();
            let chart = ChartMesh {
                positions: &positions,
                triangles: &corners,
            };
            relax(&chart, &start, &fixed, &mut iterations).map(|moved| {
                let mut uv = layout.to_vec();
                for (k, &i) in nodes.iter().enumerate() {
                    uv[i as usize] = moved[k];
                }
                uv
            })
        };
        let mut p = self.profile.borrow_mut();
        p.lscm_solves += 1;
        p.cg_iterations += iterations;
        p.lscm_seconds += started.elapsed().as_secs_f64();
        solved
    }

    /// Flattens triangles `tris` (of one face) into one valid chart, or `None`: the
    /// conformal map from the surface's own (u, v), or with `fallback` the (u, v) itself.
    fn flatten_from(&self, tris: &[u32], fallback: bool) -> Option<Flat> {
        let geometry = self.geometry(tris);
        if geometry.components != 1 {
            return None;
        }
        let warm = self.surface_uv(&geometry);
        // A developable face's metric-fitted (u, v) is already its isometric layout.
        if let Some(uv) = &warm {
            if let Some(stretch) = self.valid_stretch(&geometry, uv) {
                if stretch <= ISOMETRIC {
                    return Some(Flat {
                        triangles: tris.to_vec(),
                        faces: self.faces_of(tris),
                        geometry,
                        uv: uv.clone(),
                        stretch,
                        solved: false,
                    });
                }
            }
        }
        let chart = ChartMesh {
            positions: &geometry.positions,
            triangles: &geometry.corners,
        };
        let mut candidates = Vec::new();
        let solve_started = Instant::now();
        let mut iterations = 0;
        let solved = lscm(&chart, warm.as_deref(), &mut iterations);
        {
            let mut p = self.profile.borrow_mut();
            p.lscm_solves += 1;
            p.cg_iterations += iterations;
            p.lscm_seconds += solve_started.elapsed().as_secs_f64();
        }
        candidates.extend(solved.map(|uv| (uv, true)));
        if fallback {
            candidates.extend(warm.map(|uv| (uv, false)));
        }
        for (uv, solved) in candidates {
            if let Some(stretch) = self.valid_stretch(&geometry, &uv) {
                return Some(Flat {
                    triangles: tris.to_vec(),
                    faces: self.faces_of(tris),
                    geometry,
                    uv,
                    stretch,
                    solved,
                });
            }
        }
        None
    }

    fn valid_stretch(&self, g: &Geometry, uv: &[DVec2]) -> Option<f64> {
        let started = Instant::now();
        let stretch = valid_stretch(g, uv);
        self.profile.borrow_mut().validate_seconds += started.elapsed().as_secs_f64();
        stretch
    }

    /// Triangles `tris` grouped into connected pieces (through shared chart nodes), in a
    /// fixed order.
    fn components(&self, tris: Vec<u32>) -> Vec<Vec<u32>> {
        let g = self.geometry(&tris);
        if g.components <= 1 {
            return vec![tris];
        }
        let (mut sets, _) = connected(g.nodes.len(), &g.corners);
        let mut groups: HashMap<usize, Vec<u32>> = HashMap::default();
        for (k, &t) in tris.iter().enumerate() {
            groups
                .entry(sets.find_mut(g.corners[k][0] as usize))
                .or_default()
                .push(t);
        }
        let mut out: Vec<Vec<u32>> = groups.into_values().collect();
        out.sort();
        out
    }
}

impl Atlas {
    /// Puts `flat` in slot `c`, which now holds each of its faces whole.
    fn put(&mut self, c: usize, flat: Flat) {
        for &f in &flat.faces {
            self.chart_of_face[f as usize] = Some(c);
        }
        self.charts[c] = Some(flat);
    }

    /// Step 5. Out: the charts, ordered by their first face and triangle, so that chart ids
    /// do not depend on the order merges happened in.
    fn finish(self) -> Vec<Chart> {
        let mut out: Vec<Chart> = self
            .charts
            .into_iter()
            .flatten()
            .map(|f| Chart {
                faces: f.faces,
                triangles: f.triangles,
                stretch: f.stretch,
                corners: f.geometry.corners,
                uv: f.uv,
            })
            .collect();
        out.sort_by(|a, b| {
            (a.faces.first(), a.triangles.first()).cmp(&(b.faces.first(), b.triangles.first()))
        });
        out
    }
}

/// The linear map A (upper triangular, positive diagonal: it keeps orientation) with AᵀA = G,
/// the symmetric metric that best turns `uv` edge vectors into the squared 3D lengths of the
/// same edges of `positions`; `None` when the fit is not positive definite (a degenerate or
/// folded parameterization). O(triangles).
fn metric_fit(uv: &[DVec2], positions: &[DVec3], corners: &[[u32; 3]]) -> Option<glam::DMat2> {
    // Normal equations of min Σ (a du² + 2b du dv + c dv² − |Δp|²)² over (a, b, c).
    let mut m = [[0.0f64; 3]; 3];
    let mut r = [0.0f64; 3];
    for c in corners {
        for k in 0..3 {
            let (i, j) = (c[k] as usize, c[(k + 1) % 3] as usize);
            let d = uv[j] - uv[i];
            let row = [d.x * d.x, 2.0 * d.x * d.y, d.y * d.y];
            let target = positions[j].distance_squared(positions[i]);
            for x in 0..3 {
                for y in 0..3 {
                    m[x][y] += row[x] * row[y];
                }
                r[x] += row[x] * target;
            }
        }
    }
    let g = glam::DMat3::from_cols_array_2d(&m).transpose();
    if g.determinant().abs() <= 1e-300 {
        return None;
    }
    let [a, b, c] = (g.inverse() * glam::DVec3::from(r)).to_array();
    // Cholesky of [a b; b c] = AᵀA with A = [s t; 0 w].
    if !(a > 0.0 && a * c - b * b > 0.0) {
        return None;
    }
    let s = a.sqrt();
    let t = b / s;
    let w = (c - t * t).sqrt();
    (w > 0.0 && s.is_finite() && w.is_finite())
        .then(|| glam::DMat2::from_cols(DVec2::new(s, 0.0), DVec2::new(t, w)))
}

/// Nodes `0..n` united through the triangles `corners`, and the number of connected pieces.
fn connected(n: usize, corners: &[[u32; 3]]) -> (UnionFind<usize>, usize) {
    let mut sets = UnionFind::<usize>::new(n);
    let mut pieces = n;
    for c in corners {
        for &k in &c[1..] {
            if sets.union(c[0] as usize, k as usize) {
                pieces -= 1;
            }
        }
    }
    (sets, pieces)
}

/// The rigid motion (a rotation about `cb`, then `cb` moved to `ca`) that best lays a chart's
/// shared nodes onto its neighbour's (2D Procrustes: the rotation is the angle of
/// Σ conj(q − cb)·(p − ca) as complex numbers), and how far the shared nodes then land from
/// their partners, relative to the shared stretch's size.
struct RigidFit {
    rotation: DVec2,
    ca: DVec2,
    cb: DVec2,
    misfit: f64,
}

impl RigidFit {
    /// The fit of pairs (position in `a`'s layout, position in `b`'s); `None` for fewer than two.
    fn of(pairs: &[(DVec2, DVec2)]) -> Option<RigidFit> {
        if pairs.len() < 2 {
            return None;
        }
        let m = pairs.len() as f64;
        let ca = pairs.iter().map(|(p, _)| *p).sum::<DVec2>() / m;
        let cb = pairs.iter().map(|(_, q)| *q).sum::<DVec2>() / m;
        let mut turn = DVec2::ZERO;
        for (p, q) in pairs {
            let (x, y) = (*p - ca, *q - cb);
            turn += DVec2::new(y.dot(x), y.perp_dot(x));
        }
        let mut fit = RigidFit {
            rotation: DVec2::from_angle(turn.y.atan2(turn.x)),
            ca,
            cb,
            misfit: 0.0,
        };
        let spread = pairs
            .iter()
            .map(|(p, _)| p.distance(ca))
            .fold(0.0, f64::max)
            .max(1e-300);
        fit.misfit = pairs
            .iter()
            .map(|(p, q)| fit.place(*q).distance(*p))
            .fold(0.0, f64::max)
            / spread;
        Some(fit)
    }

    fn place(&self, q: DVec2) -> DVec2 {
        self.rotation.rotate(q - self.cb) + self.ca
    }

    /// A layout of `union` (`a`'s triangles, then `b`'s): `a`'s layout, and `b`'s placed by the
    /// fit; shared nodes take `a`'s position. Also which union nodes are on the seam (had a
    /// position from both).
    fn layout(&self, a: &Flat, b: &Flat, union: &Geometry) -> (Vec<DVec2>, Vec<bool>) {
        let n = union.nodes.len();
        let mut from_a: Vec<Option<DVec2>> = vec![None; n];
        let mut from_b: Vec<Option<DVec2>> = vec![None; n];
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
        let layout = (0..n)
            .map(|u| match (from_a[u], from_b[u]) {
                (Some(p), _) => p,
                (None, Some(q)) => self.place(q),
                (None, None) => self.ca,
            })
            .collect();
        let seam = (0..n)
            .map(|u| from_a[u].is_some() && from_b[u].is_some())
            .collect();
        (layout, seam)
    }
}

/// Gives every fan of triangles around a node its own copy of the node, so that two parts of
/// a chart that touch at a single point (where faces meet at a vertex only) are not pinned
/// together there: pinned, they could overlap around that point unseen by the boundary test.
/// O(k²) per node of k incident triangles.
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
        let mut fans = UnionFind::<usize>::new(around.len());
        for x in 0..around.len() {
            for y in x + 1..around.len() {
                let (a, b) = (corners[around[x].0], corners[around[y].0]);
                if a.iter().any(|&m| m != n as u32 && b.contains(&m)) {
                    fans.union(x, y);
                }
            }
        }
        let first = fans.find_mut(0);
        let mut copies: HashMap<usize, u32> = HashMap::default();
        for (x, &(t, j)) in around.iter().enumerate() {
            let fan = fans.find_mut(x);
            if fan == first {
                continue;
            }
            let copy = *copies.entry(fan).or_insert_with(|| {
                nodes.push(nodes[n]);
                (nodes.len() - 1) as u32
            });
            corners[t][j] = copy;
        }
    }
}

/// The chart's area-weighted L2 stretch if it has no flipped triangle and no crossing
/// boundary; `None` otherwise.
fn valid_stretch(g: &Geometry, uv: &[DVec2]) -> Option<f64> {
    let q = |c: &[u32; 3]| c.map(|i| g.positions[i as usize]);
    let p = |c: &[u32; 3]| c.map(|i| uv[i as usize]);
    let total3: f64 = g.corners.iter().map(|c| area3(q(c))).sum();
    let a2_total: f64 = g.corners.iter().map(|c| signed_area(p(c)).abs()).sum();
    let eps = DEGENERATE_AREA_RATIO * total3.max(1e-300);
    let mut a2 = 0.0;
    let mut a3 = 0.0;
    for c in &g.corners {
        let t2 = signed_area(p(c));
        let t3 = area3(q(c));
        if t3 > eps && t2 <= MIN_TEXTURE_AREA_RATIO * t3 * (a2_total / total3) {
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
        let t3 = area3(q(c));
        if t3 <= eps {
            continue;
        }
        let s = l2_stretch(q(c), p(c).map(|x| x * k))?;
        sum += s * s * t3;
    }
    Some((sum / a3).sqrt())
}

/// The nodes within `rings` steps (along triangle edges) of the `seam` nodes.
fn band(g: &Geometry, seam: &[bool], rings: usize) -> Vec<bool> {
    let n = g.positions.len();
    let mut neighbours: Vec<Vec<u32>> = vec![Vec::new(); n];
    for c in &g.corners {
        for k in 0..3 {
            neighbours[c[k] as usize].push(c[(k + 1) % 3]);
            neighbours[c[k] as usize].push(c[(k + 2) % 3]);
        }
    }
    let mut free = seam.to_vec();
    let mut front: Vec<u32> = (0..n as u32).filter(|&i| seam[i as usize]).collect();
    for _ in 0..rings {
        let mut next = Vec::new();
        for &i in &front {
            for &j in &neighbours[i as usize] {
                if !free[j as usize] {
                    free[j as usize] = true;
                    next.push(j);
                }
            }
        }
        front = next;
    }
    free
}

/// Whether two boundary edges of the chart cross in the plane (a chart laid over itself).
fn boundary_crosses(g: &Geometry, uv: &[DVec2]) -> bool {
    boundary_crosses_among(g, uv, |_, _| true)
}

/// Whether two boundary edges `(a, b)` for which `counted(a, b)` cross in the plane. A uniform
/// grid of about one edge per cell keeps it near O(boundary edges).
fn boundary_crosses_among(g: &Geometry, uv: &[DVec2], counted: impl Fn(u32, u32) -> bool) -> bool {
    let mut count: HashMap<(u32, u32), u32> = HashMap::default();
    for c in &g.corners {
        for k in 0..3 {
            let (a, b) = (c[k], c[(k + 1) % 3]);
            *count.entry((a.min(b), a.max(b))).or_default() += 1;
        }
    }
    let edges: Vec<(u32, u32)> = count
        .into_iter()
        .filter(|&((a, b), n)| n == 1 && counted(a, b))
        .map(|(e, _)| e)
        .collect();
    if edges.len() < 4 {
        return false;
    }
    let mut lo = DVec2::INFINITY;
    let mut hi = DVec2::NEG_INFINITY;
    for &(a, b) in &edges {
        for p in [uv[a as usize], uv[b as usize]] {
            lo = lo.min(p);
            hi = hi.max(p);
        }
    }
    let cells = (edges.len() as f64).sqrt().ceil().max(1.0) as usize;
    let size = ((hi - lo) / cells as f64).max(DVec2::splat(1e-300));
    let cell = |p: DVec2| {
        let c = ((p - lo) / size).as_uvec2();
        ((c.x as usize).min(cells - 1), (c.y as usize).min(cells - 1))
    };
    let mut grid: Vec<Vec<u32>> = vec![Vec::new(); cells * cells];
    for (i, &(a, b)) in edges.iter().enumerate() {
        let (ca, cb) = (cell(uv[a as usize]), cell(uv[b as usize]));
        for x in ca.0.min(cb.0)..=ca.0.max(cb.0) {
            for y in ca.1.min(cb.1)..=ca.1.max(cb.1) {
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

/// Per face, the faces it shares a B-rep edge with: the node pairs along the edge, whether the
/// surface is smooth across it (normals within `smooth_deg` at every pair), and its length.
fn adjacency(raw: &RawPartMesh, map: &WeldMap, smooth_deg: f64) -> Vec<Vec<Adjacent>> {
    let mut by_edge: HashMap<u32, Vec<usize>> = HashMap::default();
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
                let in_range =
                    |f: &RawFace, n: &[u32]| n.iter().all(|&k| (k as usize) < f.positions.len());
                if !in_range(fa, &a.nodes) || !in_range(fb, &b.nodes) {
                    continue;
                }
                let n = a.nodes.len();
                let pos = |f: &RawFace, k: u32| DVec3::from(f.positions[k as usize]);
                let pa0 = pos(fa, a.nodes[0]);
                let forward =
                    pa0.distance(pos(fb, b.nodes[0])) <= pa0.distance(pos(fb, b.nodes[n - 1]));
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
                            if glam::Vec3::from(*u).dot(glam::Vec3::from(*v)) < cos {
                                smooth = false;
                            }
                        }
                        _ => smooth = false,
                    }
                    if k > 0 {
                        length += pos(fa, a.nodes[k - 1]).distance(pos(fa, a.nodes[k]));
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

/// [`adjacency`] for a part whose kernel gave no B-rep edges (faces read from a file's
/// tessellated geometry, as the NIST AP242 part's 272 faces are): faces are neighbours where
/// triangles of both share a welded mesh edge (the weld joins such faces where their nodes
/// coincide), and the node pairs are those edges' ends. Without it no two faces of such a
/// part could ever merge.
fn adjacency_of_mesh(
    raw: &RawPartMesh,
    mesh: &Mesh,
    map: &WeldMap,
    smooth_deg: f64,
) -> Vec<Vec<Adjacent>> {
    let point = |t: usize, j: usize| mesh.vertex_points[mesh.triangles[t][j] as usize];
    // Per mesh edge (its two points), the triangles on it and which side of theirs it is.
    let mut by_edge: HashMap<(u32, u32), Vec<(usize, usize)>> = HashMap::default();
    for t in 0..mesh.triangles.len().min(map.triangle_nodes.len()) {
        for j in 0..3 {
            let (a, b) = (point(t, j), point(t, (j + 1) % 3));
            by_edge
                .entry((a.min(b), a.max(b)))
                .or_default()
                .push((t, j));
        }
    }
    let cos = smooth_deg.to_radians().cos() as f32;
    let normal = |g: u32| {
        let (f, k) = map.face_node(g);
        raw.faces[f].normals.get(k).copied().map(glam::Vec3::from)
    };
    let position = |g: u32| {
        let (f, k) = map.face_node(g);
        DVec3::from(raw.faces[f].positions[k])
    };
    // Per pair of faces (lower first): the node pairs and the length they share, and whether
    // the normals agree at every pair.
    type Shared = (Vec<(u32, u32)>, f64, bool);
    let mut shared: HashMap<(u32, u32), Shared> = HashMap::default();
    let mut keys: Vec<(u32, u32)> = by_edge.keys().copied().collect();
    keys.sort_unstable();
    for key in keys {
        let sides = &by_edge[&key];
        for (x, &(t1, j1)) in sides.iter().enumerate() {
            for &(t2, j2) in &sides[x + 1..] {
                let (f1, f2) = (mesh.triangle_faces[t1], mesh.triangle_faces[t2]);
                if f1 == f2 {
                    continue;
                }
                let ((fa, ta, ja), (fb, tb, jb)) = if f1 < f2 {
                    ((f1, t1, j1), (f2, t2, j2))
                } else {
                    ((f2, t2, j2), (f1, t1, j1))
                };
                let nodes_a = [ja, (ja + 1) % 3].map(|j| (point(ta, j), map.triangle_nodes[ta][j]));
                let nodes_b = [jb, (jb + 1) % 3].map(|j| (point(tb, j), map.triangle_nodes[tb][j]));
                let entry = shared.entry((fa, fb)).or_insert((Vec::new(), 0.0, true));
                for (p, ga) in nodes_a {
                    let Some(&(_, gb)) = nodes_b.iter().find(|(q, _)| *q == p) else {
                        continue;
                    };
                    if !entry.0.contains(&(ga, gb)) {
                        entry.0.push((ga, gb));
                    }
                    match (normal(ga), normal(gb)) {
                        (Some(u), Some(v)) if u.dot(v) >= cos => {}
                        _ => entry.2 = false,
                    }
                }
                entry.1 += position(nodes_a[0].1).distance(position(nodes_a[1].1));
            }
        }
    }
    let mut out: Vec<Vec<Adjacent>> = (0..raw.faces.len()).map(|_| Vec::new()).collect();
    let mut pairs: Vec<_> = shared.into_iter().collect();
    pairs.sort_unstable_by_key(|(k, _)| *k);
    for ((fa, fb), (pairs, length, smooth)) in pairs {
        if (fa as usize) >= out.len() || (fb as usize) >= out.len() {
            continue;
        }
        out[fb as usize].push(Adjacent {
            other: fa,
            pairs: pairs.iter().map(|&(p, q)| (q, p)).collect(),
            smooth,
            length,
        });
        out[fa as usize].push(Adjacent {
            other: fb,
            pairs,
            smooth,
            length,
        });
    }
    out
}

/// A merge to try: charts `a` < `b`, the length of edge they share, and the versions of the
/// two charts it was computed for. Longest first; ties in a fixed order.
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
