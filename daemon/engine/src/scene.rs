//! The scene model: what a STEP assembly is once imported, independent of any file format.
//!
//! A [`Scene`] holds the expanded assembly tree ([`Node`]s, one per occurrence), the distinct
//! parts ([`Prototype`]s, shared by all their occurrences) and the [`Material`]s made from the
//! file's colours.
//!
//! **Frames**: every length is in model units (`unit_to_meter` metres each); transforms are
//! right-handed, Z-up as the CAD file has them. Exporters convert to each target's convention.
//! **Ids** are stable: the same file content read with the same options gives the same ids.

use crate::kernel::ShapeSummary;
use crate::tessellation::TessellationParams;

/// Content address of an imported file (hash of its bytes and the import options), 32 hex digits.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct SceneId(pub String);

impl std::fmt::Display for SceneId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

/// Stable id of a part within a scene, 16 hex digits.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct PartId(pub String);

impl std::fmt::Display for PartId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

/// Content address of a B-rep (hash of its serialized bytes): identical shapes share meshes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct BrepKey(pub [u8; 32]);

/// A rigid (possibly mirrored) placement: 3x4 row-major, rotation | translation, model units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transform(pub [f64; 12]);

impl Transform {
    /// The identity placement.
    pub const IDENTITY: Transform = Transform([
        1.0, 0.0, 0.0, 0.0, //
        0.0, 1.0, 0.0, 0.0, //
        0.0, 0.0, 1.0, 0.0,
    ]);

    /// `self ∘ other`: applies `other` first.
    pub fn then_after(&self, other: &Transform) -> Transform {
        let a = &self.0;
        let b = &other.0;
        let mut m = [0.0; 12];
        for r in 0..3 {
            for c in 0..4 {
                let mut v = 0.0;
                for k in 0..3 {
                    v += a[r * 4 + k] * b[k * 4 + c];
                }
                if c == 3 {
                    v += a[r * 4 + 3];
                }
                m[r * 4 + c] = v;
            }
        }
        Transform(m)
    }

    /// Applies the placement to a point.
    pub fn apply(&self, p: [f64; 3]) -> [f64; 3] {
        let m = &self.0;
        [
            m[0] * p[0] + m[1] * p[1] + m[2] * p[2] + m[3],
            m[4] * p[0] + m[5] * p[1] + m[6] * p[2] + m[7],
            m[8] * p[0] + m[9] * p[1] + m[10] * p[2] + m[11],
        ]
    }

    /// Determinant of the linear part: negative for a mirror.
    pub fn determinant(&self) -> f64 {
        let m = &self.0;
        m[0] * (m[5] * m[10] - m[6] * m[9]) - m[1] * (m[4] * m[10] - m[6] * m[8])
            + m[2] * (m[4] * m[9] - m[5] * m[8])
    }

    /// True when equal to the identity within 1e-12.
    pub fn is_identity(&self) -> bool {
        self.0
            .iter()
            .zip(Transform::IDENTITY.0.iter())
            .all(|(a, b)| (a - b).abs() < 1e-12)
    }
}

/// One occurrence in the expanded assembly tree.
#[derive(Debug, Clone, PartialEq)]
pub struct Node {
    /// The product's name (decoded), possibly empty.
    pub name: String,
    /// The occurrence's own name (STEP NAUO), possibly empty.
    pub instance_name: String,
    /// Parent node index; parents come before their children.
    pub parent: Option<u32>,
    /// Placement relative to the parent.
    pub transform: Transform,
    /// The placed part, `None` for an assembly.
    pub prototype: Option<u32>,
    /// Colour given to this occurrence or assembly; applies to faces of parts below it that have
    /// no colour of their own.
    pub material: Option<u32>,
    /// An assembly's metadata, as [`Prototype::metadata`] (an occurrence of a part has its
    /// prototype's; this stays empty).
    pub metadata: Vec<(String, String)>,
}

impl Node {
    /// What the file says of the product this node shows: its part's metadata for an
    /// occurrence, its own for an assembly.
    pub fn metadata<'a>(&'a self, scene: &'a Scene) -> &'a [(String, String)] {
        match self.prototype {
            Some(p) => scene
                .prototypes
                .get(p as usize)
                .map_or(&[][..], |p| &p.metadata),
            None => &self.metadata,
        }
    }
}

impl Node {
    /// The name to show: the product name, else the occurrence name, else a placeholder.
    pub fn display_name(&self) -> &str {
        if !self.name.is_empty() {
            &self.name
        } else if !self.instance_name.is_empty() {
            &self.instance_name
        } else if self.prototype.is_some() {
            "part"
        } else {
            "assembly"
        }
    }
}

/// One distinct part: its exact shape lives in the store under `brep`.
#[derive(Debug, Clone, PartialEq)]
pub struct Prototype {
    /// Stable id within the scene.
    pub id: PartId,
    /// Product name (decoded), possibly empty.
    pub name: String,
    /// Where the B-rep is stored.
    pub brep: BrepKey,
    /// Counts, mass properties and bounds.
    pub shape: ShapeSummary,
    /// Colour of the whole part.
    pub material: Option<u32>,
    /// Per B-rep face, its own colour (kernel face order).
    pub face_materials: Vec<Option<u32>>,
    /// The tessellation parameters last chosen for this part; export uses them.
    pub params: TessellationParams,
    /// How its UVs are made (on by default), with the user's chart edits.
    pub uv: crate::uv::UvSettings,
    /// What the file says of the part beyond its shape: product id, name and description,
    /// user-defined attributes, material name, layers, validation properties; keys unique, in
    /// the order found.
    pub metadata: Vec<(String, String)>,
}

/// A colour from the file, as a material.
#[derive(Debug, Clone, PartialEq)]
pub struct Material {
    /// A readable name, e.g. "Color_8C8C96".
    pub name: String,
    /// The colour as the file states it: sRGB, alpha 1 = opaque.
    pub srgba: [f32; 4],
}

impl Material {
    /// The colour in linear RGB (what glTF's baseColorFactor and FBX's DiffuseColor hold).
    pub fn linear_rgba(&self) -> [f32; 4] {
        let [r, g, b, a] = self.srgba;
        [srgb_to_linear(r), srgb_to_linear(g), srgb_to_linear(b), a]
    }
}

/// The sRGB transfer function's inverse (IEC 61966-2-1).
pub fn srgb_to_linear(c: f32) -> f32 {
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// An imported STEP file.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// Content address.
    pub id: SceneId,
    /// The file name it came from (for display only: the same content under another name is the
    /// same scene).
    pub source_name: String,
    /// Metres per model unit.
    pub unit_to_meter: f64,
    /// The length unit the file declares.
    pub file_unit: String,
    /// The code page used for names that were not UTF-8.
    pub codepage: String,
    /// Expanded tree, depth-first, parents first.
    pub nodes: Vec<Node>,
    /// Distinct parts.
    pub prototypes: Vec<Prototype>,
    /// Materials from the file's colours.
    pub materials: Vec<Material>,
    /// Messages from the import worth showing.
    pub warnings: Vec<String>,
    /// The source file's size, bytes (0 when not known).
    pub source_bytes: u64,
    /// When it was imported, seconds since the Unix epoch (0 when not known).
    pub imported_at: u64,
    /// Which reader translated it and why ([`crate::split::Route::describe`]): "split into
    /// 71 parts, read 2 at once", or "whole file: <why it was not split>"; empty when not
    /// recorded (scenes stored before it was).
    pub reader: String,
}

/// Each node's placement in its root's frame, from each node's parent and placement relative
/// to it, parents first (a parent that is not before its child counts as none).
pub fn world_placements<'a>(
    nodes: impl IntoIterator<Item = (Option<usize>, &'a Transform)>,
) -> Vec<Transform> {
    let mut world: Vec<Transform> = Vec::new();
    for (parent, transform) in nodes {
        let parent = parent
            .and_then(|p| world.get(p))
            .copied()
            .unwrap_or(Transform::IDENTITY);
        world.push(parent.then_after(transform));
    }
    world
}

impl Scene {
    /// Indices of the root nodes.
    pub fn roots(&self) -> impl Iterator<Item = u32> + '_ {
        self.nodes
            .iter()
            .enumerate()
            .filter(|(_, n)| n.parent.is_none())
            .map(|(i, _)| i as u32)
    }

    /// Each node's placement in the scene's frame.
    pub fn world_transforms(&self) -> Vec<Transform> {
        world_placements(
            self.nodes
                .iter()
                .map(|n| (n.parent.map(|p| p as usize), &n.transform)),
        )
    }

    /// Children of every node, in order.
    pub fn children(&self) -> Vec<Vec<u32>> {
        let mut children = vec![Vec::new(); self.nodes.len()];
        for (i, n) in self.nodes.iter().enumerate() {
            if let Some(p) = n.parent {
                children[p as usize].push(i as u32);
            }
        }
        children
    }

    /// Number of occurrences of each prototype (leaf nodes that place it).
    pub fn instance_counts(&self) -> Vec<u32> {
        let mut counts = vec![0; self.prototypes.len()];
        for n in &self.nodes {
            if let Some(p) = n.prototype {
                counts[p as usize] += 1;
            }
        }
        counts
    }

    /// The material that occurrence `node` hands down to faces without a colour: its own, or the
    /// nearest ancestor's.
    pub fn inherited_material(&self, node: u32) -> Option<u32> {
        let mut at = Some(node);
        while let Some(i) = at {
            let n = &self.nodes[i as usize];
            if n.material.is_some() {
                return n.material;
            }
            at = n.parent;
        }
        None
    }

    /// The part with id `id`.
    pub fn prototype_by_id(&self, id: &str) -> Option<(usize, &Prototype)> {
        self.prototypes
            .iter()
            .enumerate()
            .find(|(_, p)| p.id.0 == id)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn transforms_compose_child_first() {
        let shift = Transform([1.0, 0.0, 0.0, 10.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0]);
        // 90° about Z.
        let turn = Transform([0.0, -1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0]);
        let p = turn.then_after(&shift).apply([1.0, 0.0, 0.0]);
        assert!((p[0] - 0.0).abs() < 1e-12 && (p[1] - 11.0).abs() < 1e-12);
        assert_eq!(turn.determinant(), 1.0);
        assert!(Transform::IDENTITY.is_identity());
    }

    #[test]
    fn srgb_conversion_matches_the_standard() {
        assert_eq!(srgb_to_linear(0.0), 0.0);
        assert!((srgb_to_linear(1.0) - 1.0).abs() < 1e-6);
        assert!((srgb_to_linear(0.5) - 0.214_041).abs() < 1e-5);
    }
}
