//! FBX 7.4 binary writer (through fbxcel's low-level writer).
//!
//! Centimetres, Y-up, `UnitScaleFactor` 1 (see [`super`]). The object graph is the one Blender,
//! Unity and Unreal read: a `Model` per node (type `Mesh` for parts, `Null` for assemblies, each
//! with its `NodeAttribute` or `Geometry`), one `Geometry` per prototype connected to every
//! `Model` that shows it, and `Material`s connected to each `Model` in slot order (so instances
//! may differ in colour while sharing geometry). Normals are per polygon vertex; materials per
//! polygon; UVs, when the mesh has them, per polygon vertex through an index.
//!
//! Transforms are `Lcl Translation`, `Lcl Rotation` (degrees, Euler XYZ: X applied first) and
//! `Lcl Scaling` (-1 on X for a mirrored placement).

use super::{ExportError, ExportScene, OutMesh, OutNode};
use crate::scene::Transform;
use cadmesh_geometry::mesh::Mesh;
use fbxcel::low::v7400::ArrayAttributeEncoding;
use fbxcel::low::FbxVersion;
use fbxcel::writer::v7400::binary::{FbxFooter, Writer};
use std::io::{Seek, Write};

// The FBX SDK checks the file id and footer against the creation time; these three values are
// a consistent set (the fixed time that Blender's exporter also writes).
const FILE_ID: [u8; 16] = [
    0x28, 0xb3, 0x2a, 0xeb, 0xb6, 0x24, 0xcc, 0xc2, 0xbf, 0xc8, 0xb0, 0x2a, 0xa9, 0x2b, 0xfc, 0xf1,
];
const CREATION_TIME: &str = "1970-01-01 10:00:00:000";
const FOOTER_ID: [u8; 16] = [
    0xfa, 0xbc, 0xab, 0x09, 0xd0, 0xc8, 0xd4, 0x66, 0xb1, 0x76, 0xfb, 0x83, 0x1c, 0xf7, 0x26, 0x7e,
];

type W<S> = Writer<S>;

/// fbxcel's error as ours: its I/O failures (a full disk) and size limit keep their kind;
/// the rest are the writer refusing a node we built wrong. (fbxcel's error is not `Send`, so it
/// cannot travel as it is.)
fn err(e: fbxcel::writer::v7400::binary::Error) -> ExportError {
    use fbxcel::writer::v7400::binary::Error as Fbx;
    match e {
        Fbx::Io(e) => ExportError::Io(e),
        Fbx::FileTooLarge(n) => ExportError::TooLarge(format!(
            "the FBX file would be over {n} bytes, more than FBX 7.4 can address"
        )),
        other => ExportError::Fbx(other.to_string()),
    }
}

/// The kinds of FBX object, each with its own id range.
#[derive(Clone, Copy)]
enum ObjectKind {
    Geometry = 1,
    Model = 2,
    NodeAttribute = 3,
    Material = 4,
}

/// The id of the `index`-th object of `kind`: the kind in the bits above 2^40, the index
/// below, so ids of different kinds never meet (an index would need a trillion objects to
/// reach the next kind) and none is 0, the scene root's.
fn object_id(kind: ObjectKind, index: usize) -> i64 {
    ((kind as i64) << 40) | (index as i64 & ((1 << 40) - 1))
}

/// Writes `scene` (resolved with centimetres as output unit) as FBX 7.4 binary to `out`.
pub fn write_fbx<S: Write + Seek>(scene: &ExportScene, out: S) -> Result<(), ExportError> {
    let mut w = Writer::new(out, FbxVersion::V7_4).map_err(err)?;
    header(&mut w)?;
    global_settings(&mut w)?;
    documents(&mut w)?;
    node0(&mut w, "References", |_| Ok(()))?;

    // Object ids: stable per position, so the same scene writes the same file. Geometries are
    // numbered mesh by mesh, level by level; the models of levels (`<node>_LOD<k>`) after the
    // scene's nodes, and a LodGroup's attribute takes its node's number.
    let mut first_geometry = Vec::with_capacity(scene.meshes.len());
    let mut geometries = 0;
    for m in &scene.meshes {
        first_geometry.push(geometries);
        geometries += 1 + m.lods.len();
    }
    let geometry_id =
        |m: usize, level: usize| object_id(ObjectKind::Geometry, first_geometry[m] + level);
    let model_id = |n: usize| object_id(ObjectKind::Model, n);
    let attribute_id = |n: usize| object_id(ObjectKind::NodeAttribute, n);
    let material_id = |m: usize| object_id(ObjectKind::Material, m);
    let lod_group = |n: &OutNode| -> Option<&OutMesh> {
        let (m, _) = n.mesh.as_ref()?;
        let out = &scene.meshes[*m];
        (!out.lods.is_empty()).then_some(out)
    };
    // Per node with levels: the model number of its LOD0.
    let mut level_models = vec![None; scene.nodes.len()];
    let mut next_model = scene.nodes.len();
    for (i, n) in scene.nodes.iter().enumerate() {
        if let Some(out) = lod_group(n) {
            level_models[i] = Some(next_model);
            next_model += 1 + out.lods.len();
        }
    }
    let groups = level_models.iter().flatten().count();
    let null_nodes = scene.nodes.iter().filter(|n| n.mesh.is_none()).count();

    definitions(
        &mut w,
        &[
            ("GlobalSettings", 1),
            ("Model", next_model),
            ("Geometry", geometries),
            ("Material", scene.materials.len()),
            ("NodeAttribute", null_nodes + groups),
        ],
    )?;

    node0(&mut w, "Objects", |w| {
        for (i, m) in scene.meshes.iter().enumerate() {
            geometry(
                w,
                geometry_id(i, 0),
                &m.name,
                &m.mesh,
                &m.triangle_slots,
                scene.scale,
            )?;
            for (k, level) in m.lods.iter().enumerate() {
                let name = format!("{}_LOD{}", m.name, k + 1);
                geometry(
                    w,
                    geometry_id(i, k + 1),
                    &name,
                    &level.mesh,
                    &level.triangle_slots,
                    scene.scale,
                )?;
            }
        }
        for (i, m) in scene.materials.iter().enumerate() {
            material(w, material_id(i), &m.name, m.linear)?;
        }
        for (i, n) in scene.nodes.iter().enumerate() {
            if let (Some(out), Some(first)) = (lod_group(n), level_models[i]) {
                lod_group_attribute(w, attribute_id(i), &n.name, &out.screen_coverage)?;
                model(w, model_id(i), &ModelOf::node(n), false, &n.transform)?;
                for k in 0..=out.lods.len() {
                    let level = ModelOf {
                        name: &format!("{}_LOD{k}", n.name),
                        hidden: false,
                        metadata: &[],
                    };
                    model(w, model_id(first + k), &level, true, &Transform::IDENTITY)?;
                }
                continue;
            }
            if n.mesh.is_none() {
                let mut a = w.new_node("NodeAttribute").map_err(err)?;
                a.append_i64(attribute_id(i)).map_err(err)?;
                a.append_string_direct(&object_name(&n.name, "NodeAttribute"))
                    .map_err(err)?;
                a.append_string_direct("Null").map_err(err)?;
                leaf_str(w, "TypeFlags", "Null")?;
                w.close_node().map_err(err)?;
            }
            model(
                w,
                model_id(i),
                &ModelOf::node(n),
                n.mesh.is_some(),
                &n.transform,
            )?;
        }
        Ok(())
    })?;

    node0(&mut w, "Connections", |w| {
        for (i, n) in scene.nodes.iter().enumerate() {
            let parent = n.parent.map_or(0, model_id);
            connect(w, model_id(i), parent)?;
            match (&n.mesh, level_models[i]) {
                (Some((m, materials)), Some(first)) => {
                    connect(w, attribute_id(i), model_id(i))?;
                    for k in 0..=scene.meshes[*m].lods.len() {
                        let level = model_id(first + k);
                        connect(w, level, model_id(i))?;
                        connect(w, geometry_id(*m, k), level)?;
                        for &mat in materials {
                            connect(w, material_id(mat), level)?;
                        }
                    }
                }
                (Some((m, materials)), None) => {
                    connect(w, geometry_id(*m, 0), model_id(i))?;
                    for &mat in materials {
                        connect(w, material_id(mat), model_id(i))?;
                    }
                }
                (None, _) => connect(w, attribute_id(i), model_id(i))?,
            }
        }
        Ok(())
    })?;

    let footer = FbxFooter {
        unknown1: Some(&FOOTER_ID),
        ..Default::default()
    };
    w.finalize_and_flush(&footer).map_err(err)?;
    Ok(())
}

/// A LodGroup attribute, as Maya and the FBX SDK write it: the thresholds are screen
/// percentages (`ThresholdsUsedAsPercentage`), `Level<k>` the share of the screen below which
/// level k + 1 takes over: the smallest coverage of level k, `screen_coverage[k]`, × 100
/// (Unreal's screen size in percent).
fn lod_group_attribute<S: Write + Seek>(
    w: &mut W<S>,
    id: i64,
    name: &str,
    screen_coverage: &[f64],
) -> Result<(), ExportError> {
    let mut a = w.new_node("NodeAttribute").map_err(err)?;
    a.append_i64(id).map_err(err)?;
    a.append_string_direct(&object_name(name, "NodeAttribute"))
        .map_err(err)?;
    a.append_string_direct("LodGroup").map_err(err)?;
    node0(w, "Properties70", |w| {
        prop(w, "MinMaxDistance", "bool", "", "", Prop::Int(0))?;
        prop(w, "WorldSpace", "bool", "", "", Prop::Int(0))?;
        prop(
            w,
            "ThresholdsUsedAsPercentage",
            "bool",
            "",
            "",
            Prop::Int(1),
        )?;
        let levels = screen_coverage.len();
        for (k, coverage) in screen_coverage
            .iter()
            .take(levels.saturating_sub(1))
            .enumerate()
        {
            let percent = coverage * 100.0;
            prop(
                w,
                &format!("Thresholds|Level{k}"),
                "Distance",
                "",
                "",
                Prop::Double(percent),
            )?;
        }
        for k in 0..levels {
            prop(
                w,
                &format!("DisplayLevels|Level{k}"),
                "enum",
                "",
                "",
                Prop::Int(0),
            )?;
        }
        Ok(())
    })?;
    leaf_str(w, "TypeFlags", "LodGroup")?;
    w.close_node().map_err(err)
}

/// "Name\0\x01Class": how FBX binary spells an object's name and class in one string.
fn object_name(name: &str, class: &str) -> String {
    // A NUL inside a name would cut it; CAD names do not need one.
    let clean: String = name.chars().filter(|&c| c != '\0').collect();
    format!("{clean}\u{0}\u{1}{class}")
}

fn node0<S: Write + Seek>(
    w: &mut W<S>,
    name: &str,
    body: impl FnOnce(&mut W<S>) -> Result<(), ExportError>,
) -> Result<(), ExportError> {
    w.new_node(name).map_err(err)?;
    body(w)?;
    w.close_node().map_err(err)
}

fn leaf_i32<S: Write + Seek>(w: &mut W<S>, name: &str, v: i32) -> Result<(), ExportError> {
    w.new_node(name).map_err(err)?.append_i32(v).map_err(err)?;
    w.close_node().map_err(err)
}

fn leaf_str<S: Write + Seek>(w: &mut W<S>, name: &str, v: &str) -> Result<(), ExportError> {
    w.new_node(name)
        .map_err(err)?
        .append_string_direct(v)
        .map_err(err)?;
    w.close_node().map_err(err)
}

/// One `P:` entry of a `Properties70` block.
enum Prop<'a> {
    Int(i32),
    Double(f64),
    Vec3([f64; 3]),
    Str(&'a str),
    Time(i64),
}

fn prop<S: Write + Seek>(
    w: &mut W<S>,
    name: &str,
    ty: &str,
    label: &str,
    flags: &str,
    v: Prop<'_>,
) -> Result<(), ExportError> {
    let mut a = w.new_node("P").map_err(err)?;
    for s in [name, ty, label, flags] {
        a.append_string_direct(s).map_err(err)?;
    }
    match v {
        Prop::Int(i) => a.append_i32(i).map_err(err)?,
        Prop::Double(d) => a.append_f64(d).map_err(err)?,
        Prop::Vec3(v) => {
            for c in v {
                a.append_f64(c).map_err(err)?;
            }
        }
        Prop::Str(s) => a.append_string_direct(s).map_err(err)?,
        Prop::Time(t) => a.append_i64(t).map_err(err)?,
    }
    w.close_node().map_err(err)
}

fn header<S: Write + Seek>(w: &mut W<S>) -> Result<(), ExportError> {
    node0(w, "FBXHeaderExtension", |w| {
        leaf_i32(w, "FBXHeaderVersion", 1003)?;
        leaf_i32(w, "FBXVersion", 7400)?;
        leaf_i32(w, "EncryptionType", 0)?;
        node0(w, "CreationTimeStamp", |w| {
            for (k, v) in [
                ("Version", 1000),
                ("Year", 1970),
                ("Month", 1),
                ("Day", 1),
                ("Hour", 10),
                ("Minute", 0),
                ("Second", 0),
                ("Millisecond", 0),
            ] {
                leaf_i32(w, k, v)?;
            }
            Ok(())
        })?;
        leaf_str(w, "Creator", concat!("cadmesh ", env!("CARGO_PKG_VERSION")))
    })?;
    w.new_node("FileId")
        .map_err(err)?
        .append_binary_direct(&FILE_ID)
        .map_err(err)?;
    w.close_node().map_err(err)?;
    leaf_str(w, "CreationTime", CREATION_TIME)?;
    leaf_str(w, "Creator", concat!("cadmesh ", env!("CARGO_PKG_VERSION")))
}

fn global_settings<S: Write + Seek>(w: &mut W<S>) -> Result<(), ExportError> {
    node0(w, "GlobalSettings", |w| {
        leaf_i32(w, "Version", 1000)?;
        node0(w, "Properties70", |w| {
            // Y up, Z front (parity odd), X right: the right-handed Y-up frame.
            for (name, v) in [
                ("UpAxis", 1),
                ("UpAxisSign", 1),
                ("FrontAxis", 2),
                ("FrontAxisSign", 1),
                ("CoordAxis", 0),
                ("CoordAxisSign", 1),
                ("OriginalUpAxis", 1),
                ("OriginalUpAxisSign", 1),
            ] {
                prop(w, name, "int", "Integer", "", Prop::Int(v))?;
            }
            // Centimetres per file unit.
            prop(
                w,
                "UnitScaleFactor",
                "double",
                "Number",
                "",
                Prop::Double(1.0),
            )?;
            prop(
                w,
                "OriginalUnitScaleFactor",
                "double",
                "Number",
                "",
                Prop::Double(1.0),
            )?;
            prop(
                w,
                "AmbientColor",
                "ColorRGB",
                "Color",
                "",
                Prop::Vec3([0.0; 3]),
            )?;
            prop(
                w,
                "DefaultCamera",
                "KString",
                "",
                "",
                Prop::Str("Producer Perspective"),
            )?;
            prop(w, "TimeMode", "enum", "", "", Prop::Int(11))?;
            prop(w, "TimeSpanStart", "KTime", "Time", "", Prop::Time(0))?;
            prop(
                w,
                "TimeSpanStop",
                "KTime",
                "Time",
                "",
                Prop::Time(46_186_158_000),
            )?;
            prop(
                w,
                "CustomFrameRate",
                "double",
                "Number",
                "",
                Prop::Double(-1.0),
            )
        })
    })
}

fn documents<S: Write + Seek>(w: &mut W<S>) -> Result<(), ExportError> {
    node0(w, "Documents", |w| {
        leaf_i32(w, "Count", 1)?;
        let mut a = w.new_node("Document").map_err(err)?;
        a.append_i64(9_999).map_err(err)?;
        a.append_string_direct("").map_err(err)?;
        a.append_string_direct("Scene").map_err(err)?;
        node0(w, "Properties70", |w| {
            prop(w, "SourceObject", "object", "", "", Prop::Str(""))?;
            prop(w, "ActiveAnimStackName", "KString", "", "", Prop::Str(""))
        })?;
        w.new_node("RootNode")
            .map_err(err)?
            .append_i64(0)
            .map_err(err)?;
        w.close_node().map_err(err)?;
        w.close_node().map_err(err)
    })
}

fn definitions<S: Write + Seek>(w: &mut W<S>, types: &[(&str, usize)]) -> Result<(), ExportError> {
    node0(w, "Definitions", |w| {
        leaf_i32(w, "Version", 100)?;
        let used: Vec<_> = types.iter().filter(|(_, n)| *n > 0).collect();
        leaf_i32(w, "Count", used.iter().map(|(_, n)| *n as i32).sum())?;
        for (ty, n) in used {
            w.new_node("ObjectType")
                .map_err(err)?
                .append_string_direct(ty)
                .map_err(err)?;
            leaf_i32(w, "Count", *n as i32)?;
            w.close_node().map_err(err)?;
        }
        Ok(())
    })
}

fn connect<S: Write + Seek>(w: &mut W<S>, child: i64, parent: i64) -> Result<(), ExportError> {
    let mut a = w.new_node("C").map_err(err)?;
    a.append_string_direct("OO").map_err(err)?;
    a.append_i64(child).map_err(err)?;
    a.append_i64(parent).map_err(err)?;
    w.close_node().map_err(err)
}

fn geometry<S: Write + Seek>(
    w: &mut W<S>,
    id: i64,
    name: &str,
    mesh: &Mesh,
    triangle_slots: &[u32],
    scale: f64,
) -> Result<(), ExportError> {
    let zlib = Some(ArrayAttributeEncoding::Zlib);
    let mut a = w.new_node("Geometry").map_err(err)?;
    a.append_i64(id).map_err(err)?;
    a.append_string_direct(&object_name(name, "Geometry"))
        .map_err(err)?;
    a.append_string_direct("Mesh").map_err(err)?;
    node0(w, "Properties70", |_| Ok(()))?;
    leaf_i32(w, "GeometryVersion", 124)?;

    w.new_node("Vertices")
        .map_err(err)?
        .append_arr_f64_from_iter(
            zlib,
            mesh.points.iter().flatten().map(|&c| c as f64 * scale),
        )
        .map_err(err)?;
    w.close_node().map_err(err)?;
    // A polygon's last index is stored as its bitwise complement.
    let polygon_vertices = mesh.triangles.iter().flat_map(|t| {
        let p = t.map(|v| mesh.vertex_points[v as usize] as i32);
        [p[0], p[1], !p[2]]
    });
    w.new_node("PolygonVertexIndex")
        .map_err(err)?
        .append_arr_i32_from_iter(zlib, polygon_vertices)
        .map_err(err)?;
    w.close_node().map_err(err)?;

    let mut a = w.new_node("LayerElementNormal").map_err(err)?;
    a.append_i32(0).map_err(err)?;
    leaf_i32(w, "Version", 101)?;
    leaf_str(w, "Name", "")?;
    leaf_str(w, "MappingInformationType", "ByPolygonVertex")?;
    leaf_str(w, "ReferenceInformationType", "Direct")?;
    let normals = mesh.triangles.iter().flat_map(|t| {
        t.iter()
            .flat_map(|&v| mesh.normals[v as usize].map(f64::from))
    });
    w.new_node("Normals")
        .map_err(err)?
        .append_arr_f64_from_iter(zlib, normals)
        .map_err(err)?;
    w.close_node().map_err(err)?;
    w.close_node().map_err(err)?;

    if let Some(uvs) = &mesh.uvs {
        uv_layer(w, 0, "UVMap", uvs, &mesh.triangles, zlib)?;
    }
    if let Some(uvs) = &mesh.lightmap_uvs {
        uv_layer(w, 1, "Lightmap", uvs, &mesh.triangles, zlib)?;
    }

    let mut a = w.new_node("LayerElementMaterial").map_err(err)?;
    a.append_i32(0).map_err(err)?;
    leaf_i32(w, "Version", 101)?;
    leaf_str(w, "Name", "")?;
    leaf_str(w, "MappingInformationType", "ByPolygon")?;
    leaf_str(w, "ReferenceInformationType", "IndexToDirect")?;
    w.new_node("Materials")
        .map_err(err)?
        .append_arr_i32_from_iter(zlib, triangle_slots.iter().map(|&s| s as i32))
        .map_err(err)?;
    w.close_node().map_err(err)?;
    w.close_node().map_err(err)?;

    let mut a = w.new_node("Layer").map_err(err)?;
    a.append_i32(0).map_err(err)?;
    leaf_i32(w, "Version", 100)?;
    let mut elements = vec!["LayerElementNormal", "LayerElementMaterial"];
    if mesh.uvs.is_some() {
        elements.push("LayerElementUV");
    }
    for ty in elements {
        node0(w, "LayerElement", |w| {
            leaf_str(w, "Type", ty)?;
            leaf_i32(w, "TypedIndex", 0)
        })?;
    }
    w.close_node().map_err(err)?;
    // A second UV set lives in a layer of its own, as Blender and Maya write it.
    if mesh.lightmap_uvs.is_some() {
        let mut a = w.new_node("Layer").map_err(err)?;
        a.append_i32(1).map_err(err)?;
        leaf_i32(w, "Version", 100)?;
        node0(w, "LayerElement", |w| {
            leaf_str(w, "Type", "LayerElementUV")?;
            leaf_i32(w, "TypedIndex", 1)
        })?;
        w.close_node().map_err(err)?;
    }
    w.close_node().map_err(err)
}

/// One `LayerElementUV`: the UVs per vertex, indexed per polygon vertex.
fn uv_layer<S: Write + Seek>(
    w: &mut W<S>,
    index: i32,
    name: &str,
    uvs: &[[f32; 2]],
    triangles: &[[u32; 3]],
    zlib: Option<ArrayAttributeEncoding>,
) -> Result<(), ExportError> {
    let mut a = w.new_node("LayerElementUV").map_err(err)?;
    a.append_i32(index).map_err(err)?;
    leaf_i32(w, "Version", 101)?;
    leaf_str(w, "Name", name)?;
    leaf_str(w, "MappingInformationType", "ByPolygonVertex")?;
    leaf_str(w, "ReferenceInformationType", "IndexToDirect")?;
    w.new_node("UV")
        .map_err(err)?
        .append_arr_f64_from_iter(zlib, uvs.iter().flatten().map(|&c| c as f64))
        .map_err(err)?;
    w.close_node().map_err(err)?;
    let index = triangles.iter().flat_map(|t| t.map(|v| v as i32));
    w.new_node("UVIndex")
        .map_err(err)?
        .append_arr_i32_from_iter(zlib, index)
        .map_err(err)?;
    w.close_node().map_err(err)?;
    w.close_node().map_err(err)
}

fn material<S: Write + Seek>(
    w: &mut W<S>,
    id: i64,
    name: &str,
    linear: [f32; 4],
) -> Result<(), ExportError> {
    let mut a = w.new_node("Material").map_err(err)?;
    a.append_i64(id).map_err(err)?;
    a.append_string_direct(&object_name(name, "Material"))
        .map_err(err)?;
    a.append_string_direct("").map_err(err)?;
    leaf_i32(w, "Version", 102)?;
    leaf_str(w, "ShadingModel", "Phong")?;
    leaf_i32(w, "MultiLayer", 0)?;
    let rgb = [linear[0] as f64, linear[1] as f64, linear[2] as f64];
    node0(w, "Properties70", |w| {
        prop(w, "DiffuseColor", "Color", "", "A", Prop::Vec3(rgb))?;
        prop(w, "DiffuseFactor", "Number", "", "A", Prop::Double(1.0))?;
        prop(
            w,
            "TransparencyFactor",
            "Number",
            "",
            "A",
            Prop::Double(1.0 - linear[3] as f64),
        )?;
        prop(
            w,
            "Opacity",
            "Number",
            "",
            "A",
            Prop::Double(linear[3] as f64),
        )
    })?;
    w.close_node().map_err(err)
}

/// The properties `model` writes itself.
const MODEL_PROPERTIES: &[&str] = &[
    "RotationActive",
    "InheritType",
    "DefaultAttributeIndex",
    "Lcl Translation",
    "Lcl Rotation",
    "Lcl Scaling",
    "cadmesh_hidden",
];

/// What a Model says of the node it stands for (a LOD level's Model: only its name).
struct ModelOf<'a> {
    name: &'a str,
    hidden: bool,
    metadata: &'a [(String, String)],
}

impl<'a> ModelOf<'a> {
    fn node(n: &'a OutNode) -> ModelOf<'a> {
        ModelOf {
            name: &n.name,
            hidden: n.hidden,
            metadata: &n.metadata,
        }
    }
}

/// The Model of `node` (its name, hidden tag and metadata; placed by `t`).
fn model<S: Write + Seek>(
    w: &mut W<S>,
    id: i64,
    node: &ModelOf<'_>,
    is_mesh: bool,
    t: &Transform,
) -> Result<(), ExportError> {
    let name = node.name;
    let mut a = w.new_node("Model").map_err(err)?;
    a.append_i64(id).map_err(err)?;
    a.append_string_direct(&object_name(name, "Model"))
        .map_err(err)?;
    a.append_string_direct(if is_mesh { "Mesh" } else { "Null" })
        .map_err(err)?;
    leaf_i32(w, "Version", 232)?;
    let (translation, rotation, scaling) = decompose(t);
    node0(w, "Properties70", |w| {
        prop(w, "RotationActive", "bool", "", "", Prop::Int(1))?;
        prop(w, "InheritType", "enum", "", "", Prop::Int(1))?;
        prop(
            w,
            "DefaultAttributeIndex",
            "int",
            "Integer",
            "",
            Prop::Int(0),
        )?;
        prop(
            w,
            "Lcl Translation",
            "Lcl Translation",
            "",
            "A",
            Prop::Vec3(translation),
        )?;
        prop(
            w,
            "Lcl Rotation",
            "Lcl Rotation",
            "",
            "A",
            Prop::Vec3(rotation),
        )?;
        prop(
            w,
            "Lcl Scaling",
            "Lcl Scaling",
            "",
            "A",
            Prop::Vec3(scaling),
        )?;
        if node.hidden {
            // A user property, as the editors show them: hidden-geometry removal's tag.
            prop(w, "cadmesh_hidden", "bool", "", "A+U", Prop::Int(1))?;
        }
        // The CAD metadata as string user properties (Blender's importer and Datasmith show
        // them); a key that is one of the Model's own properties is left out.
        for (key, value) in node.metadata {
            if !MODEL_PROPERTIES.contains(&key.as_str()) {
                prop(w, key, "KString", "", "A+U", Prop::Str(value))?;
            }
        }
        Ok(())
    })?;
    w.new_node("Shading")
        .map_err(err)?
        .append_bool(true)
        .map_err(err)?;
    w.close_node().map_err(err)?;
    leaf_str(w, "Culling", "CullingOff")?;
    w.close_node().map_err(err)
}

/// Splits a rigid (possibly mirrored) placement into FBX's translation, Euler XYZ rotation in
/// degrees (R = Rz·Ry·Rx) and scaling.
pub fn decompose(t: &Transform) -> ([f64; 3], [f64; 3], [f64; 3]) {
    let m = &t.0;
    let translation = [m[3], m[7], m[11]];
    let mut r = [[m[0], m[1], m[2]], [m[4], m[5], m[6]], [m[8], m[9], m[10]]];
    let mut scaling = [1.0, 1.0, 1.0];
    if t.determinant() < 0.0 {
        // M = R·diag(-1, 1, 1): negate the first column to get a proper rotation.
        scaling[0] = -1.0;
        for row in r.iter_mut() {
            row[0] = -row[0];
        }
    }
    let sy = -r[2][0].clamp(-1.0, 1.0);
    let (x, y, z);
    if sy.abs() < 1.0 - 1e-9 {
        y = sy.asin();
        x = r[2][1].atan2(r[2][2]);
        z = r[1][0].atan2(r[0][0]);
    } else {
        // Gimbal lock: put all of the remaining rotation on X.
        y = sy.signum() * std::f64::consts::FRAC_PI_2;
        z = 0.0;
        x = if sy > 0.0 {
            r[0][1].atan2(r[1][1])
        } else {
            (-r[0][1]).atan2(r[1][1])
        };
    }
    (
        translation,
        [x.to_degrees(), y.to_degrees(), z.to_degrees()],
        scaling,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn object_ids_of_different_kinds_never_collide() {
        use ObjectKind::*;
        let mut seen = std::collections::HashSet::new();
        for kind in [Geometry, Model, NodeAttribute, Material] {
            for index in [0, 1, 999_999, 1_000_000, 2_000_001, 3_999_999, 50_000_000] {
                let id = object_id(kind, index);
                assert!(id > 0);
                assert!(seen.insert(id), "{id} twice");
            }
        }
    }

    fn euler_xyz(deg: [f64; 3]) -> [[f64; 3]; 3] {
        let [x, y, z] = deg.map(f64::to_radians);
        let rx = [
            [1.0, 0.0, 0.0],
            [0.0, x.cos(), -x.sin()],
            [0.0, x.sin(), x.cos()],
        ];
        let ry = [
            [y.cos(), 0.0, y.sin()],
            [0.0, 1.0, 0.0],
            [-y.sin(), 0.0, y.cos()],
        ];
        let rz = [
            [z.cos(), -z.sin(), 0.0],
            [z.sin(), z.cos(), 0.0],
            [0.0, 0.0, 1.0],
        ];
        let mul = |a: [[f64; 3]; 3], b: [[f64; 3]; 3]| {
            let mut m = [[0.0; 3]; 3];
            for i in 0..3 {
                for j in 0..3 {
                    m[i][j] = (0..3).map(|k| a[i][k] * b[k][j]).sum();
                }
            }
            m
        };
        mul(rz, mul(ry, rx))
    }

    #[test]
    fn euler_decomposition_round_trips() {
        for deg in [
            [10.0, 20.0, 30.0],
            [-90.0, 0.0, 0.0],
            [45.0, 90.0, 0.0],
            [170.0, -40.0, 100.0],
        ] {
            let r = euler_xyz(deg);
            let t = Transform([
                r[0][0], r[0][1], r[0][2], 1.0, r[1][0], r[1][1], r[1][2], 2.0, r[2][0], r[2][1],
                r[2][2], 3.0,
            ]);
            let (tr, rot, sc) = decompose(&t);
            let back = euler_xyz(rot);
            for i in 0..3 {
                for j in 0..3 {
                    assert!((back[i][j] - r[i][j]).abs() < 1e-9, "{deg:?} -> {rot:?}");
                }
            }
            assert_eq!(tr, [1.0, 2.0, 3.0]);
            assert_eq!(sc, [1.0, 1.0, 1.0]);
        }
    }
}
