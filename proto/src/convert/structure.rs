//! The structure step's settings and report, both ways.

use super::BadField;
use crate::v1 as pb;
use cadmesh_engine::export::structure::{Merge, StructureOptions, StructureReport};

/// The engine's settings (unchanged structure when unset); a bad combination is
/// INVALID_ARGUMENT naming the field.
pub fn structure_from_pb(s: Option<&pb::StructureOptions>) -> Result<StructureOptions, BadField> {
    let Some(s) = s else {
        return Ok(StructureOptions::default());
    };
    let merge = match pb::MergeMode::try_from(s.merge) {
        Ok(pb::MergeMode::Off) => Merge::Off,
        Ok(pb::MergeMode::ByMaterial) => Merge::ByMaterial,
        Ok(pb::MergeMode::All) => Merge::All,
        Err(_) => {
            return Err(BadField(format!(
                "structure.merge: unknown mode {}",
                s.merge
            )))
        }
    };
    let options = StructureOptions {
        merge,
        merge_depth: s.merge_depth,
        flatten: s.flatten,
        split_by_face_colour: s.split_by_face_colour,
    };
    options
        .validate()
        .map_err(|e| BadField(format!("structure.merge_depth: {e}")))?;
    Ok(options)
}

/// The request's message for `options` (none when it changes nothing).
pub fn structure_to_pb(options: &StructureOptions) -> Option<pb::StructureOptions> {
    let merge = match options.merge {
        Merge::Off => pb::MergeMode::Off,
        Merge::ByMaterial => pb::MergeMode::ByMaterial,
        Merge::All => pb::MergeMode::All,
    };
    options.is_on().then_some(pb::StructureOptions {
        merge: merge as i32,
        merge_depth: options.merge_depth,
        flatten: options.flatten,
        split_by_face_colour: options.split_by_face_colour,
    })
}

pub fn structure_report_to_pb(r: &StructureReport) -> pb::StructureReport {
    pb::StructureReport {
        nodes_before: r.nodes[0],
        nodes_after: r.nodes[1],
        meshes_before: r.meshes[0],
        meshes_after: r.meshes[1],
        draw_calls_before: r.draw_calls[0],
        draw_calls_after: r.draw_calls[1],
        triangles_before: r.triangles[0],
        triangles_after: r.triangles[1],
        dropped: r.dropped.clone(),
    }
}

pub fn structure_report_from_pb(r: &pb::StructureReport) -> StructureReport {
    StructureReport {
        nodes: [r.nodes_before, r.nodes_after],
        meshes: [r.meshes_before, r.meshes_after],
        draw_calls: [r.draw_calls_before, r.draw_calls_after],
        triangles: [r.triangles_before, r.triangles_after],
        dropped: r.dropped.clone(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn options_and_reports_round_trip() {
        let o = StructureOptions {
            merge: Merge::ByMaterial,
            merge_depth: 1,
            flatten: true,
            split_by_face_colour: true,
        };
        assert_eq!(structure_from_pb(structure_to_pb(&o).as_ref()).unwrap(), o);
        assert_eq!(structure_to_pb(&StructureOptions::default()), None);
        let r = StructureReport {
            nodes: [1, 2],
            meshes: [3, 4],
            draw_calls: [5, 6],
            triangles: [7, 8],
            dropped: vec![9, 10],
        };
        assert_eq!(structure_report_from_pb(&structure_report_to_pb(&r)), r);
    }

    #[test]
    fn unknown_modes_and_impossible_depths_name_the_field() {
        let bad = pb::StructureOptions {
            merge: 9,
            ..Default::default()
        };
        assert!(structure_from_pb(Some(&bad))
            .unwrap_err()
            .0
            .contains("structure.merge"));
        let deep = pb::StructureOptions {
            merge: pb::MergeMode::All as i32,
            merge_depth: 3,
            flatten: true,
            ..Default::default()
        };
        let e = structure_from_pb(Some(&deep)).unwrap_err().0;
        assert!(
            e.contains("structure.merge_depth") && e.contains("flattened"),
            "{e}"
        );
    }
}
