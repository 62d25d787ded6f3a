//! Measured mesh quality ([`MeshCheck`]) on the wire, both ways.

use crate::v1 as pb;
use cadmesh_engine::engine::{MeshCheck, PartCheck};

pub fn check_to_pb(c: &MeshCheck) -> pb::MeshCheck {
    pb::MeshCheck {
        parts: c
            .parts
            .iter()
            .map(|p| pb::PartCheck {
                part_id: p.id.clone(),
                name: p.name.clone(),
                faces: p.faces,
                faces_within: p.faces_within,
                failed_faces: p.failed_faces,
                filled_faces: p.filled_faces,
                collapsed_faces: p.collapsed_faces,
                unfolded_faces: p.unfolded_faces,
                max_chord_error: p.max_chord_error,
                chord_tolerance: p.chord_tolerance,
                max_normal_deviation_deg: p.max_normal_deviation_deg,
                angle_tolerance_deg: p.angle_tolerance_deg,
                worst_face: p.worst_face.map_or(-1, |f| f as i32),
                triangles: p.triangles,
                faces_within_unrefined: p.faces_within_unrefined,
                triangles_unrefined: p.triangles_unrefined,
                refinements: p.refinements,
            })
            .collect(),
        faces_within_fraction: c.faces_within_fraction(),
    }
}

pub fn check_from_pb(c: pb::MeshCheck) -> MeshCheck {
    MeshCheck {
        parts: c
            .parts
            .into_iter()
            .map(|p| PartCheck {
                id: p.part_id,
                name: p.name,
                faces: p.faces,
                faces_within: p.faces_within,
                failed_faces: p.failed_faces,
                filled_faces: p.filled_faces,
                collapsed_faces: p.collapsed_faces,
                unfolded_faces: p.unfolded_faces,
                max_chord_error: p.max_chord_error,
                chord_tolerance: p.chord_tolerance,
                max_normal_deviation_deg: p.max_normal_deviation_deg,
                angle_tolerance_deg: p.angle_tolerance_deg,
                worst_face: u32::try_from(p.worst_face).ok(),
                triangles: p.triangles,
                faces_within_unrefined: p.faces_within_unrefined,
                triangles_unrefined: p.triangles_unrefined,
                refinements: p.refinements,
            })
            .collect(),
    }
}
