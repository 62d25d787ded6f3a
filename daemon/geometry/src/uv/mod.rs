//! Texture coordinates from the B-rep: charts along the CAD's own edges, flattened, packed.
//!
//! 1. **Charts start as B-rep faces** ([`charts`]): each face's own triangulation, with seams
//!    where the kernel cut the surface (a cylinder's seam edge stays open), so a chart is a
//!    planar region, holes and all.
//! 2. **Flattening** ([`flatten`]): a least-squares conformal map per chart, warm-started from
//!    the surface's own (u, v); isometric on developable faces. A chart that comes out with a
//!    flipped triangle or a self-crossing boundary falls back to the surface's (u, v) (which
//!    the kernel triangulated, so it has neither), and is split in two if that fails too or its
//!    stretch is above the bound.
//! 3. **Merging**: neighbouring charts whose shared edge is smooth (normals within
//!    `smooth_angle_deg` along it) merge, longest shared edge first, while the merged chart
//!    flattens without flips or crossings and within `max_stretch`. The user's merges ("paint
//!    to merge") go first; faces the user split off stay alone.
//! 4. **Packing** ([`pack`]): one texel density for the part, padding in texels; a second,
//!    lightmap set on request. A layout far longer than its surface, and a chart of a single
//!    triangle, are laid out again per triangle and unfolded per face first ([`oversized`]),
//!    and strips so long that they, not the part's area, set the density are cut across while
//!    that packs denser ([`cut`]).
//!
//! [`metrics`] measures the result the way the literature and xatlas do.

mod charts;
mod cut;
mod flatten;
mod geom;
pub mod metrics;
mod oversized;
mod pack;
pub mod raster;
pub mod repack;
pub mod transfer;

use crate::mesh::Mesh;
use crate::raw::RawPartMesh;
use crate::weld::WeldMap;
use glam::DVec2;
pub use metrics::UvMetrics;

/// How UVs are made.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UvOptions {
    /// Largest area-weighted L2 stretch a merged chart may have (1 is distortion-free).
    pub max_stretch: f64,
    /// Faces meet smoothly when their normals along the shared edge are within this angle.
    pub smooth_angle_deg: f64,
    /// Atlas width and height, texels.
    pub resolution: u32,
    /// Empty texels around every chart.
    pub padding: u32,
    /// Texels per model unit; when set, the atlas grows to the smallest power of two that
    /// holds the part at this density (and `resolution` is ignored).
    pub texels_per_unit: Option<f64>,
    /// Also pack a lightmap set (TEXCOORD_1): atlas size and padding.
    pub lightmap: Option<(u32, u32)>,
}

impl Default for UvOptions {
    fn default() -> UvOptions {
        UvOptions {
            max_stretch: 1.10,
            smooth_angle_deg: 5.0,
            resolution: 1024,
            padding: 4,
            texels_per_unit: None,
            lightmap: None,
        }
    }
}

/// The padding of a lightmap set packed for a `resolution`² atlas: lightmaps are filtered
/// bilinearly at low resolution, so they bleed further than colour textures.
pub fn lightmap_padding(resolution: u32) -> u32 {
    (resolution / 128).max(2)
}

/// An option out of range, naming the field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field} {problem}")]
pub struct UvOptionError {
    /// The option.
    pub field: &'static str,
    /// What is wrong with it.
    pub problem: String,
}

impl UvOptions {
    /// Checks ranges.
    pub fn validate(&self) -> Result<(), UvOptionError> {
        let bad = |field, problem: String| Err(UvOptionError { field, problem });
        if !(self.max_stretch >= 1.0 && self.max_stretch.is_finite()) {
            return bad(
                "max_stretch",
                format!("must be at least 1, got {}", self.max_stretch),
            );
        }
        if !(0.0..90.0).contains(&self.smooth_angle_deg) {
            return bad(
                "smooth_angle",
                format!("must be in [0, 90) degrees, got {}", self.smooth_angle_deg),
            );
        }
        if !(16..=16384).contains(&self.resolution) {
            return bad(
                "resolution",
                format!("must be 16 to 16384 texels, got {}", self.resolution),
            );
        }
        if self.padding > self.resolution / 8 {
            return bad(
                "padding",
                format!(
                    "{} texels is too much for a {} atlas",
                    self.padding, self.resolution
                ),
            );
        }
        if let Some(d) = self.texels_per_unit {
            if !(d > 0.0 && d.is_finite()) {
                return bad("texel_density", format!("must be positive, got {d}"));
            }
        }
        if let Some((r, p)) = self.lightmap {
            if !(16..=16384).contains(&r) || p > r / 8 {
                return bad(
                    "lightmap",
                    format!("resolution {r} / padding {p} out of range"),
                );
            }
        }
        Ok(())
    }
}

/// What the user changed by hand, in B-rep face indices (stable across re-tessellation).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct UvEdits {
    /// Face groups that form one chart each (where they flatten without folding).
    pub merges: Vec<Vec<u32>>,
    /// Faces that stay charts of their own: never merged automatically.
    pub isolated: Vec<u32>,
}

impl UvEdits {
    /// Merges the charts covering `faces` into one group (and takes them out of isolation).
    pub fn merge(&mut self, faces: &[u32]) {
        let mut group: Vec<u32> = faces.to_vec();
        self.merges.retain(|g| {
            if g.iter().any(|f| faces.contains(f)) {
                group.extend(g);
                false
            } else {
                true
            }
        });
        group.sort_unstable();
        group.dedup();
        self.isolated.retain(|f| !group.contains(f));
        self.merges.push(group);
    }

    /// Splits `faces` back into one chart each.
    pub fn split(&mut self, faces: &[u32]) {
        for g in &mut self.merges {
            g.retain(|f| !faces.contains(f));
        }
        self.merges.retain(|g| g.len() > 1);
        self.isolated.extend(faces);
        self.isolated.sort_unstable();
        self.isolated.dedup();
    }
}

/// Where one unwrap's time went and what it tried: `scripts/bench-uv.sh` prints it summed over
/// a scene, the engine logs it per part. Times in seconds.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct UnwrapProfile {
    /// Steps 1–2: charts from faces, split to the stretch bound.
    pub face_charts_seconds: f64,
    /// Step 3: the user's merges.
    pub user_merge_seconds: f64,
    /// Step 4: merging smooth neighbours.
    pub smooth_merge_seconds: f64,
    /// Packing (and the lightmap set's).
    pub pack_seconds: f64,
    /// Building chart geometry (node unions, pinch splitting) for every attempt.
    pub geometry_seconds: f64,
    /// Checking layouts (flips, boundary crossings, stretch).
    pub validate_seconds: f64,
    /// Conformal solves run, their conjugate-gradient steps and time.
    pub lscm_solves: u64,
    /// See `lscm_solves`.
    pub cg_iterations: u64,
    /// See `lscm_solves`.
    pub lscm_seconds: f64,
    /// Merges of neighbours tried.
    pub merge_attempts: u64,
    /// Merges accepted as the two layouts aligned, without a solve.
    pub merged_aligned: u64,
    /// Merges accepted after a solve.
    pub merged_solved: u64,
    /// Merges refused before solving: the shared edges did not match rigidly.
    pub refused_misfit: u64,
    /// Merges refused after solving: the layout folded.
    pub refused_folded: u64,
    /// Merges refused after solving: over the stretch bound.
    pub refused_stretch: u64,
    /// Merges refused as they would make a chart too thin to pack.
    pub refused_slender: u64,
    /// Charts added by cutting long ones so the part packs denser.
    pub cut_charts: u64,
    /// Charts laid out again per triangle and unfolded (layouts far larger than their surface,
    /// and one-triangle charts).
    pub relaid_charts: u64,
}

impl UnwrapProfile {
    /// Adds `other`'s times and counts to these.
    pub fn add(&mut self, other: &UnwrapProfile) {
        self.face_charts_seconds += other.face_charts_seconds;
        self.user_merge_seconds += other.user_merge_seconds;
        self.smooth_merge_seconds += other.smooth_merge_seconds;
        self.pack_seconds += other.pack_seconds;
        self.geometry_seconds += other.geometry_seconds;
        self.validate_seconds += other.validate_seconds;
        self.lscm_solves += other.lscm_solves;
        self.cg_iterations += other.cg_iterations;
        self.lscm_seconds += other.lscm_seconds;
        self.merge_attempts += other.merge_attempts;
        self.merged_aligned += other.merged_aligned;
        self.merged_solved += other.merged_solved;
        self.refused_misfit += other.refused_misfit;
        self.refused_folded += other.refused_folded;
        self.refused_stretch += other.refused_stretch;
        self.refused_slender += other.refused_slender;
        self.cut_charts += other.cut_charts;
        self.relaid_charts += other.relaid_charts;
    }

    /// All the time it accounts for.
    pub fn total_seconds(&self) -> f64 {
        self.face_charts_seconds
            + self.user_merge_seconds
            + self.smooth_merge_seconds
            + self.pack_seconds
    }
}

/// A mesh with texture coordinates. Its charts and quality are derived from the mesh when asked
/// for ([`metrics::charts`], [`metrics::measure`]), not on every tessellation.
#[derive(Debug, Clone, PartialEq)]
pub struct Unwrapped {
    /// The mesh, vertices split along chart seams, `uvs` (and `lightmap_uvs`) set.
    pub mesh: Mesh,
    /// User merges that could not be honoured, and why.
    pub warnings: Vec<String>,
    /// Where the time went.
    pub profile: UnwrapProfile,
    /// The `plan` to give the next unwrap of another tessellation of this B-rep with the same
    /// options and edits.
    pub plan: Plan,
}

/// What an unwrap decided, so that the next unwrap of another tessellation of the same B-rep,
/// with the same options and edits, makes the same decisions without searching for them (a
/// denser or coarser mesh of the same faces flattens and packs alike).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Plan {
    /// The merges made, in order, each as a B-rep face of either chart.
    pub merges: Vec<[u32; 2]>,
    /// How the charts were packed; `None` when the density was given, not searched.
    pub packing: Option<PackingPlan>,
}

/// How a part's charts were packed at a searched density.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PackingPlan {
    /// Rounds of cuts kept (the strips that set the density, halved per round).
    pub cut_rounds: u32,
    /// The density found, texels per model unit.
    pub texels_per_unit: f64,
}

/// The charts' layouts, as the packer takes them.
fn shapes(charts: &[charts::Chart]) -> Vec<pack::ChartShape<'_>> {
    charts
        .iter()
        .map(|c| pack::ChartShape {
            points: &c.uv,
            triangles: &c.corners,
        })
        .collect()
}

/// The UV grid: multiples of 2⁻²⁴, which f32 holds exactly from 0 to 1, and so does 1 − v
/// (glTF's v axis points down): a triangle kept unflipped here stays so in every file.
const UV_GRID: f64 = (1u64 << 24) as f64;

/// A chart's atlas positions (`atlas`, one per chart node) rounded to the [`UV_GRID`], with the
/// triangles that rounding would flip repaired. A sliver that the mesher left (a thousandth of
/// a texel, correctly laid out in f64) can come out with a non-positive area once its corners
/// are rounded; moving one of its corners by a grid step or two, where that keeps every
/// triangle around that corner positive, gives it back its orientation without changing
/// anything visible.
fn rounded(atlas: &[DVec2], corners: &[[u32; 3]]) -> Vec<[f32; 2]> {
    let on_grid = |x: f64| ((x * UV_GRID).round() / UV_GRID) as f32;
    let mut at: Vec<[f32; 2]> = atlas.iter().map(|p| [on_grid(p.x), on_grid(p.y)]).collect();
    let area = |at: &[[f32; 2]], c: &[u32; 3]| -> f64 {
        geom::signed_area(c.map(|i| glam::Vec2::from(at[i as usize]).as_dvec2()))
    };
    let flipped: Vec<usize> = (0..corners.len())
        .filter(|&k| {
            area(&at, &corners[k]) <= 0.0
                && geom::signed_area(corners[k].map(|i| atlas[i as usize])) > 0.0
        })
        .collect();
    if flipped.is_empty() {
        return at;
    }
    let mut around: Vec<Vec<usize>> = vec![Vec::new(); at.len()];
    for (k, c) in corners.iter().enumerate() {
        for &n in c {
            around[n as usize].push(k);
        }
    }
    let nudged = |x: f32, steps: i32| (f64::from(x) + f64::from(steps) / UV_GRID) as f32;
    'triangle: for k in flipped {
        for &n in &corners[k] {
            let original = at[n as usize];
            for steps in 1..=4 {
                for (dx, dy) in [
                    (1, 0),
                    (-1, 0),
                    (0, 1),
                    (0, -1),
                    (1, 1),
                    (-1, -1),
                    (1, -1),
                    (-1, 1),
                ] {
                    at[n as usize] = [
                        nudged(original[0], dx * steps),
                        nudged(original[1], dy * steps),
                    ];
                    if around[n as usize]
                        .iter()
                        .all(|&t| area(&at, &corners[t]) > 0.0)
                    {
                        continue 'triangle;
                    }
                }
            }
            at[n as usize] = original;
        }
    }
    at
}

/// Makes UVs for `mesh`, welded from `raw` as `map` says. `plan` is [`Unwrapped::plan`] of an
/// earlier unwrap of the same B-rep with the same options and edits (another tessellation of
/// it): given, its merges are made again instead of searched for, which costs a fraction.
/// `stop` is asked between steps of the work (every face, every merge attempt); when it says
/// true the unwrap ends with `None`.
pub fn unwrap(
    raw: &RawPartMesh,
    mesh: &Mesh,
    map: &WeldMap,
    options: &UvOptions,
    edits: &UvEdits,
    plan: Option<&Plan>,
    stop: &dyn Fn() -> bool,
) -> Option<Unwrapped> {
    let merges = plan.map(|p| p.merges.as_slice());
    let built = charts::build(raw, mesh, map, options, edits, merges, stop)?;
    let mut profile = built.profile;
    let packing_started = std::time::Instant::now();
    // A chart the user painted is theirs: it is packed as they made it.
    let painted = |c: &charts::Chart| {
        c.faces
            .iter()
            .any(|f| edits.merges.iter().any(|g| g.contains(f)))
    };
    let (charts, relaid) = oversized::relay(built.charts, mesh);
    profile.relaid_charts = relaid as u64;
    let (charts, packing, packing_plan) = match options.texels_per_unit {
        // At a fixed density cuts would only shrink the atlas, not sharpen the texture.
        Some(_) => {
            let packing = pack::pack(
                &shapes(&charts),
                options.resolution,
                options.padding,
                options.texels_per_unit,
            );
            (charts, packing, None)
        }
        None => {
            let (resolution, padding) = (options.resolution, options.padding);
            let cutting = match plan.and_then(|p| p.packing) {
                Some(hint) => cut::replay(charts, mesh, resolution, padding, &painted, hint),
                None => cut::pack_cutting(charts, mesh, resolution, padding, &painted),
            };
            profile.cut_charts = cutting.added as u64;
            let packing_plan = cutting.packing.as_ref().map(|p| PackingPlan {
                cut_rounds: cutting.rounds,
                texels_per_unit: p.texels_per_unit,
            });
            (cutting.charts, cutting.packing, packing_plan)
        }
    };
    let layouts = shapes(&charts);
    let packing = packing.or_else(|| pack::pack(&layouts, options.resolution, 0, None));
    let lightmap = options
        .lightmap
        .and_then(|(r, p)| pack::pack(&layouts, r, p, None));

    profile.pack_seconds = packing_started.elapsed().as_secs_f64();

    // Vertices: one per (welded vertex, chart node), so seams split and nothing else does.
    // Every triangle is in exactly one chart (the charts step guarantees it), so every corner
    // below gets a vertex of the rebuilt array.
    let mut out = mesh.clone();
    out.vertex_points.clear();
    out.normals.clear();
    out.triangles = vec![[u32::MAX; 3]; mesh.triangles.len()];
    let mut uvs = Vec::new();
    let mut uvs1 = Vec::new();
    let mut index = std::collections::HashMap::new();
    let mut triangle_charts = vec![0u32; mesh.triangles.len()];
    for (c, chart) in charts.iter().enumerate() {
        let placed = |pk: &Option<pack::Packing>| -> Vec<[f32; 2]> {
            let atlas: Vec<DVec2> = chart
                .uv
                .iter()
                .map(|&p| {
                    pk.as_ref()
                        .map_or(DVec2::ZERO, |pk| pk.placements[c].apply(p))
                })
                .collect();
            rounded(&atlas, &chart.corners)
        };
        let (at, at1) = (
            placed(&packing),
            lightmap.as_ref().map(|_| placed(&lightmap)),
        );
        for (k, &t) in chart.triangles.iter().enumerate() {
            triangle_charts[t as usize] = c as u32;
            let corners = chart.corners[k];
            for (j, &node) in corners.iter().enumerate() {
                let old = mesh.triangles[t as usize][j];
                let v = *index.entry((old, c as u32, node)).or_insert_with(|| {
                    let v = out.vertex_points.len() as u32;
                    out.vertex_points.push(mesh.vertex_points[old as usize]);
                    out.normals.push(mesh.normals[old as usize]);
                    uvs.push(at[node as usize]);
                    uvs1.push(at1.as_ref().map_or([0.0, 0.0], |a| a[node as usize]));
                    v
                });
                out.triangles[t as usize][j] = v;
            }
        }
    }
    debug_assert!(
        out.triangles.iter().all(|t| !t.contains(&u32::MAX)),
        "a triangle is in no chart"
    );
    out.uvs = Some(uvs);
    out.lightmap_uvs = lightmap.is_some().then_some(uvs1);
    out.triangle_charts = Some(triangle_charts);
    let resolution = packing
        .as_ref()
        .map_or(options.resolution, |p| p.resolution);
    out.uv_resolution = resolution;
    let plan = Plan {
        merges: built.plan,
        packing: packing_plan,
    };
    Some(Unwrapped {
        mesh: out,
        warnings: built.warnings,
        profile,
        plan,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::raw::{RawEdgeNodes, RawFace, RawPartMesh};
    use crate::weld::weld_with_map;

    fn face(positions: Vec<[f64; 3]>, triangles: Vec<[u32; 3]>) -> RawFace {
        RawFace {
            surface_type: 0,
            reversed: false,
            uvs: positions.iter().map(|p| [p[0], p[1]]).collect(),
            normals: vec![[0.0, 0.0, 1.0]; positions.len()],
            positions,
            triangles,
        }
    }

    /// A unit square, a face that is one degenerate (collinear) triangle, and a face that is a
    /// needle a millionth as wide as it is long: the last two cannot be flattened as charts
    /// of the usual kind, and must still end in a chart.
    fn awkward_part() -> RawPartMesh {
        let square = face(
            vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [1.0, 1.0, 0.0],
                [0.0, 1.0, 0.0],
            ],
            vec![[0, 1, 2], [0, 2, 3]],
        );
        let collinear = face(
            vec![[2.0, 0.0, 0.0], [3.0, 0.0, 0.0], [4.0, 0.0, 0.0]],
            vec![[0, 1, 2]],
        );
        let mut needle = face(
            vec![[0.0, 2.0, 0.0], [10.0, 2.0, 0.0], [5.0, 2.0 + 1e-5, 0.0]],
            vec![[0, 1, 2]],
        );
        // Its surface parameters are all one point: no warm start to fall back on.
        needle.uvs = vec![[0.0, 0.0]; 3];
        RawPartMesh {
            faces: vec![square, collinear, needle],
            edges: vec![RawEdgeNodes {
                face: 0,
                edge: 0,
                degenerated: false,
                nodes: vec![0, 1],
            }],
            failed_faces: 0,
            filled_faces: 0,
            collapsed_faces: 0,
            unfolded_faces: 0,
            checks: Vec::new(),
        }
    }

    /// `raw` welded and unwrapped with the default options, following `plan` if given.
    fn unwrapped(raw: &RawPartMesh, plan: Option<&Plan>) -> Unwrapped {
        let (mesh, map) = weld_with_map(raw, 20.0, 1e-9);
        unwrap(
            raw,
            &mesh,
            &map,
            &UvOptions::default(),
            &UvEdits::default(),
            plan,
            &|| false,
        )
        .expect("not stopped")
    }

    #[test]
    fn every_triangle_ends_in_a_chart_with_valid_vertices() {
        let raw = awkward_part();
        let (mesh, _) = weld_with_map(&raw, 20.0, 1e-9);
        assert_eq!(mesh.triangle_count(), 4);
        let out = unwrapped(&raw, None).mesh;
        let uvs = out.uvs.as_ref().expect("uvs");
        let charts = out.triangle_charts.as_ref().expect("charts");
        assert_eq!(out.triangles.len(), mesh.triangles.len());
        let summaries = metrics::charts(&out);
        for (t, tri) in out.triangles.iter().enumerate() {
            for (j, &v) in tri.iter().enumerate() {
                assert!((v as usize) < out.vertex_points.len(), "triangle {t}");
                assert!((v as usize) < uvs.len());
                assert_eq!(
                    out.vertex_points[v as usize],
                    mesh.vertex_points[mesh.triangles[t][j] as usize],
                    "triangle {t} corner {j} moved to another point"
                );
            }
            let chart = summaries
                .iter()
                .find(|c| c.id == charts[t])
                .expect("its chart is listed");
            assert!(chart.faces.contains(&mesh.triangle_faces[t]));
        }
        // Each of the three faces has a chart of its own (nothing smooth joins them).
        assert_eq!(summaries.len(), 3);
        let m = metrics::measure(&out, 1024);
        assert_eq!((m.flipped, m.overlapping_pairs, m.mirrored), (0, 0, 0));
    }

    /// Two unit squares side by side in one plane, each a face, sharing the edge x = 1.
    fn two_coplanar_faces() -> RawPartMesh {
        let left = face(
            vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [1.0, 1.0, 0.0],
                [0.0, 1.0, 0.0],
            ],
            vec![[0, 1, 2], [0, 2, 3]],
        );
        let right = face(
            vec![
                [1.0, 0.0, 0.0],
                [2.0, 0.0, 0.0],
                [2.0, 1.0, 0.0],
                [1.0, 1.0, 0.0],
            ],
            vec![[0, 1, 2], [0, 2, 3]],
        );
        RawPartMesh {
            faces: vec![left, right],
            edges: vec![
                RawEdgeNodes {
                    face: 0,
                    edge: 0,
                    degenerated: false,
                    nodes: vec![1, 2],
                },
                RawEdgeNodes {
                    face: 1,
                    edge: 0,
                    degenerated: false,
                    nodes: vec![0, 3],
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
    fn faces_without_edges_merge_where_their_boundaries_meet() {
        // The same two squares as read from a file's tessellated geometry: no B-rep edges,
        // only nodes at the same coordinates where the faces meet.
        let mut raw = two_coplanar_faces();
        raw.edges.clear();
        let unwrapped = unwrapped(&raw, None);
        assert_eq!(
            metrics::charts(&unwrapped.mesh).len(),
            1,
            "the two faces merge"
        );
        let m = metrics::measure(&unwrapped.mesh, 1024);
        assert_eq!((m.flipped, m.overlapping_pairs), (0, 0));
    }

    #[test]
    fn a_plan_replays_the_merges_of_an_earlier_unwrap() {
        let raw = two_coplanar_faces();
        let run = |plan: Option<&Plan>| unwrapped(&raw, plan);
        let fresh = run(None);
        assert_eq!(metrics::charts(&fresh.mesh).len(), 1, "the two faces merge");
        assert_eq!(fresh.plan.merges.len(), 1);
        assert!(fresh.plan.packing.is_some());
        let replayed = run(Some(&fresh.plan));
        assert_eq!(metrics::charts(&replayed.mesh).len(), 1);
        assert_eq!(
            replayed.profile.merge_attempts, 1,
            "only the planned merge is tried"
        );
        // The packing starts from the density found before, and ends at least as dense.
        let density = |u: &Unwrapped| u.plan.packing.expect("searched").texels_per_unit;
        assert!(density(&replayed) >= density(&fresh));
        assert!(density(&replayed) <= 1.02 * density(&fresh));
        // An empty plan merges nothing: the plan, not a search, decides.
        assert_eq!(metrics::charts(&run(Some(&Plan::default())).mesh).len(), 2);
    }
}
