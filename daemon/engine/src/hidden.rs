//! Hidden-geometry removal, a step over the meshed scene before the writers: which occurrences
//! (and which of their parts' B-rep faces) no view from outside the assembly reaches, and the
//! scene and meshes without them (or with them tagged for review).
//!
//! The rays are [`cadmesh_geometry::visibility`]'s: parallel sheets from directions spread
//! over the sphere, one over the assembly and one aimed at each occurrence, first hit counts.
//! It errs one way only: whatever a ray meets is kept, so a part is removed only when no ray of
//! any direction reached it; what the sampling could miss is a gap narrower than the finer of
//! the two sheets' spacings ([`HiddenOptions::rays_across`] over the assembly,
//! [`RAYS_PER_PART`] over each occurrence).
//! A prototype's face is dropped only when it is hidden in every occurrence that remains (the
//! mesh stays shared by all of them), and only after a last look aimed at it
//! ([`CONFIRM_SAMPLES`] points on it, every direction): the sheets' rays can pass either side
//! of a slit narrower than their spacing, rays through the face's own points cannot.

use crate::scene::Scene;
use cadmesh_geometry::mesh::Mesh;
use cadmesh_geometry::visibility::{Occurrence, RayScene, Seen};
use glam::DVec3;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// What hidden-geometry removal looks at.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum HiddenMode {
    /// Nothing: every occurrence is written.
    #[default]
    Off,
    /// Occurrences that no ray meets.
    Parts,
    /// Those, and the B-rep faces no ray meets in any occurrence of their part.
    Faces,
}

/// Hidden-geometry removal's settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HiddenOptions {
    /// What is looked at.
    pub mode: HiddenMode,
    /// Keep what is hidden, named in the report and tagged in the output (glTF node extras,
    /// an FBX user property) for a person to review, instead of removing it.
    pub tag_only: bool,
    /// View directions spread evenly over the sphere, besides the 26 of a cube's faces,
    /// edges and corners that are always looked from.
    pub directions: u32,
    /// Rays across the assembly's bounding sphere in each direction's sheet: a gap of
    /// 2 / `rays_across` of the assembly's diagonal is always crossed by a ray.
    pub rays_across: u32,
}

impl Default for HiddenOptions {
    fn default() -> HiddenOptions {
        HiddenOptions {
            mode: HiddenMode::Off,
            tag_only: false,
            // About 18° between neighbouring directions, and a ray every 0.8 % of the
            // assembly's diagonal: a gap of 1 % of it is crossed by a ray of every sheet that
            // can see through it.
            directions: DEFAULT_DIRECTIONS,
            rays_across: DEFAULT_RAYS_ACROSS,
        }
    }
}

/// Rays across each occurrence's own disc, per direction, besides the assembly's sheet: a
/// part far smaller than the assembly's ray spacing (a bolt on a long skid) is looked at at
/// its own scale. The same in faces mode: a face the sheets miss gets the last look aimed at
/// its own points, which is what finds a face seen through a narrow gap. (16 × 16 here cost
/// 2.6× the step's time on plant-1435 and, its spacing counting smaller faces as ones the rays
/// can be sure of, removed 10 small faces more that the 8 × 8 grid keeps as unsure.)
pub const RAYS_PER_PART: u32 = 8;

/// Points on each face no sheet met at which rays are aimed from every direction before the
/// face is called hidden (faces mode): the sheets' rays can pass either side of a slit
/// narrower than their spacing.
pub const CONFIRM_SAMPLES: usize = 256;

/// Default view directions.
pub const DEFAULT_DIRECTIONS: u32 = 128;
/// Default rays across the assembly.
pub const DEFAULT_RAYS_ACROSS: u32 = 256;
/// Bounds on the settings (beyond them a request would run for hours).
pub const MAX_DIRECTIONS: u32 = 16_384;
/// See [`MAX_DIRECTIONS`].
pub const MAX_RAYS_ACROSS: u32 = 4096;

impl HiddenOptions {
    /// Whether the step runs at all.
    pub fn is_on(&self) -> bool {
        self.mode != HiddenMode::Off
    }

    /// The settings checked; the message names the field.
    pub fn validate(&self) -> Result<(), String> {
        if !(1..=MAX_DIRECTIONS).contains(&self.directions) {
            return Err(format!(
                "hidden directions must be 1 to {MAX_DIRECTIONS}, not {}",
                self.directions
            ));
        }
        if !(2..=MAX_RAYS_ACROSS).contains(&self.rays_across) {
            return Err(format!(
                "hidden rays across must be 2 to {MAX_RAYS_ACROSS}, not {}",
                self.rays_across
            ));
        }
        Ok(())
    }
}

/// What the step found (and removed, unless it only tagged).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct HiddenReport {
    /// The mode it ran in.
    pub mode: HiddenMode,
    /// Whether it only tagged.
    pub tag_only: bool,
    /// The hidden occurrences, as node paths (`Assembly/Housing/Bolt`).
    pub occurrences: Vec<String>,
    /// B-rep faces hidden in every occurrence of their part, summed over parts (faces mode),
    /// not counting the faces of parts whose every occurrence is hidden.
    pub faces: usize,
    /// Triangles the scene draws (each occurrence counted), before and after the step.
    pub triangles_before: u64,
    /// See [`HiddenReport::triangles_before`]; the same when it only tagged.
    pub triangles_after: u64,
    /// Occurrences with a mesh, before the step.
    pub occurrences_before: usize,
    /// Rays cast.
    pub rays: u64,
    /// Wall time.
    pub elapsed: Duration,
}

/// Per node and per prototype face, what is hidden.
#[derive(Debug, Clone, PartialEq)]
pub struct Hidden {
    /// Per node: a leaf occurrence that no ray met.
    pub nodes: Vec<bool>,
    /// Per prototype, faces met in none of its occurrences (faces mode; empty otherwise).
    pub faces: Vec<Vec<bool>>,
    /// The figures.
    pub report: HiddenReport,
}

/// Faces mode: every face no sheet met in any occurrence of its part is looked at once more,
/// with rays aimed at points on it ([`RayScene::confirm_face`], [`CONFIRM_SAMPLES`] points,
/// every direction), occurrence after occurrence until one sees it; `face_seen` takes what
/// they find. The rays cast.
fn confirm_faces(
    rays: &RayScene,
    shown: &[(usize, usize, &Mesh)],
    seen: &Seen,
    face_seen: &mut [Option<Vec<bool>>],
    directions: &[DVec3],
    threads: usize,
    stop: &(dyn Fn() -> bool + Sync),
) -> u64 {
    // (prototype, face, the occurrences of it that rays met).
    let mut units: Vec<(usize, usize, Vec<u32>)> = Vec::new();
    for (p, faces) in face_seen.iter().enumerate() {
        let Some(faces) = faces else { continue };
        let of_part: Vec<u32> = shown
            .iter()
            .enumerate()
            .filter(|(o, &(_, q, _))| q == p && seen.occurrences[*o])
            .map(|(o, _)| o as u32)
            .collect();
        for (f, _) in faces.iter().enumerate().filter(|(_, s)| !**s) {
            units.push((p, f, of_part.clone()));
        }
    }
    let next = AtomicUsize::new(0);
    let found = std::sync::Mutex::new(Vec::new());
    let cast = std::sync::atomic::AtomicU64::new(0);
    std::thread::scope(|s| {
        for _ in 0..threads.clamp(1, units.len().max(1)) {
            s.spawn(|| loop {
                let Some((p, f, occurrences)) = units.get(next.fetch_add(1, Ordering::Relaxed))
                else {
                    return;
                };
                if stop() {
                    return;
                }
                let mut mine = 0;
                let visible = occurrences.iter().any(|&o| {
                    rays.confirm_face(o, *f as u32, directions, CONFIRM_SAMPLES, &mut mine)
                });
                cast.fetch_add(mine, Ordering::Relaxed);
                if visible {
                    found
                        .lock()
                        .unwrap_or_else(|e| e.into_inner())
                        .push((*p, *f));
                }
            });
        }
    });
    for (p, f) in found.into_inner().unwrap_or_else(|e| e.into_inner()) {
        if let Some(faces) = &mut face_seen[p] {
            faces[f] = true;
        }
    }
    cast.into_inner()
}

/// Casts the rays over `scene` with `meshes[p]` prototype `p`'s mesh, on `threads` threads;
/// `None` when `stop()` said so between batches of directions.
pub fn find(
    scene: &Scene,
    meshes: &[Option<Arc<Mesh>>],
    options: &HiddenOptions,
    threads: usize,
    stop: &(dyn Fn() -> bool + Sync),
) -> Option<Hidden> {
    let started = Instant::now();
    let world = scene.world_transforms();
    // Occurrences: every node that shows a non-empty mesh.
    let mut shown: Vec<(usize, usize, &Mesh)> = Vec::new(); // (node, prototype, mesh)
    for (i, n) in scene.nodes.iter().enumerate() {
        let Some(p) = n.prototype.map(|p| p as usize) else {
            continue;
        };
        if let Some(m) = meshes.get(p).and_then(|m| m.as_deref()) {
            if !m.triangles.is_empty() {
                shown.push((i, p, m));
            }
        }
    }
    let occurrences: Vec<Occurrence<'_>> = shown
        .iter()
        .map(|&(i, _, mesh)| Occurrence {
            mesh,
            transform: world[i].0,
        })
        .collect();
    let rays = RayScene::new(&occurrences);
    let directions = RayScene::directions(options.directions as usize);
    // Small batches handed out in turn, so that a stop is heard within a batch's time.
    const BATCH: usize = 4;
    let next = AtomicUsize::new(0);
    let seen = std::thread::scope(|s| {
        let workers: Vec<_> = (0..threads.clamp(1, directions.len().max(1)))
            .map(|_| {
                s.spawn(|| {
                    let mut mine: Option<Seen> = None;
                    loop {
                        let at = next.fetch_add(BATCH, Ordering::Relaxed);
                        if at >= directions.len() || stop() {
                            return mine;
                        }
                        let batch = &directions[at..(at + BATCH).min(directions.len())];
                        let seen = rays.look(batch, options.rays_across, RAYS_PER_PART);
                        match &mut mine {
                            Some(m) => m.merge(&seen),
                            None => mine = Some(seen),
                        }
                    }
                })
            })
            .collect();
        let mut all = rays.look(&[], options.rays_across, RAYS_PER_PART);
        for w in workers {
            // A panic in the ray code is a bug of ours; it goes on as one.
            let seen = w.join().unwrap_or_else(|e| std::panic::resume_unwind(e));
            if let Some(seen) = seen {
                all.merge(&seen);
            }
        }
        all
    });
    if stop() {
        return None;
    }

    let mut nodes = vec![false; scene.nodes.len()];
    let mut report = HiddenReport {
        mode: options.mode,
        tag_only: options.tag_only,
        occurrences_before: shown.len(),
        rays: seen.rays,
        ..HiddenReport::default()
    };
    // Per prototype: faces seen in some occurrence, and whether any occurrence stays.
    let mut face_seen: Vec<Option<Vec<bool>>> = vec![None; scene.prototypes.len()];
    for (o, &(i, p, mesh)) in shown.iter().enumerate() {
        report.triangles_before += mesh.triangles.len() as u64;
        if !seen.occurrences[o] {
            nodes[i] = true;
            report.occurrences.push(node_path(scene, i));
            continue;
        }
        let faces = &seen.faces[o];
        match &mut face_seen[p] {
            Some(f) => f.iter_mut().zip(faces).for_each(|(a, b)| *a |= *b),
            slot => *slot = Some(faces.clone()),
        }
    }
    if options.mode == HiddenMode::Faces {
        report.rays += confirm_faces(
            &rays,
            &shown,
            &seen,
            &mut face_seen,
            &directions,
            threads,
            stop,
        );
        if stop() {
            return None;
        }
    }
    let faces: Vec<Vec<bool>> = match options.mode {
        HiddenMode::Faces => face_seen
            .iter()
            .map(|f| {
                f.as_ref()
                    .map_or(Vec::new(), |f| f.iter().map(|s| !s).collect())
            })
            .collect(),
        _ => Vec::new(),
    };
    report.faces = faces.iter().flatten().filter(|&&h| h).count();
    report.triangles_after = if options.tag_only {
        report.triangles_before
    } else {
        shown
            .iter()
            .filter(|&&(i, _, _)| !nodes[i])
            .map(|&(_, p, m)| match faces.get(p) {
                Some(drop) => m
                    .triangle_faces
                    .iter()
                    .filter(|&&f| !drop.get(f as usize).copied().unwrap_or(false))
                    .count() as u64,
                None => m.triangles.len() as u64,
            })
            .sum()
    };
    report.elapsed = started.elapsed();
    Some(Hidden {
        nodes,
        faces,
        report,
    })
}

/// `scene` without the hidden occurrences (and the groups they leave empty), and `meshes`
/// without the prototypes nothing shows any more (faces are [`drop_faces`]' job, after the
/// levels of detail are made from whole meshes). Prototype indices stay as they were, so the
/// cache's keys and the meshes still match.
pub fn prune(
    scene: &Scene,
    meshes: &[Option<Arc<Mesh>>],
    hidden: &Hidden,
) -> (Scene, Vec<Option<Arc<Mesh>>>) {
    let children = scene.children();
    // Parents come before children: walk backwards so a group knows whether any child stays.
    // A hidden occurrence that still has children stays as a group without its mesh.
    let mut keep = vec![true; scene.nodes.len()];
    for i in (0..scene.nodes.len()).rev() {
        let child_kept = children[i].iter().any(|&c| keep[c as usize]);
        keep[i] = if hidden.nodes.get(i).copied().unwrap_or(false) {
            child_kept
        } else {
            children[i].is_empty() || scene.nodes[i].prototype.is_some() || child_kept
        };
    }
    let mut new_index = vec![u32::MAX; scene.nodes.len()];
    let mut pruned = scene.clone();
    pruned.nodes.clear();
    for (i, n) in scene.nodes.iter().enumerate() {
        if !keep[i] {
            continue;
        }
        new_index[i] = pruned.nodes.len() as u32;
        let mut n = n.clone();
        n.parent = n.parent.map(|p| new_index[p as usize]);
        if hidden.nodes.get(i).copied().unwrap_or(false) {
            n.prototype = None;
        }
        pruned.nodes.push(n);
    }
    let mut used = vec![false; scene.prototypes.len()];
    for n in &pruned.nodes {
        if let Some(p) = n.prototype {
            used[p as usize] = true;
        }
    }
    let meshes = meshes
        .iter()
        .enumerate()
        .map(|(p, m)| m.clone().filter(|_| used.get(p).copied().unwrap_or(false)))
        .collect();
    (pruned, meshes)
}

/// `meshes[p]` without the faces hidden in every occurrence of prototype `p` (faces mode).
pub fn drop_faces(meshes: &mut [Option<Arc<Mesh>>], hidden: &Hidden) {
    for (m, drop) in meshes.iter_mut().zip(&hidden.faces) {
        if let Some(mesh) = m {
            if drop.iter().any(|&h| h) {
                *mesh = Arc::new(mesh.without_faces(drop));
            }
        }
    }
}

/// `Root/Group/Part`: the display names from the root down.
pub fn node_path(scene: &Scene, node: usize) -> String {
    let mut names = Vec::new();
    let mut at = Some(node);
    // Bounded by the node count: a malformed parent cycle cannot loop forever.
    for _ in 0..scene.nodes.len() {
        let Some(i) = at else { break };
        let Some(n) = scene.nodes.get(i) else { break };
        names.push(n.display_name());
        at = n.parent.map(|p| p as usize);
    }
    names.reverse();
    names.join("/")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{BrepKey, Node, PartId, Prototype, SceneId, Transform};

    /// Axis-aligned boxes as one mesh, outward, six B-rep faces each (box k: faces 6k..6k+6).
    fn boxes(boxes: &[([f32; 3], [f32; 3])]) -> Arc<Mesh> {
        let mut m = Mesh::default();
        for (k, &(lo, hi)) in boxes.iter().enumerate() {
            let base = m.points.len() as u32;
            for i in 0..8 {
                m.points.push([
                    if i & 1 == 0 { lo[0] } else { hi[0] },
                    if i & 2 == 0 { lo[1] } else { hi[1] },
                    if i & 4 == 0 { lo[2] } else { hi[2] },
                ]);
            }
            let quads = [
                [0, 2, 3, 1],
                [4, 5, 7, 6],
                [0, 1, 5, 4],
                [2, 6, 7, 3],
                [0, 4, 6, 2],
                [1, 3, 7, 5],
            ];
            for (f, q) in quads.iter().enumerate() {
                for t in [[q[0], q[1], q[2]], [q[0], q[2], q[3]]] {
                    m.triangles.push(t.map(|v| base + v));
                    m.triangle_faces.push((6 * k + f) as u32);
                }
            }
        }
        m.vertex_points = (0..m.points.len() as u32).collect();
        m.normals = vec![[0.0, 0.0, 1.0]; m.points.len()];
        m.face_count = 6 * boxes.len() as u32;
        Arc::new(m)
    }

    fn node(name: &str, parent: Option<u32>, prototype: Option<u32>, x: f64) -> Node {
        let mut transform = Transform::IDENTITY;
        transform.0[3] = x;
        Node {
            name: name.into(),
            instance_name: String::new(),
            parent,
            transform,
            prototype,
            material: None,
            metadata: Vec::new(),
        }
    }

    fn prototype(name: &str) -> Prototype {
        Prototype {
            id: PartId(name.into()),
            name: name.into(),
            brep: BrepKey([0; 32]),
            shape: Default::default(),
            material: None,
            face_materials: Vec::new(),
            params: Default::default(),
            uv: Default::default(),
            metadata: Vec::new(),
        }
    }

    /// A closed housing (with an internal rib: a second box inside its own mesh), a block in
    /// a group inside it, and the same block's prototype again outside (moved by x = 5; the
    /// group is moved by 0.1 to check that placements compose).
    fn plant() -> (Scene, Vec<Option<Arc<Mesh>>>) {
        let scene = Scene {
            id: SceneId("s".into()),
            source_name: "plant.step".into(),
            unit_to_meter: 0.001,
            file_unit: "MM".into(),
            codepage: String::new(),
            nodes: vec![
                node("Plant", None, None, 0.0),
                node("Housing", Some(0), Some(0), 0.0),
                node("Inside", Some(0), None, 0.1),
                node("Block", Some(2), Some(1), 0.0),
                node("Spare block", Some(0), Some(1), 5.0),
            ],
            prototypes: vec![prototype("housing"), prototype("block")],
            materials: Vec::new(),
            warnings: Vec::new(),
            source_bytes: 0,
            imported_at: 0,
            reader: String::new(),
        };
        let housing = boxes(&[([-1.0; 3], [1.0; 3]), ([-0.9, -0.9, 0.6], [0.9, 0.9, 0.8])]);
        let block = boxes(&[([-0.3; 3], [0.3; 3])]);
        (scene, vec![Some(housing), Some(block)])
    }

    fn options(mode: HiddenMode) -> HiddenOptions {
        HiddenOptions {
            mode,
            directions: 48,
            rays_across: 64,
            ..HiddenOptions::default()
        }
    }

    #[test]
    fn the_block_inside_the_housing_is_removed_with_its_empty_group() {
        let (scene, meshes) = plant();
        let hidden = find(&scene, &meshes, &options(HiddenMode::Parts), 2, &|| false).unwrap();
        assert_eq!(hidden.nodes, [false, false, false, true, false]);
        assert_eq!(hidden.report.occurrences, ["Plant/Inside/Block"]);
        assert_eq!(hidden.report.occurrences_before, 3);
        assert_eq!(hidden.report.triangles_before, 24 + 12 + 12);
        assert_eq!(hidden.report.triangles_after, 24 + 12);
        assert!(hidden.faces.is_empty());

        let (pruned, kept) = prune(&scene, &meshes, &hidden);
        let names: Vec<&str> = pruned.nodes.iter().map(|n| n.name.as_str()).collect();
        assert_eq!(names, ["Plant", "Housing", "Spare block"]);
        assert_eq!(pruned.nodes[2].parent, Some(0));
        // The block's prototype still shows outside.
        assert!(kept.iter().all(Option::is_some));
    }

    #[test]
    fn faces_mode_drops_the_internal_rib_and_keeps_the_shared_mesh_whole_elsewhere() {
        let (scene, mut meshes) = plant();
        let hidden = find(&scene, &meshes, &options(HiddenMode::Faces), 2, &|| false).unwrap();
        let rib: Vec<bool> = (0..12).map(|f| f >= 6).collect();
        assert_eq!(hidden.faces[0], rib);
        assert_eq!(
            hidden.faces[1],
            vec![false; 6],
            "the spare block is seen whole"
        );
        assert_eq!(hidden.report.faces, 6);
        assert_eq!(hidden.report.triangles_after, 12 + 12);
        drop_faces(&mut meshes, &hidden);
        let housing = meshes[0].as_ref().unwrap();
        assert_eq!(housing.triangles.len(), 12);
        assert_eq!(housing.check().boundary_edges, 0);
    }

    #[test]
    fn a_block_moved_out_of_the_housing_is_seen() {
        let (mut scene, meshes) = plant();
        scene.nodes[2].transform.0[3] = 3.0;
        let hidden = find(&scene, &meshes, &options(HiddenMode::Parts), 1, &|| false).unwrap();
        assert!(hidden.nodes.iter().all(|&h| !h));
        assert!(hidden.report.occurrences.is_empty());
    }

    #[test]
    fn a_stop_ends_the_search_without_a_result() {
        let (scene, meshes) = plant();
        assert!(find(&scene, &meshes, &options(HiddenMode::Parts), 2, &|| true).is_none());
    }

    #[test]
    fn settings_out_of_range_are_refused_by_name() {
        let mut o = options(HiddenMode::Parts);
        o.directions = 0;
        assert!(o.validate().unwrap_err().contains("directions"));
        o.directions = 8;
        o.rays_across = MAX_RAYS_ACROSS + 1;
        assert!(o.validate().unwrap_err().contains("rays across"));
    }
}
