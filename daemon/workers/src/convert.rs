//! Engine kernel types to and from the wire messages. Decoding checks lengths, so a corrupt
//! frame is an error, never a panic.

use crate::protocol as p;
use cadmesh_engine::kernel::{
    FaceCheck, ImportedDocument, ImportedNode, ImportedPrototype, KernelError, RawEdgeNodes,
    RawFace, RawPartMesh, ShapeSummary, Srgba,
};

fn opt(i: Option<usize>) -> u32 {
    i.map_or(0, |i| i as u32 + 1)
}

fn unopt(i: u32) -> Option<usize> {
    i.checked_sub(1).map(|i| i as usize)
}

fn units(v: &[u16]) -> Vec<u32> {
    v.iter().map(|&u| u as u32).collect()
}

fn ununits(v: &[u32]) -> Vec<u16> {
    v.iter().map(|&u| u as u16).collect()
}

fn bad(what: &str) -> KernelError {
    KernelError::Failed(format!("worker sent a malformed {what}"))
}

pub(crate) fn document_to_wire(d: &ImportedDocument) -> p::Document {
    p::Document {
        nodes: d
            .nodes
            .iter()
            .map(|n| p::Node {
                parent: opt(n.parent),
                name: units(&n.name),
                instance_name: units(&n.instance_name),
                transform: n.transform.to_vec(),
                prototype: opt(n.prototype),
                color: opt(n.color),
                entry: n.entry.clone(),
                metadata: wire_metadata(&n.metadata),
            })
            .collect(),
        prototypes: d
            .prototypes
            .iter()
            .map(|q| {
                let s = &q.shape;
                let mut measures = vec![s.area, s.curved_area, s.volume];
                measures.extend(s.moments);
                measures.extend(s.bbox);
                p::Prototype {
                    name: units(&q.name),
                    entry: q.entry.clone(),
                    brep: q.brep.clone(),
                    color: opt(q.color),
                    face_colors: q.face_colors.iter().map(|&c| opt(c)).collect(),
                    surface_types: s.surface_types.to_vec(),
                    solids: s.solids,
                    shells: s.shells,
                    edges: s.edges,
                    measures,
                    metadata: wire_metadata(&q.metadata),
                }
            })
            .collect(),
        colors: d.colors.iter().flat_map(|c| c.0).collect(),
        unit_to_meter: d.unit_to_meter,
        file_unit: d.file_unit.clone(),
        warnings: d.warnings.clone(),
        missing_references: d.missing_references.clone(),
        phase_names: d.phases.iter().map(|(n, _)| n.clone()).collect(),
        phase_seconds: d.phases.iter().map(|(_, s)| *s).collect(),
    }
}

fn wire_metadata(metadata: &[(Vec<u16>, Vec<u16>)]) -> Vec<p::MetadataEntry> {
    metadata
        .iter()
        .map(|(k, v)| p::MetadataEntry {
            key: units(k),
            value: units(v),
        })
        .collect()
}

fn unwire_metadata(metadata: &[p::MetadataEntry]) -> Vec<(Vec<u16>, Vec<u16>)> {
    metadata
        .iter()
        .map(|e| (ununits(&e.key), ununits(&e.value)))
        .collect()
}

pub(crate) fn document_from_wire(d: p::Document) -> Result<ImportedDocument, KernelError> {
    let mut nodes = Vec::with_capacity(d.nodes.len());
    for n in d.nodes {
        let transform: [f64; 12] = n.transform.try_into().map_err(|_| bad("transform"))?;
        nodes.push(ImportedNode {
            parent: unopt(n.parent),
            name: ununits(&n.name),
            instance_name: ununits(&n.instance_name),
            transform,
            prototype: unopt(n.prototype),
            color: unopt(n.color),
            entry: n.entry,
            metadata: unwire_metadata(&n.metadata),
        });
    }
    let mut prototypes = Vec::with_capacity(d.prototypes.len());
    for q in d.prototypes {
        let surface_types: [u32; 11] = q
            .surface_types
            .try_into()
            .map_err(|_| bad("surface histogram"))?;
        if q.measures.len() != 12 {
            return Err(bad("shape summary"));
        }
        let m = &q.measures;
        prototypes.push(ImportedPrototype {
            name: ununits(&q.name),
            entry: q.entry,
            brep: q.brep,
            color: unopt(q.color),
            face_colors: q.face_colors.iter().map(|&c| unopt(c)).collect(),
            shape: ShapeSummary {
                surface_types,
                solids: q.solids,
                shells: q.shells,
                edges: q.edges,
                area: m[0],
                curved_area: m[1],
                volume: m[2],
                moments: [m[3], m[4], m[5]],
                bbox: [m[6], m[7], m[8], m[9], m[10], m[11]],
            },
            metadata: unwire_metadata(&q.metadata),
        });
    }
    if !d.colors.len().is_multiple_of(4) || d.phase_names.len() != d.phase_seconds.len() {
        return Err(bad("document"));
    }
    Ok(ImportedDocument {
        nodes,
        prototypes,
        colors: d
            .colors
            .chunks_exact(4)
            .map(|c| Srgba([c[0], c[1], c[2], c[3]]))
            .collect(),
        unit_to_meter: d.unit_to_meter,
        file_unit: d.file_unit,
        warnings: d.warnings,
        missing_references: d.missing_references,
        phases: d.phase_names.into_iter().zip(d.phase_seconds).collect(),
    })
}

pub(crate) fn mesh_to_wire(m: &RawPartMesh) -> p::PartMesh {
    p::PartMesh {
        faces: m
            .faces
            .iter()
            .map(|f| p::Face {
                surface_type: f.surface_type as u32,
                reversed: f.reversed,
                positions: f.positions.iter().flatten().copied().collect(),
                normals: f.normals.iter().flatten().copied().collect(),
                uvs: f.uvs.iter().flatten().copied().collect(),
                triangles: f.triangles.iter().flatten().copied().collect(),
            })
            .collect(),
        edges: m
            .edges
            .iter()
            .map(|e| p::EdgeNodes {
                face: e.face,
                edge: e.edge,
                degenerated: e.degenerated,
                nodes: e.nodes.clone(),
            })
            .collect(),
        failed_faces: m.failed_faces,
        filled_faces: m.filled_faces,
        collapsed_faces: m.collapsed_faces,
        unfolded_faces: m.unfolded_faces,
        chord_errors: m
            .checks
            .iter()
            .map(|c| c.map_or(-1.0, |c| c.chord_error))
            .collect(),
        normal_deviations: m
            .checks
            .iter()
            .map(|c| c.map_or(-1.0, |c| c.normal_deviation_deg))
            .collect(),
    }
}

pub(crate) fn mesh_from_wire(m: p::PartMesh) -> Result<RawPartMesh, KernelError> {
    let mut faces = Vec::with_capacity(m.faces.len());
    for f in m.faces {
        let surface_type = f.surface_type.min(u8::MAX as u32) as u8;
        let face = RawFace::from_flat(
            surface_type,
            f.reversed,
            &f.positions,
            &f.normals,
            &f.uvs,
            &f.triangles,
        );
        faces.push(face.ok_or_else(|| bad("face"))?);
    }
    Ok(RawPartMesh {
        faces,
        edges: m
            .edges
            .into_iter()
            .map(|e| RawEdgeNodes {
                face: e.face,
                edge: e.edge,
                degenerated: e.degenerated,
                nodes: e.nodes,
            })
            .collect(),
        failed_faces: m.failed_faces,
        filled_faces: m.filled_faces,
        collapsed_faces: m.collapsed_faces,
        unfolded_faces: m.unfolded_faces,
        checks: FaceCheck::from_arrays(&m.chord_errors, &m.normal_deviations),
    })
}

pub(crate) fn error_to_wire(e: &KernelError) -> p::ErrorReport {
    let (kind, message) = match e {
        KernelError::Failed(m) => (0, m.clone()),
        KernelError::Cancelled => (1, String::new()),
        KernelError::TimedOut => (2, String::new()),
        // Only the pool raises these, never a worker; carried as plain failures just in case.
        KernelError::OutOfMemory { .. } | KernelError::Crashed(_) => (0, e.to_string()),
    };
    p::ErrorReport { kind, message }
}

pub(crate) fn error_from_wire(e: p::ErrorReport) -> KernelError {
    match e.kind {
        1 => KernelError::Cancelled,
        2 => KernelError::TimedOut,
        _ => KernelError::Failed(e.message),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn documents_and_meshes_survive_the_wire() {
        let doc = ImportedDocument {
            nodes: vec![ImportedNode {
                parent: None,
                name: vec![0x41, 0x416, 0xE9],
                instance_name: vec![],
                transform: [1.0, 0.0, 0.0, 5.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0],
                prototype: Some(0),
                color: None,
                entry: "0:1:1:1".into(),
                metadata: vec![(vec![0x6C], vec![0x31])],
            }],
            prototypes: vec![ImportedPrototype {
                name: vec![0x42],
                entry: "0:1:1:1".into(),
                brep: vec![1, 2, 3],
                color: Some(0),
                face_colors: vec![None, Some(0)],
                shape: ShapeSummary {
                    surface_types: [1, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0],
                    volume: 3.5,
                    bbox: [0.0, 0.0, 0.0, 1.0, 2.0, 3.0],
                    ..Default::default()
                },
                metadata: vec![(vec![0x69, 0x64], vec![0xE9])],
            }],
            colors: vec![Srgba([1.0, 0.5, 0.25, 1.0])],
            unit_to_meter: 0.001,
            file_unit: "MM".into(),
            warnings: vec!["w".into()],
            missing_references: vec!["as1-nut.stp".into()],
            phases: vec![("parse".into(), 0.5)],
        };
        assert_eq!(document_from_wire(document_to_wire(&doc)).unwrap(), doc);
        let mesh = RawPartMesh {
            faces: vec![RawFace {
                surface_type: 1,
                reversed: true,
                positions: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
                normals: vec![[0.0, 0.0, 1.0]; 3],
                uvs: vec![[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]],
                triangles: vec![[0, 1, 2]],
            }],
            edges: vec![RawEdgeNodes {
                face: 0,
                edge: 3,
                degenerated: false,
                nodes: vec![0, 1],
            }],
            failed_faces: 0,
            filled_faces: 1,
            collapsed_faces: 2,
            unfolded_faces: 3,
            checks: vec![Some(FaceCheck {
                chord_error: 0.25,
                normal_deviation_deg: 3.5,
            })],
        };
        assert_eq!(mesh_from_wire(mesh_to_wire(&mesh)).unwrap(), mesh);
        // A face without triangles stays unmeasured across the wire.
        let holed = RawPartMesh {
            checks: vec![None],
            ..mesh.clone()
        };
        assert_eq!(mesh_from_wire(mesh_to_wire(&holed)).unwrap(), holed);
        let mut broken = mesh_to_wire(&mesh);
        broken.faces[0].positions.pop();
        assert!(mesh_from_wire(broken).is_err());
    }
}
