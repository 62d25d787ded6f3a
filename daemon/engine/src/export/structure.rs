//! The output's structure, reshaped for a game engine: a part's faces split by colour, the
//! hierarchy flattened, parts merged into one mesh per material (or one mesh) per group.
//!
//! These are steps over a resolved [`ExportScene`] — its nodes, meshes and each node's
//! materials already decided — in this order: split, flatten, merge. The writers see only the
//! result. Instancing survives wherever it can: a split part's pieces are shared by all its
//! occurrences, and groups whose contents are the same meshes at the same relative placements
//! share one merged mesh. A merged mesh holds a copy of every part it takes in (that is what
//! one draw call costs), its charts repacked into one atlas at one texel density
//! ([`cadmesh_geometry::uv::repack`]), its levels of detail merged level by level.

use super::{ExportScene, OutLevel, OutMesh, OutNode};
use crate::lod::{PIXEL_ERROR, SCREEN_HEIGHT};
use crate::scene::{world_placements, Transform};
use cadmesh_geometry::combine::{chart_count, combine, placement_from_rows, Piece};
use cadmesh_geometry::mesh::Mesh;
use cadmesh_geometry::uv::repack::repack;
use glam::DAffine3;
use std::borrow::Cow;
use std::collections::HashMap;
use std::sync::Arc;

/// How parts are merged.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Merge {
    /// Every occurrence keeps its own node.
    #[default]
    Off,
    /// One mesh per material per group: the fewest draw calls.
    ByMaterial,
    /// One mesh per group, a material slot per material.
    All,
}

/// What the structure step does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StructureOptions {
    /// Parts merged, and how.
    pub merge: Merge,
    /// Each node at this depth of the tree (0: the roots, the whole scene) is one group
    /// whose parts merge.
    pub merge_depth: u32,
    /// No hierarchy: every occurrence directly under one root, at its world placement.
    pub flatten: bool,
    /// A part whose faces have different colours becomes one mesh per colour.
    pub split_by_face_colour: bool,
}

impl StructureOptions {
    /// True when it changes anything.
    pub fn is_on(&self) -> bool {
        self.merge != Merge::Off || self.flatten || self.split_by_face_colour
    }

    /// Refuses what cannot mean anything: a merge depth below a flattened tree's one level.
    pub fn validate(&self) -> Result<(), String> {
        if self.flatten && self.merge != Merge::Off && self.merge_depth > 1 {
            return Err(format!(
                "merge depth {} is below a flattened scene's one level (use 0 or 1)",
                self.merge_depth
            ));
        }
        Ok(())
    }
}

/// What the structure step changed, counted as the file draws it (instances included).
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct StructureReport {
    /// Nodes before and after.
    pub nodes: [u64; 2],
    /// Distinct meshes before and after.
    pub meshes: [u64; 2],
    /// Draw calls (a node's material slots that have triangles) before and after.
    pub draw_calls: [u64; 2],
    /// LOD0 triangles drawn before and after (each occurrence counted).
    pub triangles: [u64; 2],
    /// Per level after LOD0, the parts merged meshes leave out of it as too small to see
    /// while it shows (each occurrence counted).
    pub dropped: Vec<u64>,
}

/// What one snapshot of the scene draws.
#[derive(Debug, Clone)]
struct Counts {
    nodes: u64,
    meshes: u64,
    draw_calls: u64,
    triangles: u64,
    dropped: Vec<u64>,
}

impl ExportScene {
    /// Reshapes the scene as `options` ask (split, flatten, merge) and reports the change.
    pub fn restructure(&mut self, options: &StructureOptions) -> StructureReport {
        let before = self.counts();
        if options.split_by_face_colour {
            self.split_by_slot();
        }
        if options.flatten {
            self.flatten();
        }
        if options.merge != Merge::Off {
            self.merge(options.merge, options.merge_depth);
        }
        let after = self.counts();
        StructureReport {
            nodes: [before.nodes, after.nodes],
            meshes: [before.meshes, after.meshes],
            draw_calls: [before.draw_calls, after.draw_calls],
            triangles: [before.triangles, after.triangles],
            dropped: after.dropped,
        }
    }

    fn counts(&self) -> Counts {
        let mut c = Counts {
            nodes: self.nodes.len() as u64,
            meshes: self.meshes.len() as u64,
            draw_calls: 0,
            triangles: 0,
            dropped: Vec::new(),
        };
        let used_slots: Vec<u64> = self
            .meshes
            .iter()
            .map(|m| {
                let mut used = vec![false; m.slot_count as usize];
                for &s in &m.triangle_slots {
                    used[s as usize] = true;
                }
                used.iter().filter(|u| **u).count() as u64
            })
            .collect();
        for (m, _) in self.nodes.iter().filter_map(|n| n.mesh.as_ref()) {
            c.draw_calls += used_slots[*m];
            let mesh = &self.meshes[*m];
            c.triangles += mesh.mesh.triangle_count() as u64;
            if c.dropped.len() < mesh.lods.len() {
                c.dropped.resize(mesh.lods.len(), 0);
            }
            for (d, level) in c.dropped.iter_mut().zip(&mesh.lods) {
                *d += u64::from(level.dropped);
            }
        }
        c
    }

    /// Each node's placement in the output frame (output units).
    fn world_transforms(&self) -> Vec<Transform> {
        world_placements(self.nodes.iter().map(|n| (n.parent, &n.transform)))
    }

    /// Every mesh with more than one used slot becomes one mesh per slot; the nodes showing
    /// it get a child per slot instead (the pieces shared by all of them).
    fn split_by_slot(&mut self) {
        let mut added: Vec<OutMesh> = Vec::new();
        let mut pieces_of: Vec<Vec<(u32, usize)>> = vec![Vec::new(); self.meshes.len()];
        for (m, mesh) in self.meshes.iter().enumerate() {
            let split: Vec<(u32, OutMesh)> = (0..mesh.slot_count)
                .filter_map(|slot| Some((slot, slot_piece(mesh, slot)?)))
                .collect();
            if split.len() < 2 {
                continue;
            }
            for (slot, piece) in split {
                pieces_of[m].push((slot, self.meshes.len() + added.len()));
                added.push(piece);
            }
        }
        self.meshes.append(&mut added);
        for i in 0..self.nodes.len() {
            let Some((m, materials)) = self.nodes[i].mesh.clone() else {
                continue;
            };
            if pieces_of[m].is_empty() {
                continue;
            }
            self.nodes[i].mesh = None;
            for &(slot, piece) in &pieces_of[m] {
                let material = materials[slot as usize];
                self.nodes.push(OutNode {
                    name: format!("{}_{}", self.nodes[i].name, self.materials[material].name),
                    parent: Some(i),
                    transform: Transform::IDENTITY,
                    mesh: Some((piece, vec![material])),
                    hidden: self.nodes[i].hidden,
                    // The product's data stays on the node the pieces hang under.
                    metadata: Vec::new(),
                });
            }
        }
        self.drop_unused_meshes();
    }

    /// One root (named after the scene) with every node that shows a mesh under it, at its
    /// world placement; the groups between go.
    fn flatten(&mut self) {
        let world = self.world_transforms();
        let root = OutNode {
            name: self.name.clone(),
            parent: None,
            transform: Transform::IDENTITY,
            mesh: None,
            hidden: false,
            metadata: Vec::new(),
        };
        let shown = self
            .nodes
            .iter()
            .zip(world)
            .filter(|(n, _)| n.mesh.is_some())
            .map(|(n, transform)| OutNode {
                parent: Some(0),
                transform,
                ..n.clone()
            });
        self.nodes = std::iter::once(root).chain(shown).collect();
    }

    /// Each node at `depth` takes in the meshes of its whole subtree: one per material
    /// (`ByMaterial`, as children when there are several) or one with a slot per material
    /// (`All`). Nodes above `depth` stay as they are.
    fn merge(&mut self, how: Merge, depth: u32) {
        let n = self.nodes.len();
        // Per node: its group (the ancestor at `depth`, or itself) and its placement there.
        let mut level = vec![0u32; n];
        let mut group: Vec<Option<usize>> = vec![None; n];
        let mut relative: Vec<Transform> = vec![Transform::IDENTITY; n];
        for i in 0..n {
            if let Some(p) = self.nodes[i].parent {
                level[i] = level[p] + 1;
                if level[i] > depth {
                    group[i] = group[p];
                    relative[i] = relative[p].then_after(&self.nodes[i].transform);
                }
            }
            if level[i] == depth {
                group[i] = Some(i);
            }
        }
        let mut members: HashMap<usize, Vec<usize>> = HashMap::new();
        for (i, (g, node)) in group.iter().zip(&self.nodes).enumerate() {
            if let (Some(g), Some(_)) = (g, &node.mesh) {
                members.entry(*g).or_default().push(i);
            }
        }
        // A group's descendants go: their meshes are in the group's now.
        let mut keep: Vec<bool> = (0..n).map(|i| group[i].is_none_or(|g| g == i)).collect();
        // Groups with the same content (meshes, materials, placements) share their meshes.
        let mut made: HashMap<Vec<u64>, Vec<(usize, Vec<usize>)>> = HashMap::new();
        let mut added: Vec<OutMesh> = Vec::new();
        let mut children: Vec<OutNode> = Vec::new();
        for g in 0..n {
            let Some(nodes) = members.get(&g) else {
                continue;
            };
            if nodes == &[g] {
                continue; // a part at the group's depth: nothing to merge
            }
            let pieces: Vec<Member> = nodes
                .iter()
                .map(|&i| {
                    let (mesh, materials) = self.nodes[i].mesh.clone().unwrap_or_default();
                    Member {
                        mesh,
                        materials,
                        placement: affine(&relative[i], self.scale),
                    }
                })
                .collect();
            let key = content_key(&pieces);
            let merged = match made.get(&key) {
                Some(m) => m.clone(),
                None => {
                    let name = &self.nodes[g].name;
                    let mut out = Vec::new();
                    for (mesh, materials) in self.merged(&pieces, how, name) {
                        out.push((self.meshes.len() + added.len(), materials));
                        added.push(mesh);
                    }
                    made.insert(key, out.clone());
                    out
                }
            };
            let hidden = nodes.iter().all(|&i| self.nodes[i].hidden);
            let node = &mut self.nodes[g];
            node.hidden = hidden;
            if let [(m, materials)] = merged.as_slice() {
                node.mesh = Some((*m, materials.clone()));
                continue;
            }
            node.mesh = None;
            for (m, materials) in merged {
                let material = &self.materials[materials[0]].name;
                children.push(OutNode {
                    name: format!("{}_{material}", node.name),
                    parent: Some(g),
                    transform: Transform::IDENTITY,
                    mesh: Some((m, materials)),
                    hidden,
                    metadata: Vec::new(),
                });
            }
        }
        self.meshes.append(&mut added);
        self.nodes.extend(children);
        keep.resize(self.nodes.len(), true);
        self.keep_nodes(&keep);
        self.drop_unused_meshes();
    }

    /// The merged meshes of one group, each with the output materials of its slots.
    fn merged(&self, pieces: &[Member], how: Merge, name: &str) -> Vec<(OutMesh, Vec<usize>)> {
        let mut materials: Vec<usize> = Vec::new();
        for p in pieces {
            for &m in &p.materials {
                if !materials.contains(&m) {
                    materials.push(m);
                }
            }
        }
        match how {
            Merge::Off => Vec::new(),
            Merge::All => {
                let slot = |p: &Member, s: u32| {
                    let m = p.materials[s as usize];
                    materials.iter().position(|&x| x == m).map(|k| k as u32)
                };
                self.combined(pieces, &slot, materials.len() as u32, name.to_owned())
                    .map(|mesh| (mesh, materials.clone()))
                    .into_iter()
                    .collect()
            }
            Merge::ByMaterial => materials
                .iter()
                .filter_map(|&material| {
                    let slot =
                        |p: &Member, s: u32| (p.materials[s as usize] == material).then_some(0);
                    let name = format!("{name}_{}", self.materials[material].name);
                    let mesh = self.combined(pieces, &slot, 1, name)?;
                    Some((mesh, vec![material]))
                })
                .collect(),
        }
    }

    /// The triangles of `pieces` whose slot `slot` maps, combined into one mesh with
    /// `slot_count` slots: LOD0 and each level, the charts repacked into one atlas. `None`
    /// when no triangle maps.
    fn combined(
        &self,
        pieces: &[Member],
        slot: &dyn Fn(&Member, u32) -> Option<u32>,
        slot_count: u32,
        name: String,
    ) -> Option<OutMesh> {
        // Pieces with no slot this mesh takes add nothing (decided by slot, so the same for
        // every level, which keeps the chart numbering the same on every level).
        let pieces: Vec<&Member> = pieces
            .iter()
            .filter(|p| (0..p.materials.len() as u32).any(|s| slot(p, s).is_some()))
            .collect();
        let levels = pieces
            .iter()
            .map(|p| self.meshes[p.mesh].lods.len())
            .max()
            .unwrap_or(0);
        // LOD0 first: the merged size decides when each level shows, and so which pieces are
        // too small to matter in it.
        let everything = vec![true; pieces.len()];
        let lod0 = self.combined_level(&pieces, slot, 0, &everything);
        if lod0.0.triangles.is_empty() {
            return None;
        }
        // Each piece's size, once: every level's coverage and drop test reads it.
        let sizes: Vec<f64> = pieces
            .iter()
            .map(|p| diagonal(&self.meshes[p.mesh].mesh))
            .collect();
        let merged = diagonal(&lod0.0);
        let screen_coverage = self.merged_coverage(&pieces, &sizes, merged, levels);
        let mut meshes: Vec<(Mesh, Vec<u32>)> = Vec::with_capacity(levels + 1);
        meshes.push(lod0);
        let mut dropped = Vec::with_capacity(levels);
        for k in 1..=levels {
            // A piece that spans less than a level's pixel error on screen all the while the
            // level shows is left out of it: leaving it out moves the picture by less than
            // the level's own chord does. (The coverage may exceed 1: a merged mesh larger
            // than the screen keeps LOD0 until it covers that much, as the file says.)
            let widest = screen_coverage[k - 1] * SCREEN_HEIGHT;
            let shown: Vec<bool> = sizes
                .iter()
                .map(|d| widest * d / merged >= PIXEL_ERROR)
                .collect();
            dropped.push(shown.iter().filter(|s| !**s).count() as u32);
            meshes.push(self.combined_level(&pieces, slot, k, &shown));
        }
        let atlas = pieces
            .iter()
            .map(|p| self.meshes[p.mesh].atlas)
            .reduce(|a, b| a.wider(&b))
            .unwrap_or_default();
        repack_levels(&mut meshes, atlas);
        let mut meshes = meshes.into_iter();
        let (lod0, triangle_slots) = meshes.next()?;
        Some(OutMesh {
            name,
            mesh: Arc::new(lod0),
            triangle_slots,
            slot_count,
            lods: meshes
                .zip(dropped)
                .map(|((mesh, triangle_slots), dropped)| OutLevel {
                    mesh: Arc::new(mesh),
                    triangle_slots,
                    dropped,
                })
                .collect(),
            screen_coverage,
            atlas,
        })
    }

    /// Level `k` of the merged mesh of `pieces` (their triangles whose slot `slot` maps),
    /// with the pieces `shown` says; a piece left out still takes its chart numbers, so
    /// every level numbers the charts as LOD0 does.
    fn combined_level(
        &self,
        pieces: &[&Member],
        slot: &dyn Fn(&Member, u32) -> Option<u32>,
        k: usize,
        shown: &[bool],
    ) -> (Mesh, Vec<u32>) {
        // Level k of a piece: its own, its coarsest when it has fewer, LOD0 when none.
        let level_of = |p: &Member| -> (&Mesh, &[u32]) {
            let out = &self.meshes[p.mesh];
            match k
                .checked_sub(1)
                .and_then(|k| out.lods.get(k).or(out.lods.last()))
            {
                Some(l) => (&l.mesh, &l.triangle_slots),
                None => (&out.mesh, &out.triangle_slots),
            }
        };
        let mut subsets: Vec<(Cow<Mesh>, DAffine3, u32)> = Vec::with_capacity(pieces.len());
        let mut slots = Vec::new();
        for (&p, &shown) in pieces.iter().zip(shown) {
            let (mesh, mesh_slots) = level_of(p);
            let mapped: Vec<Option<u32>> = mesh_slots
                .iter()
                .map(|&s| slot(p, s).filter(|_| shown))
                .collect();
            slots.extend(mapped.iter().flatten());
            let charts = chart_count(&self.meshes[p.mesh].mesh);
            // A piece taken whole (every slot, as `All` takes it) is not copied first.
            let taken = if mapped.iter().all(Option::is_some) {
                Cow::Borrowed(mesh)
            } else {
                Cow::Owned(mesh.subset(|t| mapped[t].is_some()))
            };
            subsets.push((taken, p.placement, charts));
        }
        let placed: Vec<Piece> = subsets
            .iter()
            .map(|(mesh, placement, charts)| Piece {
                mesh: mesh.as_ref(),
                placement: *placement,
                charts: *charts,
            })
            .collect();
        (combine(&placed), slots)
    }

    /// Screen coverage thresholds of a merged chain: a level shows while no piece's error
    /// exceeds what its own threshold allowed, measured against the merged mesh's size
    /// (see [`crate::lod`]: coverage ∝ diagonal / chord error). `sizes` are the pieces'
    /// diagonals, `merged` the merged LOD0's.
    fn merged_coverage(
        &self,
        pieces: &[&Member],
        sizes: &[f64],
        merged: f64,
        levels: usize,
    ) -> Vec<f64> {
        if levels == 0 {
            return Vec::new();
        }
        let mut coverage: Vec<f64> = (0..levels)
            .map(|k| {
                pieces
                    .iter()
                    .zip(sizes)
                    .filter_map(|(p, &d)| {
                        let out = &self.meshes[p.mesh];
                        let own = out.screen_coverage.len().checked_sub(2)?;
                        (d > 0.0).then(|| out.screen_coverage[k.min(own)] * merged / d)
                    })
                    .fold(1.0f64, f64::min)
            })
            .collect();
        coverage.push(0.0);
        coverage
    }

    /// Keeps the nodes `keep` says, parents renumbered (a kept node's parent is kept).
    fn keep_nodes(&mut self, keep: &[bool]) {
        let mut index = vec![usize::MAX; self.nodes.len()];
        let mut kept = Vec::new();
        for (i, node) in std::mem::take(&mut self.nodes).into_iter().enumerate() {
            if keep[i] {
                index[i] = kept.len();
                kept.push(OutNode {
                    parent: node.parent.map(|p| index[p]),
                    ..node
                });
            }
        }
        self.nodes = kept;
    }

    /// Drops meshes no node shows, renumbering the rest.
    fn drop_unused_meshes(&mut self) {
        let mut index = vec![usize::MAX; self.meshes.len()];
        let mut used = vec![false; self.meshes.len()];
        for (m, _) in self.nodes.iter().filter_map(|n| n.mesh.as_ref()) {
            used[*m] = true;
        }
        let mut kept = Vec::new();
        for (m, mesh) in std::mem::take(&mut self.meshes).into_iter().enumerate() {
            if used[m] {
                index[m] = kept.len();
                kept.push(mesh);
            }
        }
        self.meshes = kept;
        for node in &mut self.nodes {
            if let Some((m, _)) = &mut node.mesh {
                *m = index[*m];
            }
        }
    }
}

/// One node's mesh as a merge takes it in.
struct Member {
    mesh: usize,
    materials: Vec<usize>,
    /// Into the group's frame, model units.
    placement: DAffine3,
}

/// The bits that say two groups merge to the same meshes.
fn content_key(pieces: &[Member]) -> Vec<u64> {
    let mut key = Vec::new();
    for p in pieces {
        key.push(p.mesh as u64);
        key.extend(p.materials.iter().map(|&m| m as u64));
        key.push(u64::MAX);
        key.extend(p.placement.to_cols_array().iter().map(|x| x.to_bits()));
    }
    key
}

/// `t` (translation in output units) as a placement in model units.
fn affine(t: &Transform, scale: f64) -> DAffine3 {
    let mut a = placement_from_rows(&t.0);
    a.translation /= scale;
    a
}

fn diagonal(mesh: &Mesh) -> f64 {
    let (lo, hi) = mesh.bounds();
    (glam::Vec3::from(hi) - glam::Vec3::from(lo)).length() as f64
}

/// The slot of a split mesh's `slot`, LOD0 and levels; `None` when it has no triangle.
fn slot_piece(mesh: &OutMesh, slot: u32) -> Option<OutMesh> {
    let only = |slots: &[u32]| {
        let slots = slots.to_vec();
        move |t: usize| slots[t] == slot
    };
    let lod0 = mesh.mesh.subset(only(&mesh.triangle_slots));
    if lod0.triangles.is_empty() {
        return None;
    }
    let count = |slots: &[u32]| slots.iter().filter(|&&s| s == slot).count();
    Some(OutMesh {
        name: format!("{}_{slot}", mesh.name),
        triangle_slots: vec![0; lod0.triangles.len()],
        mesh: Arc::new(lod0),
        slot_count: 1,
        lods: mesh
            .lods
            .iter()
            .map(|l| OutLevel {
                mesh: Arc::new(l.mesh.subset(only(&l.triangle_slots))),
                triangle_slots: vec![0; count(&l.triangle_slots)],
                dropped: l.dropped,
            })
            .collect(),
        screen_coverage: mesh.screen_coverage.clone(),
        atlas: mesh.atlas,
    })
}

/// Repacks LOD0's charts (and lightmap charts) into one atlas and moves every level's UVs the
/// same way, so a texture made for LOD0 fits each level. Without room, UVs are dropped rather
/// than left overlapping.
fn repack_levels(meshes: &mut [(Mesh, Vec<u32>)], atlas: super::Atlas) {
    let lod0 = &meshes[0].0;
    let resolution = lod0.uv_resolution.max(64);
    let colour = lod0
        .uvs
        .as_deref()
        .and_then(|uv| repack(lod0, uv, resolution, atlas.padding));
    let lightmap = match (lod0.lightmap_uvs.as_deref(), atlas.lightmap) {
        (Some(uv), Some((r, p))) => repack(lod0, uv, r, p),
        _ => None,
    };
    for (mesh, _) in meshes.iter_mut() {
        let (uv, uv1) = (mesh.uvs.take(), mesh.lightmap_uvs.take());
        let Some((r, uv)) = colour.as_ref().zip(uv) else {
            mesh.triangle_charts = None;
            continue;
        };
        mesh.uvs = Some(r.apply(mesh, &uv));
        mesh.uv_resolution = r.resolution;
        mesh.lightmap_uvs = lightmap.as_ref().zip(uv1).map(|(r, uv)| r.apply(mesh, &uv));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::export::{Atlas, OutMaterial};

    /// A tetrahedron with a vertex per corner, one chart per face filling a quarter of UV.
    fn tetrahedron() -> Mesh {
        let tet = Mesh::unit_tetrahedron();
        let mut m = Mesh {
            points: tet.points.clone(),
            face_count: 4,
            uv_resolution: 256,
            ..Mesh::default()
        };
        let (mut uvs, mut charts) = (Vec::new(), Vec::new());
        for t in 0..4 {
            let base = m.vertex_points.len() as u32;
            m.vertex_points.extend(tet.triangle_points(t));
            m.normals.extend([[0.0, 0.0, 1.0]; 3]);
            let (x, y) = ((t % 2) as f32 * 0.5, (t / 2) as f32 * 0.5);
            uvs.extend([[x, y], [x + 0.4, y], [x, y + 0.4]]);
            m.triangles.push([base, base + 1, base + 2]);
            m.triangle_faces.push(t as u32);
            charts.push(t as u32);
        }
        m.uvs = Some(uvs);
        m.triangle_charts = Some(charts);
        m
    }

    fn translation(x: f64) -> Transform {
        let mut t = Transform::IDENTITY;
        t.0[3] = x;
        t
    }

    /// root ─ two identical groups at x = 0 and x = 10, each with a two-colour part (red
    /// faces 0–1, blue 2–3) at x = 0 and a red part at x = 3. Output units: 2 per model unit.
    fn scene() -> ExportScene {
        let two_colour = OutMesh {
            name: "bracket".into(),
            mesh: Arc::new(tetrahedron()),
            triangle_slots: vec![0, 0, 1, 1],
            slot_count: 2,
            lods: Vec::new(),
            screen_coverage: Vec::new(),
            atlas: Atlas::default(),
        };
        let red = OutMesh {
            name: "bolt".into(),
            triangle_slots: vec![0; 4],
            slot_count: 1,
            ..two_colour.clone()
        };
        let node = |name: &str, parent: Option<usize>, x: f64, mesh| OutNode {
            name: name.into(),
            parent,
            transform: translation(x),
            mesh,
            hidden: false,
            metadata: Vec::new(),
        };
        let mut nodes = vec![node("plant", None, 0.0, None)];
        for (g, x) in [(0, 0.0), (1, 20.0)] {
            let group = nodes.len();
            nodes.push(node(&format!("unit{g}"), Some(0), x, None));
            nodes.push(node("bracket", Some(group), 0.0, Some((0, vec![0, 1]))));
            nodes.push(node("bolt", Some(group), 6.0, Some((1, vec![0]))));
        }
        let material = |name: &str| OutMaterial {
            name: name.into(),
            linear: [1.0; 4],
        };
        ExportScene {
            name: "plant".into(),
            scale: 2.0,
            nodes,
            meshes: vec![two_colour, red],
            materials: vec![material("red"), material("blue")],
        }
    }

    /// Every drawn triangle: its world corners (output units) and its material, sorted.
    fn drawn(s: &ExportScene) -> Vec<([i64; 9], usize)> {
        let world = s.world_transforms();
        let mut out = Vec::new();
        for (i, n) in s.nodes.iter().enumerate() {
            let Some((m, materials)) = &n.mesh else {
                continue;
            };
            let mesh = &s.meshes[*m];
            for t in 0..mesh.mesh.triangle_count() {
                let mut key = [0i64; 9];
                for (c, p) in mesh.mesh.corner_positions(t).iter().enumerate() {
                    let p = world[i].apply((*p * s.scale).to_array());
                    for k in 0..3 {
                        key[c * 3 + k] = (p[k] * 1e4).round() as i64;
                    }
                }
                out.push((key, materials[mesh.triangle_slots[t] as usize]));
            }
        }
        out.sort();
        out
    }

    #[test]
    fn splitting_by_colour_keeps_every_triangle_and_shares_the_pieces() {
        let mut s = scene();
        let before = drawn(&s);
        let r = s.restructure(&StructureOptions {
            split_by_face_colour: true,
            ..Default::default()
        });
        assert_eq!(drawn(&s), before);
        // The bracket became a red and a blue mesh, shared by both occurrences; the bolt stays.
        assert_eq!(r.meshes, [2, 3]);
        assert_eq!(r.nodes, [7, 11]);
        assert_eq!(r.draw_calls, [6, 6]);
        assert!(s.meshes.iter().all(|m| m.slot_count == 1));
        let children: Vec<&str> = s.nodes.iter().skip(7).map(|n| n.name.as_str()).collect();
        assert_eq!(
            children,
            ["bracket_red", "bracket_blue", "bracket_red", "bracket_blue"]
        );
    }

    #[test]
    fn flattening_keeps_world_placements_under_one_root() {
        let mut s = scene();
        let before = drawn(&s);
        s.restructure(&StructureOptions {
            flatten: true,
            ..Default::default()
        });
        assert_eq!(drawn(&s), before);
        assert_eq!(s.nodes.len(), 5);
        assert!(s.nodes[1..]
            .iter()
            .all(|n| n.parent == Some(0) && n.mesh.is_some()));
    }

    #[test]
    fn merging_by_material_draws_each_material_once() {
        let mut s = scene();
        let before = drawn(&s);
        let r = s.restructure(&StructureOptions {
            merge: Merge::ByMaterial,
            ..Default::default()
        });
        assert_eq!(drawn(&s), before);
        assert_eq!(r.draw_calls, [6, 2]);
        assert_eq!(r.triangles, [16, 16]);
        let names: Vec<&str> = s.nodes.iter().map(|n| n.name.as_str()).collect();
        assert_eq!(names, ["plant", "plant_red", "plant_blue"]);
        // The red mesh: 2 bracket faces and 4 bolt faces from each unit, each its own chart,
        // laid out in one atlas without overlapping.
        let red = &s.meshes[s.nodes[1].mesh.as_ref().unwrap().0].mesh;
        let charts = red.triangle_charts.as_ref().unwrap();
        let distinct: std::collections::BTreeSet<_> = charts.iter().collect();
        assert_eq!(distinct.len(), 12);
        let uvs = red.uvs.as_ref().unwrap();
        let mut owner = vec![u32::MAX; 256 * 256];
        for (t, &c) in charts.iter().enumerate() {
            let uv = red.triangles[t].map(|v| uvs[v as usize]);
            cadmesh_geometry::uv::raster::touched_texels(uv, 256, |x, y| {
                let o = &mut owner[(y * 256 + x) as usize];
                assert!(*o == u32::MAX || *o == c, "charts {} and {c} overlap", *o);
                *o = c;
            });
        }
    }

    #[test]
    fn merging_per_group_shares_the_merged_meshes_of_equal_groups() {
        let mut s = scene();
        let before = drawn(&s);
        let r = s.restructure(&StructureOptions {
            merge: Merge::All,
            merge_depth: 1,
            ..Default::default()
        });
        assert_eq!(drawn(&s), before);
        // Two units, each one node with one two-slot mesh, the same mesh for both.
        assert_eq!(r.nodes, [7, 3]);
        assert_eq!(r.meshes, [2, 1]);
        assert_eq!(r.draw_calls, [6, 4]);
        assert_eq!(s.meshes[0].slot_count, 2);
    }

    #[test]
    fn a_merge_below_a_flattened_scene_is_refused() {
        let o = StructureOptions {
            merge: Merge::All,
            merge_depth: 2,
            flatten: true,
            ..Default::default()
        };
        assert!(o.validate().unwrap_err().contains("merge depth 2"));
    }
}
