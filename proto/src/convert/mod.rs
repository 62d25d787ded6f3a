//! Translation between the API's messages and the engine's types, both ways. Nothing else
//! happens here: [`codes`] maps kinds of failure to status codes and back, [`mesh_payload`]
//! lays a mesh out for the wire, [`check`] carries measured mesh quality, and this module
//! translates scenes, parts, selectors, parameters, statistics and charts.

pub mod check;
pub mod codes;
pub mod hidden;
pub mod mesh_payload;
pub mod profile;
pub mod structure;

pub use check::{check_from_pb, check_to_pb};
pub use codes::{code_to_kind, kind_to_code};
pub use hidden::{hidden_from_pb, hidden_report_from_pb, hidden_report_to_pb, hidden_to_pb};
pub use mesh_payload::{mesh_from_payload, mesh_to_payload, PayloadError};
pub use profile::{
    export_options_message_from_pb, export_options_to_pb, profile_from_pb, profile_to_pb,
    sets_export_options,
};
pub use structure::{
    structure_from_pb, structure_report_from_pb, structure_report_to_pb, structure_to_pb,
};

use crate::v1 as pb;
use cadmesh_engine::budget::BudgetReport;
use cadmesh_engine::engine::ExportOptions;
use cadmesh_engine::engine::LevelMade;
use cadmesh_engine::kernel::{ShapeSummary, SurfaceType};
use cadmesh_engine::lod::{Level, LodChain};
use cadmesh_engine::scene::{
    BrepKey, Material, Node, PartId, Prototype, Scene, SceneId, Transform,
};
use cadmesh_engine::select::Selector;
use cadmesh_engine::stats::{PartStats, Stats};
use cadmesh_engine::tessellation::{Chord, PlanarFaces, TessellationParams};
use cadmesh_engine::uv::{PartCharts, UvChange};
use cadmesh_geometry::uv::metrics::ChartSummary;
use cadmesh_geometry::uv::{UvEdits, UvMetrics};

/// A request field out of range or missing; the message names the field. The daemon turns it
/// into INVALID_ARGUMENT (in its `status.rs`, where every status is made).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct BadField(pub String);

pub fn params_to_pb(p: &TessellationParams) -> pb::TessellationParams {
    pb::TessellationParams {
        chord: Some(match p.chord {
            Chord::Relative(r) => pb::tessellation_params::Chord::Relative(r),
            Chord::Absolute(a) => pb::tessellation_params::Chord::Absolute(a),
        }),
        angular_tolerance: p.angle_deg,
        min_edge_length: p.min_edge,
        max_edge_length: p.max_edge,
        planar_faces: match p.planar {
            PlanarFaces::Mesher => pb::PlanarFaces::Mesher,
            PlanarFaces::Minimal => pb::PlanarFaces::Minimal,
        } as i32,
    }
}

/// The engine's parameters; unset fields take the defaults; out-of-range ones are
/// INVALID_ARGUMENT naming the field.
pub fn params_from_pb(p: Option<&pb::TessellationParams>) -> Result<TessellationParams, BadField> {
    let defaults = TessellationParams::default();
    let Some(p) = p else { return Ok(defaults) };
    let params = TessellationParams {
        chord: match p.chord {
            Some(pb::tessellation_params::Chord::Relative(r)) => Chord::Relative(r),
            Some(pb::tessellation_params::Chord::Absolute(a)) => Chord::Absolute(a),
            None => defaults.chord,
        },
        angle_deg: if p.angular_tolerance == 0.0 {
            defaults.angle_deg
        } else {
            p.angular_tolerance
        },
        min_edge: p.min_edge_length,
        max_edge: p.max_edge_length,
        planar: match pb::PlanarFaces::try_from(p.planar_faces) {
            Ok(pb::PlanarFaces::Mesher) => PlanarFaces::Mesher,
            Ok(pb::PlanarFaces::Minimal) => PlanarFaces::Minimal,
            Err(_) => {
                return Err(BadField(format!(
                "params.planar_faces must be PLANAR_FACES_MESHER or PLANAR_FACES_MINIMAL, not {}",
                p.planar_faces
            )))
            }
        },
    };
    params
        .validate()
        .map_err(|e| BadField(format!("params.{e}")))?;
    Ok(params)
}

/// The chain of levels of detail an export asks for (`ExportRequest.lods`, `.lod_factors`
/// and `.lod_triangles`); `None` for one level. Out-of-range values are INVALID_ARGUMENT.
pub fn lod_chain_from_pb(
    lods: u32,
    factors: &[f64],
    triangles: &[u64],
) -> Result<Option<LodChain>, BadField> {
    let bad = |e: cadmesh_engine::tessellation::ParamsError| BadField(e.to_string());
    if !triangles.is_empty() {
        if !factors.is_empty() {
            return Err(BadField(
                "lod_triangles: give the levels as chord factors or as triangle counts, not both"
                    .to_owned(),
            ));
        }
        if lods != 0 && lods as usize != triangles.len() + 1 {
            return Err(BadField(format!(
                "lods: {lods} levels, but lod_triangles gives {} (one per level after LOD0)",
                triangles.len() + 1
            )));
        }
        return LodChain::from_triangles(triangles.to_vec())
            .map(Some)
            .map_err(bad);
    }
    if !factors.is_empty() {
        if lods != 0 && lods as usize != factors.len() + 1 {
            return Err(BadField(format!(
                "lods: {lods} levels, but lod_factors gives {} (one per level after LOD0)",
                factors.len() + 1
            )));
        }
        return LodChain::from_factors(factors.to_vec())
            .map(Some)
            .map_err(bad);
    }
    if lods <= 1 {
        return Ok(None);
    }
    LodChain::doubling(lods).map(Some).map_err(bad)
}

/// An export's `lods`, `lod_factors` and `lod_triangles` for `chain` (a fitted level, which
/// only the engine makes, goes as its factor would not: as nothing).
pub fn lod_chain_to_pb(chain: Option<&LodChain>) -> (u32, Vec<f64>, Vec<u64>) {
    let Some(c) = chain.filter(|c| c.is_chain()) else {
        return (0, Vec::new(), Vec::new());
    };
    let (mut factors, mut triangles) = (Vec::new(), Vec::new());
    for level in c.after_lod0() {
        match *level {
            Level::Factor(f) => factors.push(f),
            Level::Triangles(t) => triangles.push(t),
            Level::Relative(_) => {}
        }
    }
    (c.levels() as u32, factors, triangles)
}

/// How each level after LOD0 of an export was made, as `FileHeader.lod_levels`: `triangles`
/// is the report's per level count, LOD0 first.
pub fn lod_levels_to_pb(triangles: &[u64], made: &[LevelMade]) -> Vec<pb::LodLevel> {
    made.iter()
        .enumerate()
        .map(|(k, m)| pb::LodLevel {
            triangles: triangles.get(k + 1).copied().unwrap_or(0),
            budget: m.budget.as_ref().map(budget_report_to_pb),
            simplified: m.simplified,
            drawn: m.drawn,
        })
        .collect()
}

/// See [`lod_levels_to_pb`].
pub fn lod_levels_from_pb(levels: &[pb::LodLevel]) -> Vec<LevelMade> {
    levels
        .iter()
        .map(|l| LevelMade {
            budget: l.budget.as_ref().map(budget_report_from_pb),
            simplified: l.simplified,
            drawn: l.drawn,
        })
        .collect()
}

/// What an export (or a farm job) asks for beyond LOD0: its levels, hidden-geometry removal,
/// structure and triangle budget (0: none). Out-of-range values are INVALID_ARGUMENT naming
/// the field.
pub fn export_options_from_pb(
    lods: u32,
    factors: &[f64],
    lod_triangles: &[u64],
    hidden: Option<&pb::HiddenOptions>,
    structure: Option<&pb::StructureOptions>,
    target_triangles: u64,
) -> Result<ExportOptions, BadField> {
    let target_triangles = (target_triangles > 0).then_some(target_triangles);
    if let Some(t) = target_triangles {
        cadmesh_engine::budget::validate(t)
            .map_err(|e| BadField(format!("target_triangles: {e}")))?;
    }
    Ok(ExportOptions {
        lods: lod_chain_from_pb(lods, factors, lod_triangles)?,
        hidden: hidden_from_pb(hidden)?,
        structure: structure_from_pb(structure)?,
        target_triangles,
    })
}

/// A budgeted export's report, both ways.
pub fn budget_report_to_pb(r: &BudgetReport) -> pb::BudgetReport {
    pb::BudgetReport {
        target: r.target,
        triangles: r.triangles,
        relative_chord: r.relative_chord,
        per_part: r.per_part,
        evaluations: r.evaluations as u32,
        reached: r.reached,
        parts: r
            .parts
            .iter()
            .map(|(id, name, chord)| pb::PartChord {
                part_id: id.clone(),
                name: name.clone(),
                chord: *chord,
            })
            .collect(),
        seconds: r.elapsed.as_secs_f64(),
    }
}

/// See [`budget_report_to_pb`].
pub fn budget_report_from_pb(r: &pb::BudgetReport) -> BudgetReport {
    BudgetReport {
        target: r.target,
        triangles: r.triangles,
        relative_chord: r.relative_chord,
        per_part: r.per_part,
        evaluations: r.evaluations as usize,
        reached: r.reached,
        parts: r
            .parts
            .iter()
            .map(|p| (p.part_id.clone(), p.name.clone(), p.chord))
            .collect(),
        elapsed: std::time::Duration::from_secs_f64(r.seconds.max(0.0)),
    }
}

/// The engine's selector; a missing one is INVALID_ARGUMENT.
pub fn selector_from_pb(s: Option<&pb::Selector>, field: &str) -> Result<Selector, BadField> {
    use pb::selector::Kind;
    match s.and_then(|s| s.kind.as_ref()) {
        Some(Kind::Parts(ids)) if !ids.ids.is_empty() => Ok(Selector::Parts(ids.ids.clone())),
        Some(Kind::Parts(_)) => Err(BadField(format!("{field}.parts: no part ids"))),
        Some(Kind::SameTypeAs(id)) => Ok(Selector::SameTypeAs(id.clone())),
        Some(Kind::SameMaterialAs(id)) => Ok(Selector::SameMaterialAs(id.clone())),
        Some(Kind::All(true)) => Ok(Selector::All),
        Some(Kind::All(false)) | None => Err(BadField(format!(
            "{field}: choose parts, same_type_as, same_material_as or all"
        ))),
    }
}

/// The API's selector.
pub fn selector_to_pb(s: &Selector) -> pb::Selector {
    use pb::selector::Kind;
    pb::Selector {
        kind: Some(match s {
            Selector::Parts(ids) => Kind::Parts(pb::PartIds { ids: ids.clone() }),
            Selector::SameTypeAs(id) => Kind::SameTypeAs(id.clone()),
            Selector::SameMaterialAs(id) => Kind::SameMaterialAs(id.clone()),
            Selector::All => Kind::All(true),
        }),
    }
}

fn index(i: Option<u32>) -> i32 {
    i.map_or(-1, |i| i as i32)
}

fn from_index(i: i32, len: usize) -> Option<u32> {
    (i >= 0 && (i as usize) < len).then_some(i as u32)
}

/// How far an import under way is.
pub fn import_state_to_pb(s: cadmesh_engine::store::ImportState) -> pb::ImportState {
    pb::ImportState {
        parts_read: s.parts_read as u32,
        parts_total: s.parts_total as u32,
    }
}

/// [`import_state_to_pb`] back.
pub fn import_state_from_pb(s: pb::ImportState) -> cadmesh_engine::store::ImportState {
    cadmesh_engine::store::ImportState {
        parts_read: s.parts_read as usize,
        parts_total: s.parts_total as usize,
    }
}

/// The API's scene; `triangles[i]` is prototype i's current triangle count (0 if unknown).
pub fn scene_to_pb(s: &Scene, triangles: &[u64]) -> pb::Scene {
    let counts = s.instance_counts();
    pb::Scene {
        scene_id: s.id.0.clone(),
        source_name: s.source_name.clone(),
        unit_to_meter: s.unit_to_meter,
        file_unit: s.file_unit.clone(),
        codepage: s.codepage.clone(),
        reader: s.reader.clone(),
        importing: None,
        nodes: s
            .nodes
            .iter()
            .map(|n| pb::Node {
                name: n.display_name().to_owned(),
                product_name: n.name.clone(),
                instance_name: n.instance_name.clone(),
                parent: index(n.parent),
                transform: n.transform.0.to_vec(),
                part_id: n
                    .prototype
                    .map(|p| s.prototypes[p as usize].id.0.clone())
                    .unwrap_or_default(),
                material: index(n.material),
                metadata: metadata_to_pb(&n.metadata),
            })
            .collect(),
        parts: (0..s.prototypes.len())
            .map(|i| part_to_pb(s, i, counts[i], triangles.get(i).copied().unwrap_or(0)))
            .collect(),
        materials: s
            .materials
            .iter()
            .map(|m| pb::Material {
                name: m.name.clone(),
                srgba: m.srgba.to_vec(),
            })
            .collect(),
        warnings: s.warnings.clone(),
    }
}

/// The API's part `i` of `s`, with its instance and current triangle counts.
pub fn part_to_pb(s: &Scene, i: usize, instances: u32, triangles: u64) -> pb::Part {
    let p = &s.prototypes[i];
    pb::Part {
        part_id: p.id.0.clone(),
        name: p.name.clone(),
        instances,
        faces: p.shape.faces(),
        solids: p.shape.solids,
        size: p.shape.diagonal(),
        material: index(p.material),
        params: Some(params_to_pb(&p.params)),
        triangles,
        surface_types: SurfaceType::ALL
            .iter()
            .filter_map(|&t| {
                let n = p.shape.surface_types[t as usize];
                (n > 0).then(|| (t.name().to_owned(), n))
            })
            .collect(),
        bbox: p.shape.bbox.to_vec(),
        face_materials: p.face_materials.iter().map(|&m| index(m)).collect(),
        shells: p.shape.shells,
        edges: p.shape.edges,
        area: p.shape.area,
        volume: p.shape.volume,
        revision: cadmesh_engine::store::Store::mesh_revision(&p.brep, &p.params, &p.uv),
        uv: p.uv.enabled,
        metadata: metadata_to_pb(&p.metadata),
    }
}

fn metadata_to_pb(metadata: &[(String, String)]) -> Vec<pb::MetadataEntry> {
    metadata
        .iter()
        .map(|(key, value)| pb::MetadataEntry {
            key: key.clone(),
            value: value.clone(),
        })
        .collect()
}

fn metadata_from_pb(metadata: &[pb::MetadataEntry]) -> Vec<(String, String)> {
    metadata
        .iter()
        .map(|m| (m.key.clone(), m.value.clone()))
        .collect()
}

/// The engine's view of a scene the daemon described, for a client that presents it as the
/// embedded engine would. What the API does not carry stays empty: B-rep keys (the daemon keeps
/// the B-reps), curved area and moments. Indices out of range read as none.
pub fn scene_from_pb(s: &pb::Scene) -> Scene {
    let materials = s.materials.len();
    let part_index: std::collections::HashMap<&str, u32> = s
        .parts
        .iter()
        .enumerate()
        .map(|(i, p)| (p.part_id.as_str(), i as u32))
        .collect();
    let nodes = s
        .nodes
        .iter()
        .enumerate()
        .map(|(i, n)| Node {
            name: n.product_name.clone(),
            instance_name: n.instance_name.clone(),
            // Parents come first; anything else would not be a tree.
            parent: from_index(n.parent, i),
            transform: <[f64; 12]>::try_from(n.transform.as_slice())
                .map_or(Transform::IDENTITY, Transform),
            prototype: part_index.get(n.part_id.as_str()).copied(),
            material: from_index(n.material, materials),
            metadata: metadata_from_pb(&n.metadata),
        })
        .collect();
    let prototypes = s
        .parts
        .iter()
        .map(|p| {
            let mut surface_types = [0u32; 11];
            for (name, &n) in &p.surface_types {
                if let Some(t) = SurfaceType::ALL.iter().find(|t| t.name() == name) {
                    surface_types[*t as usize] = n;
                }
            }
            Prototype {
                id: PartId(p.part_id.clone()),
                name: p.name.clone(),
                brep: BrepKey([0; 32]),
                shape: ShapeSummary {
                    surface_types,
                    solids: p.solids,
                    shells: p.shells,
                    edges: p.edges,
                    area: p.area,
                    volume: p.volume,
                    bbox: <[f64; 6]>::try_from(p.bbox.as_slice()).unwrap_or_default(),
                    ..ShapeSummary::default()
                },
                material: from_index(p.material, materials),
                face_materials: p
                    .face_materials
                    .iter()
                    .map(|&m| from_index(m, materials))
                    .collect(),
                params: params_from_pb(p.params.as_ref()).unwrap_or_default(),
                uv: Default::default(),
                metadata: metadata_from_pb(&p.metadata),
            }
        })
        .collect();
    Scene {
        id: SceneId(s.scene_id.clone()),
        source_name: s.source_name.clone(),
        unit_to_meter: s.unit_to_meter,
        file_unit: s.file_unit.clone(),
        codepage: s.codepage.clone(),
        nodes,
        prototypes,
        materials: s
            .materials
            .iter()
            .map(|m| Material {
                name: m.name.clone(),
                srgba: <[f32; 4]>::try_from(m.srgba.as_slice()).unwrap_or([0.8, 0.8, 0.8, 1.0]),
            })
            .collect(),
        warnings: s.warnings.clone(),
        source_bytes: 0,
        imported_at: 0,
        reader: s.reader.clone(),
    }
}

pub fn part_stats_to_pb(s: &Scene, p: &PartStats) -> pb::PartStats {
    let proto = &s.prototypes[p.prototype];
    pb::PartStats {
        part_id: proto.id.0.clone(),
        name: proto.name.clone(),
        instances: p.instances,
        triangles: p.triangles,
        vertices: p.vertices,
        params: Some(params_to_pb(&p.params)),
        holes: p.holes,
        faces_over_tolerance: p.faces_over_tolerance,
    }
}

pub fn stats_to_pb(s: &Scene, st: &Stats) -> pb::Stats {
    pb::Stats {
        parts: st.parts,
        instances: st.instances,
        triangles: st.triangles,
        vertices: st.vertices,
        untessellated: st.untessellated,
        per_part: st.per_part.iter().map(|p| part_stats_to_pb(s, p)).collect(),
        holes: st.holes,
        faces_over_tolerance: st.faces_over_tolerance,
    }
}

/// A part's charts for the API.
pub fn charts_to_pb(part_id: &str, c: &PartCharts) -> pb::Charts {
    let m = &c.metrics;
    pb::Charts {
        part_id: part_id.to_owned(),
        resolution: c.resolution,
        charts: c
            .charts
            .iter()
            .map(|c| pb::Chart {
                id: c.id,
                faces: c.faces.clone(),
                triangles: c.triangles,
                stretch: c.stretch,
                area: c.area,
            })
            .collect(),
        triangle_charts: c.triangle_charts.clone(),
        metrics: Some(pb::UvMetrics {
            charts: m.charts,
            stretch_l2: m.stretch_l2,
            stretch_max: m.stretch_max,
            angle_mean_deg: m.angle_mean_deg,
            angle_max_deg: m.angle_max_deg,
            utilization: m.utilization,
            seam_ratio: m.seam_ratio,
            flipped: m.flipped,
            overlapping_pairs: m.overlapping_pairs,
            mirrored: m.mirrored,
        }),
        merges: c
            .edits
            .merges
            .iter()
            .map(|g| pb::FaceGroup { faces: g.clone() })
            .collect(),
        isolated: c.edits.isolated.clone(),
    }
}

/// A part's chart edits as the API carries them (for `EditCharts.set`).
pub fn uv_edits_to_pb(e: &UvEdits) -> pb::ChartEdits {
    pb::ChartEdits {
        merges: e
            .merges
            .iter()
            .map(|g| pb::FaceGroup { faces: g.clone() })
            .collect(),
        isolated: e.isolated.clone(),
    }
}

pub fn uv_edits_from_pb(e: &pb::ChartEdits) -> UvEdits {
    UvEdits {
        merges: e.merges.iter().map(|g| g.faces.clone()).collect(),
        isolated: e.isolated.clone(),
    }
}

/// The engine's view of a part's charts as the daemon described them; `part` is its prototype
/// index in the client's scene.
pub fn charts_from_pb(part: usize, c: &pb::Charts) -> PartCharts {
    let m = c.metrics.unwrap_or_default();
    PartCharts {
        part,
        resolution: c.resolution,
        charts: c
            .charts
            .iter()
            .map(|x| ChartSummary {
                id: x.id,
                faces: x.faces.clone(),
                triangles: x.triangles,
                stretch: x.stretch,
                area: x.area,
            })
            .collect(),
        metrics: UvMetrics {
            charts: m.charts,
            stretch_l2: m.stretch_l2,
            stretch_max: m.stretch_max,
            angle_mean_deg: m.angle_mean_deg,
            angle_max_deg: m.angle_max_deg,
            utilization: m.utilization,
            seam_ratio: m.seam_ratio,
            flipped: m.flipped,
            overlapping_pairs: m.overlapping_pairs,
            mirrored: m.mirrored,
        },
        triangle_charts: c.triangle_charts.clone(),
        edits: UvEdits {
            merges: c.merges.iter().map(|g| g.faces.clone()).collect(),
            isolated: c.isolated.clone(),
        },
    }
}

/// The API's UV options for a change (unset fields stay 0/unset: "keep the part's").
pub fn uv_change_to_pb(c: &UvChange) -> pb::UvOptions {
    pb::UvOptions {
        max_stretch: c.max_stretch.unwrap_or(0.0),
        resolution: c.resolution.unwrap_or(0),
        padding: c.padding,
        texel_density: c.texels_per_unit.unwrap_or(0.0),
        lightmap_resolution: c.lightmap.unwrap_or(0),
        disabled: c.enabled == Some(false),
    }
}

/// The change the API's UV options ask for: zero or unset fields keep the part's; UVs are
/// turned on unless `disabled`.
pub fn uv_change_from_pb(o: &pb::UvOptions) -> UvChange {
    let set = |x: f64| (x != 0.0).then_some(x);
    UvChange {
        enabled: Some(!o.disabled),
        max_stretch: set(o.max_stretch),
        resolution: (o.resolution != 0).then_some(o.resolution),
        padding: o.padding,
        texels_per_unit: set(o.texel_density),
        lightmap: (o.lightmap_resolution != 0).then_some(o.lightmap_resolution),
    }
}

/// Counts for the parts a daemon reported, as the engine would have counted them in
/// `scene` (parts it does not know are left out).
pub fn stats_from_pb(scene: &Scene, parts: &[pb::PartStats]) -> Stats {
    let mut s = Stats::default();
    for p in parts {
        let Some((i, proto)) = scene.prototype_by_id(&p.part_id) else {
            continue;
        };
        s.parts += 1;
        s.instances += p.instances;
        s.triangles += p.triangles * p.instances as u64;
        s.vertices += p.vertices * p.instances as u64;
        if p.triangles == 0 {
            s.untessellated += 1;
        }
        s.holes += p.holes;
        s.faces_over_tolerance += p.faces_over_tolerance;
        s.per_part.push(PartStats {
            prototype: i,
            instances: p.instances,
            triangles: p.triangles,
            vertices: p.vertices,
            holes: p.holes,
            faces_over_tolerance: p.faces_over_tolerance,
            params: p
                .params
                .as_ref()
                .and_then(|x| params_from_pb(Some(x)).ok())
                .unwrap_or(proto.params),
        });
    }
    s
}
