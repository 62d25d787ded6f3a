//! Export options and export profiles, both ways.

use super::{export_options_from_pb, hidden_to_pb, lod_chain_to_pb, structure_to_pb, BadField};
use crate::v1 as pb;
use cadmesh_engine::engine::ExportOptions;
use cadmesh_engine::profile::ExportProfile;

/// `ExportOptions` as sent; out-of-range values are INVALID_ARGUMENT naming the field.
pub fn export_options_message_from_pb(
    o: Option<&pb::ExportOptions>,
) -> Result<ExportOptions, BadField> {
    let default = pb::ExportOptions::default();
    let o = o.unwrap_or(&default);
    export_options_from_pb(
        o.lods,
        &o.lod_factors,
        &o.lod_triangles,
        o.hidden.as_ref(),
        o.structure.as_ref(),
        o.target_triangles,
    )
}

/// See [`export_options_message_from_pb`].
pub fn export_options_to_pb(o: &ExportOptions) -> pb::ExportOptions {
    let (lods, lod_factors, lod_triangles) = lod_chain_to_pb(o.lods.as_ref());
    pb::ExportOptions {
        lods,
        lod_factors,
        lod_triangles,
        hidden: hidden_to_pb(&o.hidden),
        structure: structure_to_pb(&o.structure),
        target_triangles: o.target_triangles.unwrap_or(0),
    }
}

/// True when a request sets any export option itself (which a named profile then cannot).
pub fn sets_export_options(o: &pb::ExportOptions) -> bool {
    let unset_hidden = o.hidden.as_ref().is_none_or(|h| h.mode == 0);
    let unset_structure = o
        .structure
        .as_ref()
        .is_none_or(|s| *s == Default::default());
    o.lods > 1
        || !o.lod_factors.is_empty()
        || !o.lod_triangles.is_empty()
        || !unset_hidden
        || !unset_structure
        || o.target_triangles > 0
}

pub fn profile_to_pb(p: &ExportProfile) -> pb::ExportProfile {
    pb::ExportProfile {
        name: p.name.clone(),
        options: Some(export_options_to_pb(&p.options)),
    }
}

pub fn profile_from_pb(p: Option<&pb::ExportProfile>) -> Result<ExportProfile, BadField> {
    let p = p.ok_or_else(|| BadField("profile: missing".to_owned()))?;
    let options = export_options_message_from_pb(p.options.as_ref())
        .map_err(|BadField(e)| BadField(format!("profile.options.{e}")))?;
    Ok(ExportProfile {
        name: p.name.clone(),
        options,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use cadmesh_engine::export::structure::{Merge, StructureOptions};
    use cadmesh_engine::lod::LodChain;

    #[test]
    fn profiles_round_trip() {
        let p = ExportProfile {
            name: "mobile".into(),
            options: ExportOptions {
                lods: Some(LodChain::from_triangles(vec![9000, 2000]).unwrap()),
                structure: StructureOptions {
                    merge: Merge::All,
                    ..Default::default()
                },
                target_triangles: Some(40_000),
                ..Default::default()
            },
        };
        let sent = profile_to_pb(&p);
        assert!(sets_export_options(sent.options.as_ref().unwrap()));
        assert_eq!(profile_from_pb(Some(&sent)).unwrap(), p);
        assert!(!sets_export_options(&pb::ExportOptions::default()));
        assert!(profile_from_pb(None).is_err());
    }
}
