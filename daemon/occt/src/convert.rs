//! From the bridge's structs to the engine's kernel types.

use crate::bridge::ffi;
use cadmesh_engine::kernel::{
    FaceCheck, ImportedDocument, ImportedNode, ImportedPrototype, RawEdgeNodes, RawFace,
    RawPartMesh, ShapeSummary, Srgba,
};

fn index(i: i32) -> Option<usize> {
    usize::try_from(i).ok()
}

pub(crate) fn document(doc: ffi::XDocument) -> ImportedDocument {
    ImportedDocument {
        nodes: doc
            .nodes
            .into_iter()
            .map(|n| ImportedNode {
                parent: index(n.parent),
                name: n.name,
                instance_name: n.instance_name,
                transform: n.transform,
                prototype: index(n.prototype),
                color: index(n.color),
                entry: n.entry,
                metadata: n.metadata.into_iter().map(|m| (m.key, m.value)).collect(),
            })
            .collect(),
        prototypes: doc
            .prototypes
            .into_iter()
            .map(|p| ImportedPrototype {
                name: p.name,
                entry: p.entry,
                brep: p.brep,
                color: index(p.color),
                face_colors: p.face_colors.iter().map(|&c| index(c)).collect(),
                shape: ShapeSummary {
                    surface_types: p.surface_types,
                    solids: p.solids,
                    shells: p.shells,
                    edges: p.edges,
                    area: p.area,
                    curved_area: p.curved_area,
                    volume: p.volume,
                    moments: p.moments,
                    bbox: p.bbox,
                },
                metadata: p.metadata.into_iter().map(|m| (m.key, m.value)).collect(),
            })
            .collect(),
        colors: doc
            .colors
            .iter()
            .map(|c| Srgba([c.r, c.g, c.b, c.a]))
            .collect(),
        unit_to_meter: doc.unit_to_meter,
        file_unit: doc.file_unit,
        warnings: doc.warnings,
        missing_references: doc.missing_references,
        phases: doc.phases.into_iter().zip(doc.phase_seconds).collect(),
    }
}

pub(crate) fn part_mesh(mesh: ffi::XPartMesh) -> RawPartMesh {
    RawPartMesh {
        faces: mesh
            .faces
            .into_iter()
            .map(|f| {
                // The C++ side fills whole triples; an empty face is the safe reading otherwise.
                RawFace::from_flat(
                    f.surface_type,
                    f.reversed,
                    &f.positions,
                    &f.normals,
                    &f.uvs,
                    &f.triangles,
                )
                .unwrap_or_default()
            })
            .collect(),
        edges: mesh
            .edges
            .into_iter()
            .map(|e| RawEdgeNodes {
                face: e.face,
                edge: e.edge,
                degenerated: e.degenerated,
                nodes: e.nodes,
            })
            .collect(),
        failed_faces: mesh.failed_faces,
        filled_faces: mesh.filled_faces,
        collapsed_faces: mesh.collapsed_faces,
        unfolded_faces: mesh.unfolded_faces,
        checks: FaceCheck::from_arrays(&mesh.chord_errors, &mesh.normal_deviations),
    }
}
