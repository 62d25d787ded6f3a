//! Export profiles at the edge: the options a request names by profile, in place of its own.

use crate::status::{self, status};
use cadmesh_engine::scene::SceneId;
use cadmesh_engine::Engine;
use cadmesh_proto::convert;
use cadmesh_proto::v1 as pb;
use tonic::Status;

/// The options of scene `scene`'s profile `name`, for a request whose own are `own`: a
/// request that sets options itself and names a profile is INVALID_ARGUMENT (which would
/// win is not obvious), an unknown profile NOT_FOUND.
pub fn resolve(
    engine: &Engine,
    scene: &str,
    name: &str,
    own: &pb::ExportOptions,
) -> Result<pb::ExportOptions, Status> {
    if convert::sets_export_options(own) {
        return Err(status::invalid(format!(
            "profile: '{name}' gives the export options; leave lods, lod_factors, lod_triangles, \
             hidden, structure and target_triangles unset beside it"
        )));
    }
    let profile = engine
        .profile(&SceneId(scene.to_owned()), name)
        .map_err(status)?;
    Ok(convert::export_options_to_pb(&profile.options))
}

/// An export request's own options, as one message.
pub fn of_export(r: &pb::ExportRequest) -> pb::ExportOptions {
    pb::ExportOptions {
        lods: r.lods,
        lod_factors: r.lod_factors.clone(),
        lod_triangles: r.lod_triangles.clone(),
        hidden: r.hidden,
        structure: r.structure,
        target_triangles: r.target_triangles,
    }
}

/// A job request's own options, as one message.
pub fn of_job(r: &pb::SubmitJobRequest) -> pb::ExportOptions {
    pb::ExportOptions {
        lods: r.lods,
        lod_factors: r.lod_factors.clone(),
        lod_triangles: r.lod_triangles.clone(),
        hidden: r.hidden,
        structure: r.structure,
        target_triangles: r.target_triangles,
    }
}

/// `r` with its profile's options in its own fields (the profile stays named).
pub fn resolve_job(
    engine: &Engine,
    mut r: pb::SubmitJobRequest,
) -> Result<pb::SubmitJobRequest, Status> {
    let Some(named) = r.profile.clone() else {
        return Ok(r);
    };
    let o = resolve(engine, &named.scene_id, &named.name, &of_job(&r))?;
    r.lods = o.lods;
    r.lod_factors = o.lod_factors;
    r.lod_triangles = o.lod_triangles;
    r.hidden = o.hidden;
    r.structure = o.structure;
    r.target_triangles = o.target_triangles;
    Ok(r)
}
