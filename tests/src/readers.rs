//! Reading outputs back with independent readers.

use fbxcel_dom::any::AnyDocument;
use fbxcel_dom::fbxcel::low::v7400::AttributeValue;
use serde_json::Value;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;

/// A model (node) of an FBX file.
#[derive(Debug, Clone)]
pub struct FbxModel {
    /// Its name.
    pub name: String,
    /// "Mesh" or "Null".
    pub kind: String,
    /// The parent model's name (None under the root).
    pub parent: Option<String>,
    /// The object id of its geometry.
    pub geometry: Option<i64>,
    /// Names of its materials, in slot order of connection.
    pub materials: Vec<String>,
}

/// What fbxcel-dom finds in an FBX file.
#[derive(Debug, Clone)]
pub struct FbxRead {
    /// Every model.
    pub models: Vec<FbxModel>,
    /// Geometry id → triangle count.
    pub geometries: HashMap<i64, usize>,
    /// Material names.
    pub materials: Vec<String>,
    /// GlobalSettings' UnitScaleFactor (cm per unit).
    pub unit_scale: f64,
    /// GlobalSettings' UpAxis.
    pub up_axis: i32,
}

/// Reads an FBX file with fbxcel-dom.
pub fn fbx(path: &Path) -> FbxRead {
    let file = std::io::BufReader::new(std::fs::File::open(path).expect("open fbx"));
    let doc = match AnyDocument::from_seekable_reader(file).expect("fbxcel-dom parses the file") {
        AnyDocument::V7400(_, doc) => doc,
        _ => panic!("not FBX 7.4"),
    };
    let mut models = Vec::new();
    let mut geometries = HashMap::new();
    let mut materials = Vec::new();
    for obj in doc.objects() {
        match obj.class() {
            "Model" => {
                let parent = obj
                    .destination_objects()
                    .filter_map(|c| c.object_handle())
                    .find(|o| o.class() == "Model")
                    .map(|o| o.name().unwrap_or("").to_owned());
                let sources: Vec<_> = obj
                    .source_objects()
                    .filter_map(|c| c.object_handle())
                    .collect();
                models.push(FbxModel {
                    name: obj.name().unwrap_or("").to_owned(),
                    kind: obj.subclass().to_owned(),
                    parent,
                    geometry: sources
                        .iter()
                        .find(|o| o.class() == "Geometry")
                        .map(|o| o.object_id().raw()),
                    materials: sources
                        .iter()
                        .filter(|o| o.class() == "Material")
                        .map(|o| o.name().unwrap_or("").to_owned())
                        .collect(),
                });
            }
            "Geometry" => {
                let node = obj.node();
                let triangles = node
                    .first_child_by_name("PolygonVertexIndex")
                    .and_then(|n| match n.attributes().first() {
                        Some(AttributeValue::ArrI32(v)) => {
                            Some(v.iter().filter(|&&i| i < 0).count())
                        }
                        _ => None,
                    })
                    .expect("geometry has PolygonVertexIndex");
                geometries.insert(obj.object_id().raw(), triangles);
            }
            "Material" => materials.push(obj.name().unwrap_or("").to_owned()),
            _ => {}
        }
    }
    let settings = doc
        .tree()
        .root()
        .first_child_by_name("GlobalSettings")
        .and_then(|g| g.first_child_by_name("Properties70"))
        .expect("GlobalSettings/Properties70");
    let mut unit_scale = f64::NAN;
    let mut up_axis = -1;
    for p in settings.children_by_name("P") {
        let a = p.attributes();
        match (a.first(), a.get(4)) {
            (Some(AttributeValue::String(n)), Some(AttributeValue::F64(v)))
                if n == "UnitScaleFactor" =>
            {
                unit_scale = *v
            }
            (Some(AttributeValue::String(n)), Some(AttributeValue::I32(v))) if n == "UpAxis" => {
                up_axis = *v
            }
            _ => {}
        }
    }
    FbxRead {
        models,
        geometries,
        materials,
        unit_scale,
        up_axis,
    }
}

/// What the `gltf` crate finds in a .glb.
#[derive(Debug, Clone)]
pub struct GlbRead {
    /// (name, mesh index, parent index) per node.
    pub nodes: Vec<(String, Option<usize>, Option<usize>)>,
    /// Triangles per mesh, summed over its primitives.
    pub mesh_triangles: Vec<usize>,
    /// Base colour factors of the materials.
    pub materials: Vec<[f32; 4]>,
    /// Whether every primitive has normals.
    pub all_normals: bool,
}

/// Reads a .glb with the `gltf` crate.
pub fn glb(path: &Path) -> GlbRead {
    let (doc, buffers, _) = gltf::import(path).expect("gltf crate imports the file");
    let mut parent = HashMap::new();
    for n in doc.nodes() {
        for c in n.children() {
            parent.insert(c.index(), n.index());
        }
    }
    let nodes = doc
        .nodes()
        .map(|n| {
            (
                n.name().unwrap_or("").to_owned(),
                n.mesh().map(|m| m.index()),
                parent.get(&n.index()).copied(),
            )
        })
        .collect();
    let mut all_normals = true;
    let mesh_triangles = doc
        .meshes()
        .map(|m| {
            m.primitives()
                .map(|p| {
                    let reader = p.reader(|b| Some(&buffers[b.index()]));
                    all_normals &= reader.read_normals().is_some();
                    reader
                        .read_indices()
                        .map(|i| i.into_u32().count() / 3)
                        .unwrap_or(0)
                })
                .sum()
        })
        .collect();
    let materials = doc
        .materials()
        .map(|m| m.pbr_metallic_roughness().base_color_factor())
        .collect();
    GlbRead {
        nodes,
        mesh_triangles,
        materials,
        all_normals,
    }
}

fn cache_dir() -> PathBuf {
    std::env::var_os("CADMESH_CACHE")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            PathBuf::from(std::env::var_os("HOME").unwrap_or_default()).join(".cache/cadmesh")
        })
}

/// The Python of the tools venv, when set up.
fn python() -> Option<PathBuf> {
    let p = std::env::var_os("CADMESH_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| cache_dir().join("venv/bin/python"));
    p.is_file().then_some(p)
}

fn validator_dir() -> Option<PathBuf> {
    let p = std::env::var_os("CADMESH_GLTF_VALIDATOR")
        .map(PathBuf::from)
        .unwrap_or_else(|| cache_dir().join("node/node_modules/gltf-validator"));
    p.join("package.json").is_file().then_some(p)
}

fn missing_tool(test: &str, tool: &str) -> Option<Value> {
    if std::env::var("CI").is_ok_and(|v| v == "true") {
        panic!("{test}: {tool} is not installed (scripts/setup.sh installs it)");
    }
    crate::skipped(
        test,
        &format!("{tool} not installed (run scripts/setup.sh)"),
    );
    None
}

fn run_json(mut cmd: Command, what: &str) -> Value {
    let out = cmd.output().unwrap_or_else(|e| panic!("{what}: {e}"));
    assert!(
        out.status.success() || !out.stdout.is_empty(),
        "{what} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    serde_json::from_str(text.trim())
        .unwrap_or_else(|e| panic!("{what} printed no JSON ({e}): {text}"))
}

fn script(name: &str) -> PathBuf {
    crate::workspace().join("tests/readers").join(name)
}

/// The JSON chunk of a .glb, as written.
pub fn glb_json(file: &Path) -> Value {
    let bytes = std::fs::read(file).expect("read the .glb");
    let len = u32::from_le_bytes(bytes[12..16].try_into().expect("4 bytes")) as usize;
    serde_json::from_slice(&bytes[20..20 + len]).expect("the JSON chunk parses")
}

/// Triangles glTF mesh `mesh` of a .glb's JSON holds: its primitives' index counts / 3.
pub fn glb_mesh_triangles(json: &Value, mesh: usize) -> u64 {
    json["meshes"][mesh]["primitives"]
        .as_array()
        .expect("primitives")
        .iter()
        .map(|p| {
            let accessor = p["indices"].as_u64().expect("indexed") as usize;
            json["accessors"][accessor]["count"]
                .as_u64()
                .expect("a count")
                / 3
        })
        .sum()
}

/// trimesh's depth images of two .glb files from 26 directions, compared (see
/// `tests/readers/visible_depth.py`); None when not installed.
pub fn visible_depth(test: &str, before: &Path, after: &Path) -> Option<Value> {
    let Some(py) = python() else {
        return missing_tool(test, "trimesh (Python venv)");
    };
    let mut cmd = Command::new(py);
    cmd.arg(script("visible_depth.py")).arg(before).arg(after);
    Some(run_json(cmd, "visible_depth"))
}

/// ufbx's reading of an FBX file (see `tests/readers/check_fbx.py`); None when not installed.
pub fn ufbx(test: &str, file: &Path) -> Option<Value> {
    let Some(py) = python() else {
        return missing_tool(test, "ufbx (Python venv)");
    };
    let mut cmd = Command::new(py);
    cmd.arg(script("check_fbx.py")).arg(file);
    Some(run_json(cmd, "ufbx"))
}

/// trimesh's reading of a .glb (see `tests/readers/check_glb.py`); None when not installed.
pub fn trimesh(test: &str, file: &Path) -> Option<Value> {
    let Some(py) = python() else {
        return missing_tool(test, "trimesh (Python venv)");
    };
    let mut cmd = Command::new(py);
    cmd.arg(script("check_glb.py")).arg(file);
    Some(run_json(cmd, "trimesh"))
}

/// The Khronos validator's report on a .glb; None when not installed.
pub fn gltf_validator(test: &str, file: &Path) -> Option<Value> {
    let Some(dir) = validator_dir() else {
        return missing_tool(test, "gltf-validator (npm)");
    };
    let mut cmd = Command::new("node");
    cmd.arg(script("validate_gltf.mjs")).arg(dir).arg(file);
    Some(run_json(cmd, "gltf-validator"))
}

/// UV quality of every mesh of a .glb, measured by `tests/readers/uv_metrics.py` (numpy, no
/// cadmesh code) at `resolution`; None when the Python venv is not installed.
pub fn uv_metrics(test: &str, file: &Path, resolution: u32, texcoord: &str) -> Option<Value> {
    let Some(py) = python() else {
        return missing_tool(test, "numpy (Python venv)");
    };
    let mut cmd = Command::new(py);
    cmd.arg(script("uv_metrics.py"))
        .arg(file)
        .arg(resolution.to_string())
        .arg(texcoord);
    Some(run_json(cmd, "uv_metrics.py"))
}
