//! The store's record types: scene, mesh, counts and export profile. Field order is the format; change it only
//! with a new version number and a decoder for the old one.

use super::codec::{Corrupt, Dec, Enc};
use crate::engine::ExportOptions;
use crate::export::structure::{Merge, StructureOptions};
use crate::hidden::{HiddenMode, HiddenOptions};
use crate::kernel::ShapeSummary;
use crate::lod::{Level, LodChain};
use crate::profile::ExportProfile;
use crate::scene::{BrepKey, Material, Node, PartId, Prototype, Scene, SceneId, Transform};
use crate::stats::MeshCounts;
use crate::tessellation::{Chord, PlanarFaces, TessellationParams};
use crate::uv::UvSettings;
use cadmesh_geometry::mesh::Mesh;
use cadmesh_geometry::uv::{PackingPlan, Plan, UvEdits, UvOptions};

const SCENE_MAGIC: &[u8; 4] = b"CMSC";
const SCENE_V1: u16 = 1;
/// V2: per-prototype UV settings.
const SCENE_V2: u16 = 2;
/// V3: the source's size and the import time.
const SCENE_V3: u16 = 3;
/// V4: per-prototype largest edge and planar-face mode.
const SCENE_V4: u16 = 4;
/// V5: per-prototype and per-node metadata (product data, attributes, layers, validation
/// properties), after everything V4 holds.
const SCENE_V5: u16 = 5;
/// V6: which reader translated the file, after everything V5 holds.
const SCENE_V6: u16 = 6;
const PROFILE_MAGIC: &[u8; 4] = b"CMEP";
const PROFILE_V1: u16 = 1;
const MESH_MAGIC: &[u8; 4] = b"CMME";
const MESH_V1: u16 = 1;
/// V2: lightmap UVs, chart per triangle, atlas resolution.
const MESH_V2: u16 = 2;
/// V3 appends the faces still over the chord tolerance after refinement.
const MESH_V3: u16 = 3;

/// Encodes a scene.
pub fn encode_scene(s: &Scene) -> Vec<u8> {
    let mut e = Enc::record(SCENE_MAGIC, SCENE_V6);
    e.str(&s.id.0);
    e.str(&s.source_name);
    e.f64(s.unit_to_meter);
    e.str(&s.file_unit);
    e.str(&s.codepage);
    e.len(s.materials.len());
    for m in &s.materials {
        e.str(&m.name);
        for c in m.srgba {
            e.f32(c);
        }
    }
    e.len(s.prototypes.len());
    for p in &s.prototypes {
        e.str(&p.id.0);
        e.str(&p.name);
        e.buf.extend_from_slice(&p.brep.0);
        encode_shape(&mut e, &p.shape);
        e.opt_u32(p.material);
        e.len(p.face_materials.len());
        for &m in &p.face_materials {
            e.opt_u32(m);
        }
        encode_params(&mut e, &p.params);
        encode_uv(&mut e, &p.uv);
    }
    e.len(s.nodes.len());
    for n in &s.nodes {
        e.str(&n.name);
        e.str(&n.instance_name);
        e.opt_u32(n.parent);
        for v in n.transform.0 {
            e.f64(v);
        }
        e.opt_u32(n.prototype);
        e.opt_u32(n.material);
    }
    e.len(s.warnings.len());
    for w in &s.warnings {
        e.str(w);
    }
    e.u64(s.source_bytes);
    e.u64(s.imported_at);
    let metadata = s.prototypes.iter().map(|p| &p.metadata);
    for m in metadata.chain(s.nodes.iter().map(|n| &n.metadata)) {
        e.len(m.len());
        for (key, value) in m {
            e.str(key);
            e.str(value);
        }
    }
    e.str(&s.reader);
    e.buf
}

/// Encodes an export profile: its name, levels, hidden-geometry removal, structure, budget.
pub fn encode_profile(p: &ExportProfile) -> Vec<u8> {
    let o = &p.options;
    let mut e = Enc::record(PROFILE_MAGIC, PROFILE_V1);
    e.str(&p.name);
    let levels = o.lods.as_ref().map_or(&[][..], |c| c.after_lod0());
    e.len(levels.len());
    for level in levels {
        match *level {
            Level::Factor(f) => {
                e.u8(0);
                e.f64(f);
            }
            Level::Triangles(t) => {
                e.u8(1);
                e.u64(t);
            }
            // Only the engine makes these, while exporting; never saved.
            Level::Relative(r) => {
                e.u8(2);
                e.f64(r);
            }
        }
    }
    e.u8(match o.hidden.mode {
        HiddenMode::Off => 0,
        HiddenMode::Parts => 1,
        HiddenMode::Faces => 2,
    });
    e.u8(u8::from(o.hidden.tag_only));
    e.u32(o.hidden.directions);
    e.u32(o.hidden.rays_across);
    e.u8(match o.structure.merge {
        Merge::Off => 0,
        Merge::ByMaterial => 1,
        Merge::All => 2,
    });
    e.u32(o.structure.merge_depth);
    e.u8(u8::from(o.structure.flatten));
    e.u8(u8::from(o.structure.split_by_face_colour));
    e.u64(o.target_triangles.unwrap_or(0));
    e.buf
}

/// Decodes an export profile.
pub fn decode_profile(buf: &[u8]) -> Result<ExportProfile, Corrupt> {
    let (mut d, version) = Dec::record(buf, PROFILE_MAGIC, "export profile")?;
    if version != PROFILE_V1 {
        return Err(d.corrupt(format!("unknown version {version}")));
    }
    let name = d.str()?;
    let count = d.len(9)?;
    let (mut factors, mut triangles) = (Vec::new(), Vec::new());
    for _ in 0..count {
        match d.u8()? {
            0 => factors.push(d.f64()?),
            1 => triangles.push(d.u64()?),
            2 => {
                d.f64()?;
            }
            k => return Err(d.corrupt(format!("unknown level kind {k}"))),
        }
    }
    let lods = match (factors.is_empty(), triangles.is_empty()) {
        (true, true) => None,
        (false, true) => {
            Some(LodChain::from_factors(factors).map_err(|e| d.corrupt(e.to_string()))?)
        }
        (true, false) => {
            Some(LodChain::from_triangles(triangles).map_err(|e| d.corrupt(e.to_string()))?)
        }
        (false, false) => return Err(d.corrupt("levels both as factors and as counts")),
    };
    let mode = match d.u8()? {
        0 => HiddenMode::Off,
        1 => HiddenMode::Parts,
        2 => HiddenMode::Faces,
        k => return Err(d.corrupt(format!("unknown hidden mode {k}"))),
    };
    let hidden = HiddenOptions {
        mode,
        tag_only: d.u8()? != 0,
        directions: d.u32()?,
        rays_across: d.u32()?,
    };
    let merge = match d.u8()? {
        0 => Merge::Off,
        1 => Merge::ByMaterial,
        2 => Merge::All,
        k => return Err(d.corrupt(format!("unknown merge mode {k}"))),
    };
    let structure = StructureOptions {
        merge,
        merge_depth: d.u32()?,
        flatten: d.u8()? != 0,
        split_by_face_colour: d.u8()? != 0,
    };
    let target = d.u64()?;
    d.finish()?;
    Ok(ExportProfile {
        name,
        options: ExportOptions {
            lods,
            hidden,
            structure,
            target_triangles: (target > 0).then_some(target),
        },
    })
}

/// Decodes a scene.
pub fn decode_scene(buf: &[u8]) -> Result<Scene, Corrupt> {
    let (mut d, version) = Dec::record(buf, SCENE_MAGIC, "scene")?;
    if !(SCENE_V1..=SCENE_V6).contains(&version) {
        return Err(d.corrupt(format!("unknown version {version}")));
    }
    let id = SceneId(d.str()?);
    let source_name = d.str()?;
    let unit_to_meter = d.f64()?;
    let file_unit = d.str()?;
    let codepage = d.str()?;
    let mut materials = Vec::new();
    for _ in 0..d.len(20)? {
        let name = d.str()?;
        let srgba = [d.f32()?, d.f32()?, d.f32()?, d.f32()?];
        materials.push(Material { name, srgba });
    }
    let mut prototypes = Vec::new();
    for _ in 0..d.len(100)? {
        let id = PartId(d.str()?);
        let name = d.str()?;
        let mut key = [0u8; 32];
        for b in key.iter_mut() {
            *b = d.u8()?;
        }
        let shape = decode_shape(&mut d)?;
        let material = d.opt_u32()?;
        let mut face_materials = Vec::new();
        for _ in 0..d.len(4)? {
            face_materials.push(d.opt_u32()?);
        }
        let params = decode_params(&mut d, version)?;
        let uv = if version >= SCENE_V2 {
            decode_uv(&mut d)?
        } else {
            UvSettings::default()
        };
        prototypes.push(Prototype {
            id,
            name,
            brep: BrepKey(key),
            shape,
            material,
            face_materials,
            params,
            uv,
            metadata: Vec::new(),
        });
    }
    let mut nodes = Vec::new();
    for _ in 0..d.len(116)? {
        let name = d.str()?;
        let instance_name = d.str()?;
        let parent = d.opt_u32()?;
        let mut m = [0.0; 12];
        for v in m.iter_mut() {
            *v = d.f64()?;
        }
        let prototype = d.opt_u32()?;
        let material = d.opt_u32()?;
        nodes.push(Node {
            name,
            instance_name,
            parent,
            transform: Transform(m),
            prototype,
            material,
            metadata: Vec::new(),
        });
    }
    let mut warnings = Vec::new();
    for _ in 0..d.len(4)? {
        warnings.push(d.str()?);
    }
    let (source_bytes, imported_at) = if version >= SCENE_V3 {
        (d.u64()?, d.u64()?)
    } else {
        (0, 0)
    };
    if version >= SCENE_V5 {
        let metadata = prototypes.iter_mut().map(|p| &mut p.metadata);
        for m in metadata.chain(nodes.iter_mut().map(|n| &mut n.metadata)) {
            for _ in 0..d.len(8)? {
                let key = d.str()?;
                let value = d.str()?;
                m.push((key, value));
            }
        }
    }
    let reader = if version >= SCENE_V6 {
        d.str()?
    } else {
        String::new()
    };
    d.finish()?;
    // Indices are checked here so that nothing downstream can index out of bounds.
    let (n_nodes, n_protos, n_materials) = (nodes.len(), prototypes.len(), materials.len());
    let bad = |what: &str| Corrupt {
        what: "scene",
        detail: format!("{what} out of range"),
    };
    for (i, n) in nodes.iter().enumerate() {
        if n.parent.is_some_and(|p| p as usize >= i.min(n_nodes)) {
            return Err(bad("node parent"));
        }
        if n.prototype.is_some_and(|p| p as usize >= n_protos) {
            return Err(bad("node prototype"));
        }
        if n.material.is_some_and(|m| m as usize >= n_materials) {
            return Err(bad("node material"));
        }
    }
    for p in &prototypes {
        if p.material.is_some_and(|m| m as usize >= n_materials)
            || p.face_materials
                .iter()
                .flatten()
                .any(|&m| m as usize >= n_materials)
        {
            return Err(bad("part material"));
        }
    }
    Ok(Scene {
        id,
        source_name,
        unit_to_meter,
        file_unit,
        codepage,
        nodes,
        prototypes,
        materials,
        warnings,
        source_bytes,
        imported_at,
        reader,
    })
}

fn encode_shape(e: &mut Enc, s: &ShapeSummary) {
    for n in s.surface_types {
        e.u32(n);
    }
    e.u32(s.solids);
    e.u32(s.shells);
    e.u32(s.edges);
    e.f64(s.area);
    e.f64(s.curved_area);
    e.f64(s.volume);
    for v in s.moments.iter().chain(&s.bbox) {
        e.f64(*v);
    }
}

fn decode_shape(d: &mut Dec<'_>) -> Result<ShapeSummary, Corrupt> {
    let mut s = ShapeSummary::default();
    for n in s.surface_types.iter_mut() {
        *n = d.u32()?;
    }
    s.solids = d.u32()?;
    s.shells = d.u32()?;
    s.edges = d.u32()?;
    s.area = d.f64()?;
    s.curved_area = d.f64()?;
    s.volume = d.f64()?;
    for v in s.moments.iter_mut().chain(s.bbox.iter_mut()) {
        *v = d.f64()?;
    }
    Ok(s)
}

fn encode_uv(e: &mut Enc, u: &UvSettings) {
    e.u8(u.enabled as u8);
    let o = &u.options;
    e.f64(o.max_stretch);
    e.f64(o.smooth_angle_deg);
    e.u32(o.resolution);
    e.u32(o.padding);
    e.f64(o.texels_per_unit.unwrap_or(0.0));
    let (r, p) = o.lightmap.unwrap_or((0, 0));
    e.u32(r);
    e.u32(p);
    e.len(u.edits.merges.len());
    for g in &u.edits.merges {
        e.len(g.len());
        g.iter().for_each(|&f| e.u32(f));
    }
    e.len(u.edits.isolated.len());
    u.edits.isolated.iter().for_each(|&f| e.u32(f));
}

fn decode_uv(d: &mut Dec<'_>) -> Result<UvSettings, Corrupt> {
    let enabled = d.u8()? != 0;
    let max_stretch = d.f64()?;
    let smooth_angle_deg = d.f64()?;
    let resolution = d.u32()?;
    let padding = d.u32()?;
    let density = d.f64()?;
    let (r, p) = (d.u32()?, d.u32()?);
    let mut merges = Vec::new();
    for _ in 0..d.len(4)? {
        let mut g = Vec::new();
        for _ in 0..d.len(4)? {
            g.push(d.u32()?);
        }
        merges.push(g);
    }
    let mut isolated = Vec::new();
    for _ in 0..d.len(4)? {
        isolated.push(d.u32()?);
    }
    let settings = UvSettings {
        enabled,
        options: UvOptions {
            max_stretch,
            smooth_angle_deg,
            resolution,
            padding,
            texels_per_unit: (density > 0.0).then_some(density),
            lightmap: (r > 0).then_some((r, p)),
        },
        edits: UvEdits { merges, isolated },
    };
    settings
        .options
        .validate()
        .map_err(|e| d.corrupt(format!("UV settings: {e}")))?;
    Ok(settings)
}

fn encode_params(e: &mut Enc, p: &TessellationParams) {
    match p.chord {
        Chord::Relative(r) => {
            e.u8(0);
            e.f64(r);
        }
        Chord::Absolute(a) => {
            e.u8(1);
            e.f64(a);
        }
    }
    e.f64(p.angle_deg);
    e.f64(p.min_edge);
    e.f64(p.max_edge);
    e.u8(match p.planar {
        PlanarFaces::Mesher => 0,
        PlanarFaces::Minimal => 1,
    });
}

/// `version` is the scene record's: before V4 there was no largest edge or planar mode.
fn decode_params(d: &mut Dec<'_>, version: u16) -> Result<TessellationParams, Corrupt> {
    let chord = match d.u8()? {
        0 => Chord::Relative(d.f64()?),
        1 => Chord::Absolute(d.f64()?),
        other => return Err(d.corrupt(format!("unknown chord kind {other}"))),
    };
    let (angle_deg, min_edge) = (d.f64()?, d.f64()?);
    let (max_edge, planar) = if version >= SCENE_V4 {
        let max_edge = d.f64()?;
        let planar = match d.u8()? {
            0 => PlanarFaces::Mesher,
            1 => PlanarFaces::Minimal,
            other => return Err(d.corrupt(format!("unknown planar-face mode {other}"))),
        };
        (max_edge, planar)
    } else {
        (0.0, PlanarFaces::Mesher)
    };
    Ok(TessellationParams {
        chord,
        angle_deg,
        min_edge,
        max_edge,
        planar,
    })
}

/// Encodes a mesh.
pub fn encode_mesh(m: &Mesh) -> Vec<u8> {
    let mut e = Enc::record(MESH_MAGIC, MESH_V3);
    e.u32(m.face_count);
    e.u32(m.failed_faces);
    e.len(m.points.len());
    for p in &m.points {
        p.iter().for_each(|&v| e.f32(v));
    }
    e.len(m.vertex_points.len());
    for (&p, n) in m.vertex_points.iter().zip(&m.normals) {
        e.u32(p);
        n.iter().for_each(|&v| e.f32(v));
    }
    match &m.uvs {
        Some(uvs) => {
            e.u8(1);
            for uv in uvs {
                uv.iter().for_each(|&v| e.f32(v));
            }
        }
        None => e.u8(0),
    }
    e.len(m.triangles.len());
    for (t, &f) in m.triangles.iter().zip(&m.triangle_faces) {
        t.iter().for_each(|&v| e.u32(v));
        e.u32(f);
    }
    match &m.lightmap_uvs {
        Some(uvs) => {
            e.u8(1);
            for uv in uvs {
                uv.iter().for_each(|&v| e.f32(v));
            }
        }
        None => e.u8(0),
    }
    match &m.triangle_charts {
        Some(charts) => {
            e.u8(1);
            charts.iter().for_each(|&c| e.u32(c));
        }
        None => e.u8(0),
    }
    e.u32(m.uv_resolution);
    e.u32(m.faces_over_tolerance);
    e.buf
}

/// Decodes a mesh, checking that every index is in range.
pub fn decode_mesh(buf: &[u8]) -> Result<Mesh, Corrupt> {
    let (mut d, version) = Dec::record(buf, MESH_MAGIC, "mesh")?;
    if !(MESH_V1..=MESH_V3).contains(&version) {
        return Err(d.corrupt(format!("unknown version {version}")));
    }
    let face_count = d.u32()?;
    let failed_faces = d.u32()?;
    let n = d.len(12)?;
    let mut points = Vec::with_capacity(n);
    for _ in 0..n {
        points.push([d.f32()?, d.f32()?, d.f32()?]);
    }
    let n = d.len(16)?;
    let mut vertex_points = Vec::with_capacity(n);
    let mut normals = Vec::with_capacity(n);
    for _ in 0..n {
        let p = d.u32()?;
        if p as usize >= points.len() {
            return Err(d.corrupt("vertex point out of range"));
        }
        vertex_points.push(p);
        normals.push([d.f32()?, d.f32()?, d.f32()?]);
    }
    let uvs = match d.u8()? {
        0 => None,
        _ => {
            let mut uvs = Vec::with_capacity(n);
            for _ in 0..n {
                uvs.push([d.f32()?, d.f32()?]);
            }
            Some(uvs)
        }
    };
    let t = d.len(16)?;
    let mut triangles = Vec::with_capacity(t);
    let mut triangle_faces = Vec::with_capacity(t);
    for _ in 0..t {
        let tri = [d.u32()?, d.u32()?, d.u32()?];
        if tri.iter().any(|&v| v as usize >= vertex_points.len()) {
            return Err(d.corrupt("triangle vertex out of range"));
        }
        triangles.push(tri);
        triangle_faces.push(d.u32()?);
    }
    let (mut lightmap_uvs, mut triangle_charts, mut uv_resolution) = (None, None, 0);
    if version >= MESH_V2 {
        if d.u8()? != 0 {
            let mut uvs = Vec::with_capacity(n);
            for _ in 0..n {
                uvs.push([d.f32()?, d.f32()?]);
            }
            lightmap_uvs = Some(uvs);
        }
        if d.u8()? != 0 {
            let mut charts = Vec::with_capacity(t);
            for _ in 0..t {
                charts.push(d.u32()?);
            }
            triangle_charts = Some(charts);
        }
        uv_resolution = d.u32()?;
    }
    let faces_over_tolerance = if version >= MESH_V3 { d.u32()? } else { 0 };
    d.finish()?;
    Ok(Mesh {
        points,
        vertex_points,
        normals,
        uvs,
        lightmap_uvs,
        triangle_charts,
        uv_resolution,
        triangles,
        triangle_faces,
        face_count,
        failed_faces,
        faces_over_tolerance,
    })
}

const COUNTS_MAGIC: &[u8; 4] = b"CMMC";
const COUNTS_V1: u16 = 1;
/// V2 appends the holes and the faces over the chord tolerance.
const COUNTS_V2: u16 = 2;

/// Encodes a mesh's counts (the `mesh_counts` record beside each mesh).
pub fn encode_counts(c: &MeshCounts) -> Vec<u8> {
    let mut e = Enc::record(COUNTS_MAGIC, COUNTS_V2);
    e.u64(c.triangles);
    e.u64(c.vertices);
    e.u32(c.holes);
    e.u32(c.faces_over_tolerance);
    e.buf
}

/// Decodes a mesh's counts.
pub fn decode_counts(buf: &[u8]) -> Result<MeshCounts, Corrupt> {
    let (mut d, version) = Dec::record(buf, COUNTS_MAGIC, "mesh counts")?;
    if !(COUNTS_V1..=COUNTS_V2).contains(&version) {
        return Err(d.corrupt(format!("unknown version {version}")));
    }
    let (triangles, vertices) = (d.u64()?, d.u64()?);
    // V1 records sit beside meshes of an older MESH_REVISION, never looked up now; read as
    // without holes.
    let (holes, faces_over_tolerance) = if version >= COUNTS_V2 {
        (d.u32()?, d.u32()?)
    } else {
        (0, 0)
    };
    let counts = MeshCounts {
        triangles,
        vertices,
        holes,
        faces_over_tolerance,
    };
    d.finish()?;
    Ok(counts)
}

const PLAN_MAGIC: &[u8; 4] = b"CMUP";
/// v1: the merges; v2 adds how the charts were packed (cut rounds, the density found).
const PLAN_V1: u16 = 1;
const PLAN_V2: u16 = 2;

/// Encodes a chart plan: the merges an unwrap made, in order, each as two B-rep faces, and
/// how it packed the charts.
pub fn encode_plan(plan: &Plan) -> Vec<u8> {
    let mut e = Enc::record(PLAN_MAGIC, PLAN_V2);
    e.u32(plan.merges.len() as u32);
    for [a, b] in &plan.merges {
        e.u32(*a);
        e.u32(*b);
    }
    match plan.packing {
        Some(p) => {
            e.u8(1);
            e.u32(p.cut_rounds);
            e.f64(p.texels_per_unit);
        }
        None => e.u8(0),
    }
    e.buf
}

/// Decodes a chart plan (a v1 record has no packing).
pub fn decode_plan(buf: &[u8]) -> Result<Plan, Corrupt> {
    let (mut d, version) = Dec::record(buf, PLAN_MAGIC, "chart plan")?;
    if version != PLAN_V1 && version != PLAN_V2 {
        return Err(d.corrupt(format!("unknown version {version}")));
    }
    let n = d.len(8)?;
    let mut merges = Vec::with_capacity(n);
    for _ in 0..n {
        merges.push([d.u32()?, d.u32()?]);
    }
    let packed = if version == PLAN_V2 { d.u8()? } else { 0 };
    let packing = match packed {
        0 => None,
        1 => Some(PackingPlan {
            cut_rounds: d.u32()?,
            texels_per_unit: d.f64()?,
        }),
        other => return Err(d.corrupt(format!("unknown packing flag {other}"))),
    };
    d.finish()?;
    Ok(Plan { merges, packing })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_plan_keeps_its_packing_and_a_v1_plan_reads_without_one() {
        let plan = Plan {
            merges: vec![[3, 7], [7, 9]],
            packing: Some(PackingPlan {
                cut_rounds: 3,
                texels_per_unit: 41.25,
            }),
        };
        assert_eq!(decode_plan(&encode_plan(&plan)).unwrap(), plan);
        let mut v1 = Enc::record(PLAN_MAGIC, PLAN_V1);
        v1.u32(1);
        v1.u32(3);
        v1.u32(7);
        let read = decode_plan(&v1.buf).unwrap();
        assert_eq!(read.merges, [[3, 7]]);
        assert_eq!(read.packing, None);
    }
}
