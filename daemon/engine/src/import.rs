//! From a kernel's [`ImportedDocument`] to a [`Scene`]: stable ids, decoded names, materials.

use crate::kernel::ImportedDocument;
use crate::names::{Codepage, NameDecoder};
use crate::scene::{BrepKey, Material, Node, PartId, Prototype, Scene, SceneId, Transform};
use crate::tessellation::TessellationParams;
use std::collections::HashMap;

/// Options that change what an import produces (and so are part of the scene's id).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ImportOptions {
    /// Code page for names that are not UTF-8; `None` detects it.
    pub codepage: Option<Codepage>,
    /// A multi-file assembly whose referenced files are not all there imports the rest (the
    /// missing parts as empty nodes, with a warning) instead of failing. Not part of the
    /// scene's id: without it such a file makes no scene at all.
    pub allow_missing_references: bool,
}

/// How long reading `bytes` of STEP may take under an import budget of `cap`: 1/20 of it,
/// plus 1/300 of it per MB (with the default 600 s: 30 s + 2 s per MB, so a 200 KB file is given
/// 30 s and a 35 MB plant, read here in 3.4 s, 100 s), never more than `cap`. A read that hangs
/// on a damaged file is then found in seconds, not at the whole budget, and raising the budget
/// raises every file's share.
pub fn read_budget(bytes: usize, cap: std::time::Duration) -> std::time::Duration {
    let megabytes = bytes as f64 / 1e6;
    cap.mul_f64((1.0 / 20.0 + megabytes / 300.0).min(1.0))
}

/// Bumped whenever the scene an import builds changes for the same file, so that old cache
/// entries are not taken for new ones.
const IMPORT_REVISION: &str = "cadmesh-import-2";

impl ImportOptions {
    /// The scene id of a file with content hash `hash` imported with these options.
    pub fn scene_id(&self, hash: &[u8; 32]) -> SceneId {
        let mut h = blake3::Hasher::new();
        h.update(IMPORT_REVISION.as_bytes());
        h.update(hash);
        h.update(self.codepage.map_or("auto", |c| c.name()).as_bytes());
        SceneId(h.finalize().to_hex()[..32].to_owned())
    }
}

/// Decoded metadata with unique keys, trimmed, empty values left out: a key the file gives
/// twice keeps both values, joined by "; " (unless they are the same).
fn merged_metadata(decoder: &NameDecoder, raw: &[(Vec<u16>, Vec<u16>)]) -> Vec<(String, String)> {
    let mut out: Vec<(String, String)> = Vec::new();
    for (key, value) in raw {
        let (key, value) = (decoder.decode(key), decoder.decode(value));
        let (key, value) = (key.trim().to_owned(), value.trim().to_owned());
        if key.is_empty() || value.is_empty() {
            continue;
        }
        match out.iter_mut().find(|(k, _)| *k == key) {
            Some((_, old)) if old.split("; ").any(|v| v == value) => {}
            Some((_, old)) => {
                old.push_str("; ");
                old.push_str(&value);
            }
            None => out.push((key, value)),
        }
    }
    out
}

/// The file has nothing to mesh.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{file} contains no geometry: {detail}")]
pub struct NoGeometry {
    /// The file.
    pub file: String,
    /// What was found instead.
    pub detail: String,
}

/// A B-rep to store, keyed by its content.
pub type BrepRecord = (BrepKey, Vec<u8>);

/// Builds the scene of a document, and the B-reps to store with it.
pub fn build_scene(
    id: SceneId,
    source_name: &str,
    doc: ImportedDocument,
    options: &ImportOptions,
    params: TessellationParams,
) -> Result<(Scene, Vec<BrepRecord>), NoGeometry> {
    build_scene_with(id, source_name, doc, options, params, &HashMap::new())
}

/// The id a part of scene `scene` has whose prototype has `entry` in its document: the same
/// however the file is read, and whichever of its parts are read yet.
pub fn part_id(scene: &SceneId, entry: &str) -> PartId {
    let mut h = blake3::Hasher::new();
    h.update(scene.0.as_bytes());
    h.update(entry.as_bytes());
    PartId(h.finalize().to_hex()[..16].to_owned())
}

/// [`build_scene`], with the B-rep keys of prototypes whose B-reps are stored already, by
/// entry (their bytes may be left empty in `doc`; they are not returned to store).
pub fn build_scene_with(
    id: SceneId,
    source_name: &str,
    doc: ImportedDocument,
    options: &ImportOptions,
    params: TessellationParams,
    stored: &HashMap<String, BrepKey>,
) -> Result<(Scene, Vec<BrepRecord>), NoGeometry> {
    let faces: u32 = doc.prototypes.iter().map(|p| p.shape.faces()).sum();
    if doc.prototypes.is_empty() || faces == 0 {
        let detail = if doc.nodes.is_empty() {
            "the STEP reader found no shape to translate (no product with a shape representation)"
                .to_owned()
        } else {
            format!(
                "{} node(s) and {} part(s), but no faces",
                doc.nodes.len(),
                doc.prototypes.len()
            )
        };
        return Err(NoGeometry {
            file: source_name.to_owned(),
            detail,
        });
    }

    let all_names = doc
        .nodes
        .iter()
        .flat_map(|n| [n.name.as_slice(), n.instance_name.as_slice()])
        .chain(doc.prototypes.iter().map(|p| p.name.as_slice()));
    let decoder = NameDecoder::for_names(all_names, options.codepage);

    let materials = doc
        .colors
        .iter()
        .map(|c| {
            let [r, g, b, a] = c.0;
            let hex = |v: f32| (v.clamp(0.0, 1.0) * 255.0).round() as u8;
            let mut name = format!("Color_{:02X}{:02X}{:02X}", hex(r), hex(g), hex(b));
            if a < 1.0 {
                name.push_str(&format!("_A{:02X}", hex(a)));
            }
            Material { name, srgba: c.0 }
        })
        .collect();

    let mut warnings = doc.warnings;
    let mut breps = Vec::with_capacity(doc.prototypes.len());
    let mut prototypes = Vec::with_capacity(doc.prototypes.len());
    for p in doc.prototypes {
        let name = decoder.decode(&p.name);
        if p.shape.faces() == 0 {
            warnings.push(format!(
                "part '{name}' ({}) has no faces and is skipped",
                p.entry
            ));
        }
        let part_id = part_id(&id, &p.entry);
        let key = match stored.get(&p.entry) {
            Some(key) => *key,
            None => {
                let key = BrepKey(*blake3::hash(&p.brep).as_bytes());
                breps.push((key, p.brep));
                key
            }
        };
        prototypes.push(Prototype {
            id: part_id,
            name,
            brep: key,
            shape: p.shape,
            material: p.color.map(|c| c as u32),
            face_materials: p.face_colors.iter().map(|c| c.map(|c| c as u32)).collect(),
            params,
            uv: Default::default(),
            metadata: merged_metadata(&decoder, &p.metadata),
        });
    }

    let nodes = doc
        .nodes
        .iter()
        .map(|n| Node {
            name: decoder.decode(&n.name),
            instance_name: decoder.decode(&n.instance_name),
            parent: n.parent.map(|p| p as u32),
            transform: Transform(n.transform),
            prototype: n.prototype.map(|p| p as u32),
            material: n.color.map(|c| c as u32),
            metadata: merged_metadata(&decoder, &n.metadata),
        })
        .collect();

    let scene = Scene {
        id,
        source_name: source_name.to_owned(),
        unit_to_meter: doc.unit_to_meter,
        file_unit: doc.file_unit,
        codepage: decoder.describe().to_owned(),
        nodes,
        prototypes,
        materials,
        warnings,
        source_bytes: 0,
        imported_at: 0,
        reader: String::new(),
    };
    Ok((scene, breps))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernel::{ImportedNode, ImportedPrototype, ShapeSummary, Srgba};
    use std::time::Duration;

    #[test]
    fn a_read_gets_a_share_of_the_budget_by_its_size() {
        let cap = Duration::from_secs(600);
        let secs = |bytes| read_budget(bytes, cap).as_secs_f64().round();
        assert_eq!(secs(200_000), 30.0);
        assert_eq!(secs(35_000_000), 100.0);
        assert_eq!(secs(1_000_000_000), 600.0, "never more than the budget");
        let raised = read_budget(1_000_000, Duration::from_secs(6000));
        assert_eq!(raised.as_secs_f64().round(), 320.0);
    }

    fn utf16(s: &str) -> Vec<u16> {
        s.encode_utf16().collect()
    }

    fn doc() -> ImportedDocument {
        let shape = ShapeSummary {
            surface_types: [6, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0],
            ..Default::default()
        };
        let cp1251: Vec<u16> = encoding_rs::WINDOWS_1251
            .encode("Винт")
            .0
            .iter()
            .map(|&b| b as u16)
            .collect();
        ImportedDocument {
            nodes: vec![
                ImportedNode {
                    parent: None,
                    name: "Asm".encode_utf16().collect(),
                    instance_name: vec![],
                    transform: Transform::IDENTITY.0,
                    prototype: None,
                    color: None,
                    entry: "0:1:1:1".into(),
                    metadata: vec![(utf16("product id"), utf16("ASM"))],
                },
                ImportedNode {
                    parent: Some(0),
                    name: cp1251.clone(),
                    instance_name: "NAUO1".encode_utf16().collect(),
                    transform: Transform::IDENTITY.0,
                    prototype: Some(0),
                    color: Some(0),
                    entry: "0:1:1:2".into(),
                    metadata: Vec::new(),
                },
            ],
            prototypes: vec![ImportedPrototype {
                name: cp1251,
                entry: "0:1:1:2".into(),
                brep: vec![1, 2, 3],
                color: None,
                face_colors: vec![None; 6],
                shape,
                metadata: [
                    ("product id", "P-1"),
                    ("material", " Steel "),
                    ("material", "Alu"),
                    ("material", "Steel"),
                    ("note", ""),
                ]
                .iter()
                .map(|(k, v)| (utf16(k), utf16(v)))
                .collect(),
            }],
            colors: vec![Srgba([1.0, 0.5, 0.0, 1.0])],
            unit_to_meter: 0.001,
            file_unit: "MM".into(),
            warnings: vec![],
            missing_references: vec![],
            phases: vec![],
        }
    }

    #[test]
    fn ids_are_stable_and_names_decoded() {
        let opts = ImportOptions::default();
        let id = opts.scene_id(&[7; 32]);
        assert_eq!(id, opts.scene_id(&[7; 32]));
        let (a, breps) =
            build_scene(id.clone(), "f.step", doc(), &opts, Default::default()).unwrap();
        let (b, _) = build_scene(id, "f.step", doc(), &opts, Default::default()).unwrap();
        assert_eq!(a.prototypes[0].id, b.prototypes[0].id);
        assert_eq!(a.nodes[1].name, "Винт");
        assert_eq!(a.codepage, "windows-1251");
        assert_eq!(a.materials[0].name, "Color_FF8000");
        assert_eq!(breps.len(), 1);
        // Metadata: trimmed, empty values out, a repeated key's values joined once each; an
        // assembly's on its node, an occurrence's with its part.
        let pairs = |m: &[(String, String)]| -> Vec<(String, String)> { m.to_vec() };
        assert_eq!(
            pairs(&a.prototypes[0].metadata),
            [
                ("product id".to_owned(), "P-1".to_owned()),
                ("material".to_owned(), "Steel; Alu".to_owned())
            ]
        );
        assert_eq!(a.nodes[0].metadata(&a)[0].1, "ASM");
        assert_eq!(a.nodes[1].metadata(&a), &a.prototypes[0].metadata[..]);
    }

    #[test]
    fn codepage_option_changes_the_scene_id() {
        let auto = ImportOptions::default().scene_id(&[1; 32]);
        let forced = ImportOptions {
            codepage: Codepage::from_label("cp1252"),
            ..ImportOptions::default()
        }
        .scene_id(&[1; 32]);
        assert_ne!(auto, forced);
    }

    #[test]
    fn a_document_without_faces_is_no_geometry() {
        let mut d = doc();
        d.prototypes[0].shape.surface_types = [0; 11];
        let err = build_scene(
            ImportOptions::default().scene_id(&[0; 32]),
            "empty.step",
            d,
            &ImportOptions::default(),
            Default::default(),
        )
        .unwrap_err();
        assert!(err
            .to_string()
            .starts_with("empty.step contains no geometry"));
    }
}
