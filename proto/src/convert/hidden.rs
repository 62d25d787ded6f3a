//! Hidden-geometry removal's settings and report, both ways.

use super::BadField;
use crate::v1 as pb;
use cadmesh_engine::hidden::{
    HiddenMode, HiddenOptions, HiddenReport, DEFAULT_DIRECTIONS, DEFAULT_RAYS_ACROSS,
};
use std::time::Duration;

/// The engine's settings (off when unset; zero counts take the defaults); out-of-range
/// values are INVALID_ARGUMENT naming the field.
pub fn hidden_from_pb(h: Option<&pb::HiddenOptions>) -> Result<HiddenOptions, BadField> {
    let Some(h) = h else {
        return Ok(HiddenOptions::default());
    };
    let mode = match pb::HiddenMode::try_from(h.mode) {
        Ok(pb::HiddenMode::Off) => HiddenMode::Off,
        Ok(pb::HiddenMode::Parts) => HiddenMode::Parts,
        Ok(pb::HiddenMode::Faces) => HiddenMode::Faces,
        Err(_) => return Err(BadField(format!("hidden.mode: unknown mode {}", h.mode))),
    };
    let options = HiddenOptions {
        mode,
        tag_only: h.tag_only,
        directions: if h.directions == 0 {
            DEFAULT_DIRECTIONS
        } else {
            h.directions
        },
        rays_across: if h.rays_across == 0 {
            DEFAULT_RAYS_ACROSS
        } else {
            h.rays_across
        },
    };
    options
        .validate()
        .map_err(|e| BadField(format!("hidden: {e}")))?;
    Ok(options)
}

/// The request's message for `options` (none when off).
pub fn hidden_to_pb(options: &HiddenOptions) -> Option<pb::HiddenOptions> {
    let mode = match options.mode {
        HiddenMode::Off => return None,
        HiddenMode::Parts => pb::HiddenMode::Parts,
        HiddenMode::Faces => pb::HiddenMode::Faces,
    };
    Some(pb::HiddenOptions {
        mode: mode as i32,
        tag_only: options.tag_only,
        directions: options.directions,
        rays_across: options.rays_across,
    })
}

pub fn hidden_report_to_pb(r: &HiddenReport) -> pb::HiddenReport {
    pb::HiddenReport {
        occurrences: r.occurrences.clone(),
        faces: r.faces as u64,
        triangles_before: r.triangles_before,
        triangles_after: r.triangles_after,
        occurrences_before: r.occurrences_before as u64,
        rays: r.rays,
        seconds: r.elapsed.as_secs_f64(),
        tag_only: r.tag_only,
    }
}

/// The report as the engine has it; `mode` is the request's (the message does not repeat it).
pub fn hidden_report_from_pb(r: &pb::HiddenReport, mode: HiddenMode) -> HiddenReport {
    HiddenReport {
        mode,
        tag_only: r.tag_only,
        occurrences: r.occurrences.clone(),
        faces: r.faces as usize,
        triangles_before: r.triangles_before,
        triangles_after: r.triangles_after,
        occurrences_before: r.occurrences_before as usize,
        rays: r.rays,
        elapsed: Duration::try_from_secs_f64(r.seconds).unwrap_or_default(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settings_round_trip_and_bad_ones_name_the_field() {
        let on = HiddenOptions {
            mode: HiddenMode::Faces,
            tag_only: true,
            directions: 64,
            rays_across: 100,
        };
        assert_eq!(hidden_from_pb(hidden_to_pb(&on).as_ref()), Ok(on));
        assert_eq!(hidden_to_pb(&HiddenOptions::default()), None);
        let defaults = hidden_from_pb(Some(&pb::HiddenOptions {
            mode: pb::HiddenMode::Parts as i32,
            ..Default::default()
        }))
        .unwrap();
        assert_eq!(defaults.directions, DEFAULT_DIRECTIONS);
        let bad = pb::HiddenOptions {
            mode: 7,
            ..Default::default()
        };
        assert!(hidden_from_pb(Some(&bad))
            .unwrap_err()
            .0
            .contains("hidden.mode"));
        let bad = pb::HiddenOptions {
            mode: 1,
            rays_across: 1,
            ..Default::default()
        };
        assert!(hidden_from_pb(Some(&bad))
            .unwrap_err()
            .0
            .contains("rays across"));
    }
}
