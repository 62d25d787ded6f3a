//! Writers from a scene and its meshes to game-engine formats.
//!
//! Both writers share the conventions here:
//! - **Axes**: CAD is Z-up; both outputs are Y-up, right-handed (glTF's frame, and the FBX
//!   frame every importer is tested on). The conversion is one rotation, `(x, y, z) → (x, z, -y)`,
//!   folded into the root nodes' transforms; meshes stay in their part frames.
//! - **Units**: glTF in metres, FBX in centimetres with `UnitScaleFactor` 1 (Unreal's unit;
//!   Unity and Blender scale by it), so every tool imports at true size.
//! - **Sharing**: one mesh per prototype, referenced by each of its occurrences.
//! - **Materials**: a face's colour, else its part's, else the nearest coloured ancestor
//!   occurrence's, else [`DEFAULT_MATERIAL`]. Colours are written linear.
//!
//! [`ExportScene`] resolves all of that once; the writers only serialize it.

pub mod fbx;
pub mod gltf;
pub mod structure;

use crate::engine::Lods;
use crate::scene::{Material, Scene, Transform};
use cadmesh_geometry::mesh::Mesh;
use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;

/// An output format.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// FBX 7.4 binary.
    Fbx,
    /// glTF 2.0 binary (.glb).
    Glb,
}

impl Format {
    /// The file name extension it is written with.
    pub fn extension(self) -> &'static str {
        match self {
            Format::Fbx => "fbx",
            Format::Glb => "glb",
        }
    }

    /// The format a file name asks for by its extension.
    pub fn from_path(path: &Path) -> Option<Format> {
        let ext = path.extension()?.to_str()?.to_ascii_lowercase();
        match ext.as_str() {
            "fbx" => Some(Format::Fbx),
            "glb" => Some(Format::Glb),
            _ => None,
        }
    }
}

/// An export failure.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// Writing failed.
    #[error("writing the output failed: {0}")]
    Io(#[from] std::io::Error),
    /// The FBX writer refused a node (a bug of ours: the message is fbxcel's).
    #[error("FBX writer: {0}")]
    Fbx(String),
    /// The scene is too large for the format (glTF buffers are limited to 4 GiB).
    #[error("{0}")]
    TooLarge(String),
}

/// Light grey for faces that no colour reaches.
pub const DEFAULT_MATERIAL: [f32; 4] = [0.8, 0.8, 0.8, 1.0];

/// Z-up to Y-up: `(x, y, z) → (x, z, -y)`.
pub const Z_UP_TO_Y_UP: Transform = Transform([
    1.0, 0.0, 0.0, 0.0, //
    0.0, 0.0, 1.0, 0.0, //
    0.0, -1.0, 0.0, 0.0,
]);

/// A material of the output file.
#[derive(Debug, Clone, PartialEq)]
pub struct OutMaterial {
    /// Name.
    pub name: String,
    /// Linear RGBA.
    pub linear: [f32; 4],
}

/// One prototype's mesh as the writers see it: triangles grouped by material slot.
#[derive(Debug, Clone)]
pub struct OutMesh {
    /// The part's name.
    pub name: String,
    /// The mesh, in model units.
    pub mesh: Arc<Mesh>,
    /// Per triangle, its slot.
    pub triangle_slots: Vec<u32>,
    /// Number of slots (the same for every level).
    pub slot_count: u32,
    /// Levels of detail after this mesh (LOD1, LOD2, …); empty without a chain.
    pub lods: Vec<OutLevel>,
    /// With levels: per level, LOD0 first, the smallest share of the screen's height the part
    /// covers while that level shows (the last is 0). See [`crate::lod`].
    pub screen_coverage: Vec<f64>,
    /// How its UVs were packed, for packing them again when parts merge.
    pub atlas: Atlas,
}

/// How a mesh's UVs were packed (the resolution is the mesh's own `uv_resolution`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Atlas {
    /// Empty texels around each chart.
    pub padding: u32,
    /// The lightmap set's atlas size and padding, when it has one.
    pub lightmap: Option<(u32, u32)>,
}

impl Atlas {
    /// An atlas that satisfies both: the larger padding, the larger lightmap (only when both
    /// have one: a merged mesh has a set only when every part had it).
    pub fn wider(&self, other: &Atlas) -> Atlas {
        Atlas {
            padding: self.padding.max(other.padding),
            lightmap: self
                .lightmap
                .zip(other.lightmap)
                .map(|((r, p), (r2, p2))| (r.max(r2), p.max(p2))),
        }
    }
}

/// One level of detail of an [`OutMesh`]: its mesh and its triangles' slots.
#[derive(Debug, Clone)]
pub struct OutLevel {
    /// The level's mesh, in model units.
    pub mesh: Arc<Mesh>,
    /// Per triangle, its slot (slots as LOD0's).
    pub triangle_slots: Vec<u32>,
    /// Parts of a merged mesh left out of this level as too small to see while it shows.
    pub dropped: u32,
}

/// One node of the output tree.
#[derive(Debug, Clone)]
pub struct OutNode {
    /// Name.
    pub name: String,
    /// Parent index.
    pub parent: Option<usize>,
    /// Placement relative to the parent, in output units and (for roots) output axes.
    pub transform: Transform,
    /// The mesh it shows, with the material of each slot.
    pub mesh: Option<(usize, Vec<usize>)>,
    /// Hidden-geometry removal found it hidden and was asked only to tag it: written as
    /// `cadmesh_hidden` (glTF node extras, an FBX user property).
    pub hidden: bool,
    /// What the file says of the product it shows (`Node::metadata`): glTF node extras and FBX
    /// user properties, one string each.
    pub metadata: Vec<(String, String)>,
}

/// A scene resolved for writing: units, axes, sharing and materials decided.
#[derive(Debug, Clone)]
pub struct ExportScene {
    /// Scene name (the source file's).
    pub name: String,
    /// Output length units per model unit.
    pub scale: f64,
    /// Nodes, parents first.
    pub nodes: Vec<OutNode>,
    /// Meshes, at most one per prototype.
    pub meshes: Vec<OutMesh>,
    /// Materials used.
    pub materials: Vec<OutMaterial>,
}

impl ExportScene {
    /// Resolves `scene` with `meshes[i]` the mesh of prototype `i` (None or empty: not shown),
    /// and with `lods` its levels of detail after that, for output units of `meters_per_unit`
    /// metres.
    pub fn new(
        scene: &Scene,
        meshes: &[Option<Arc<Mesh>>],
        lods: Option<&Lods>,
        meters_per_unit: f64,
    ) -> ExportScene {
        let scale = scene.unit_to_meter / meters_per_unit;
        let mut materials = Materials::new(&scene.materials);

        // Slots per prototype: the distinct face materials in order of first use.
        let mut out_meshes = Vec::new();
        let mut mesh_of_proto: Vec<Option<(usize, Vec<Option<u32>>)>> =
            vec![None; scene.prototypes.len()];
        for (i, proto) in scene.prototypes.iter().enumerate() {
            let Some(mesh) = meshes.get(i).and_then(|m| m.clone()) else {
                continue;
            };
            if mesh.triangles.is_empty() {
                continue;
            }
            let mut slot_materials: Vec<Option<u32>> = Vec::new();
            let mut slot_of: HashMap<Option<u32>, u32> = HashMap::new();
            // Slots by the faces' materials, shared by every level (the faces are the same).
            let mut slots = |mesh: &Mesh| -> Vec<u32> {
                mesh.triangle_faces
                    .iter()
                    .map(|&f| {
                        let m = proto
                            .face_materials
                            .get(f as usize)
                            .copied()
                            .flatten()
                            .or(proto.material);
                        *slot_of.entry(m).or_insert_with(|| {
                            slot_materials.push(m);
                            slot_materials.len() as u32 - 1
                        })
                    })
                    .collect()
            };
            let triangle_slots = slots(&mesh);
            let levels: Vec<OutLevel> = lods
                .into_iter()
                .flat_map(|l| &l.levels)
                .filter_map(|level| level.get(i).cloned().flatten())
                .map(|mesh| OutLevel {
                    triangle_slots: slots(&mesh),
                    mesh,
                    dropped: 0,
                })
                .collect();
            let screen_coverage = match lods {
                Some(l) if !levels.is_empty() => l.screen_coverage(i),
                _ => Vec::new(),
            };
            mesh_of_proto[i] = Some((out_meshes.len(), slot_materials.clone()));
            out_meshes.push(OutMesh {
                name: if proto.name.is_empty() {
                    format!("part_{}", proto.id)
                } else {
                    proto.name.clone()
                },
                mesh,
                triangle_slots,
                slot_count: slot_materials.len() as u32,
                lods: levels,
                screen_coverage,
                atlas: Atlas {
                    padding: proto.uv.options.padding,
                    lightmap: proto.uv.options.lightmap,
                },
            });
        }

        let scaled = |t: &Transform| {
            let mut m = t.0;
            for r in 0..3 {
                m[r * 4 + 3] *= scale;
            }
            Transform(m)
        };
        let nodes = scene
            .nodes
            .iter()
            .enumerate()
            .map(|(i, n)| {
                let mut transform = scaled(&n.transform);
                if n.parent.is_none() {
                    transform = Z_UP_TO_Y_UP.then_after(&transform);
                }
                let mesh = n
                    .prototype
                    .and_then(|p| mesh_of_proto[p as usize].as_ref())
                    .map(|(m, slots)| {
                        let inherited = scene.inherited_material(i as u32);
                        let resolved = slots
                            .iter()
                            .map(|s| materials.index(s.or(inherited)))
                            .collect();
                        (*m, resolved)
                    });
                OutNode {
                    name: n.display_name().to_owned(),
                    parent: n.parent.map(|p| p as usize),
                    transform,
                    mesh,
                    hidden: false,
                    metadata: n.metadata(scene).to_vec(),
                }
            })
            .collect();

        ExportScene {
            name: scene.source_name.clone(),
            scale,
            nodes,
            meshes: out_meshes,
            materials: materials.used,
        }
    }
}

impl ExportScene {
    /// Marks the nodes `hidden[i]` says are hidden (node indices are the scene's).
    pub fn tag_hidden(&mut self, hidden: &[bool]) {
        for (node, &h) in self.nodes.iter_mut().zip(hidden) {
            node.hidden = h;
        }
    }
}

/// Output materials, created on first use so that unused colours are not written.
struct Materials<'a> {
    scene: &'a [Material],
    index_of: HashMap<Option<u32>, usize>,
    used: Vec<OutMaterial>,
}

impl<'a> Materials<'a> {
    fn new(scene: &'a [Material]) -> Materials<'a> {
        Materials {
            scene,
            index_of: HashMap::new(),
            used: Vec::new(),
        }
    }

    fn index(&mut self, m: Option<u32>) -> usize {
        if let Some(&i) = self.index_of.get(&m) {
            return i;
        }
        let out = match m.and_then(|m| self.scene.get(m as usize)) {
            Some(mat) => OutMaterial {
                name: mat.name.clone(),
                linear: mat.linear_rgba(),
            },
            None => {
                let [r, g, b, a] = DEFAULT_MATERIAL;
                let linear = crate::scene::srgb_to_linear;
                OutMaterial {
                    name: "Default".to_owned(),
                    linear: [linear(r), linear(g), linear(b), a],
                }
            }
        };
        self.used.push(out);
        self.index_of.insert(m, self.used.len() - 1);
        self.used.len() - 1
    }
}
