//! glTF 2.0 binary (.glb) writer.
//!
//! Metres, Y-up (see [`super`]). Each prototype's mesh is written once as accessors; each
//! distinct combination of that mesh with per-slot materials is a glTF mesh whose primitives (one
//! per slot) share those accessors, so instances that inherit different colours stay cheap.
//! Rigid placements are written as translation + rotation; mirrored ones as a matrix.
//! Indices are u16 when a mesh has fewer than 65,536 vertices, else u32.

use super::{ExportError, ExportScene};
use crate::scene::Transform;
use cadmesh_geometry::mesh::Mesh;
use serde_json::{json, Value};
use std::collections::HashMap;
use std::io::Write;

const ARRAY_BUFFER: u32 = 34962;
const ELEMENT_ARRAY_BUFFER: u32 = 34963;
const FLOAT: u32 = 5126;
const UNSIGNED_SHORT: u32 = 5123;
const UNSIGNED_INT: u32 = 5125;

/// Writes `scene` (resolved with metres as output unit) as a .glb to `out`.
pub fn write_glb(scene: &ExportScene, out: &mut impl Write) -> Result<(), ExportError> {
    let mut buf = Builder::default();
    // Accessors per output mesh and level (LOD0 first).
    let geometry: Vec<Vec<Accessors>> = scene
        .meshes
        .iter()
        .map(|m| {
            std::iter::once((&m.mesh, &m.triangle_slots))
                .chain(m.lods.iter().map(|l| (&l.mesh, &l.triangle_slots)))
                .map(|(mesh, slots)| accessors(&mut buf, mesh, slots, m.slot_count, scene.scale))
                .collect()
        })
        .collect();
    let mut lods_used = false;

    let mut gltf_meshes: Vec<Value> = Vec::new();
    // One glTF mesh per (mesh, level, per-slot materials).
    let mut mesh_index: HashMap<(usize, usize, Vec<usize>), usize> = HashMap::new();
    let mut gltf_mesh = |m: usize, level: usize, materials: &[usize]| -> usize {
        *mesh_index
            .entry((m, level, materials.to_vec()))
            .or_insert_with(|| {
                let g = &geometry[m][level];
                let primitives: Vec<Value> = g
                    .indices
                    .iter()
                    .zip(materials)
                    .filter_map(|(ix, mat)| Some(((*ix)?, mat)))
                    .map(|(ix, mat)| {
                        let mut attributes =
                            json!({ "POSITION": g.position, "NORMAL": g.normal });
                        if let Some(uv) = g.uv {
                            attributes["TEXCOORD_0"] = json!(uv);
                        }
                        if let Some(uv1) = g.uv1 {
                            attributes["TEXCOORD_1"] = json!(uv1);
                        }
                        json!({ "attributes": attributes, "indices": ix, "material": mat, "mode": 4 })
                    })
                    .collect();
                let name = &scene.meshes[m].name;
                let name = if level == 0 {
                    name.clone()
                } else {
                    format!("{name}_LOD{level}")
                };
                gltf_meshes.push(json!({ "name": name, "primitives": primitives }));
                gltf_meshes.len() - 1
            })
    };
    // The nodes of levels after LOD0: outside the scene's tree, reached through MSFT_lod.
    let mut lod_nodes: Vec<Value> = Vec::new();
    let mut nodes = Vec::with_capacity(scene.nodes.len());
    let mut children: Vec<Vec<usize>> = vec![Vec::new(); scene.nodes.len()];
    for (i, n) in scene.nodes.iter().enumerate() {
        if let Some(p) = n.parent {
            children[p].push(i);
        }
    }
    for (i, n) in scene.nodes.iter().enumerate() {
        let mut node = serde_json::Map::new();
        node.insert("name".into(), json!(n.name));
        if !children[i].is_empty() {
            node.insert("children".into(), json!(children[i]));
        }
        write_transform(&mut node, &n.transform);
        if let Some((m, materials)) = &n.mesh {
            node.insert("mesh".into(), json!(gltf_mesh(*m, 0, materials)));
            let out = &scene.meshes[*m];
            if !out.lods.is_empty() {
                lods_used = true;
                let mut ids = Vec::with_capacity(out.lods.len());
                for level in 1..=out.lods.len() {
                    let mut lod = serde_json::Map::new();
                    lod.insert("name".into(), json!(format!("{}_LOD{level}", n.name)));
                    write_transform(&mut lod, &n.transform);
                    lod.insert("mesh".into(), json!(gltf_mesh(*m, level, materials)));
                    ids.push(scene.nodes.len() + lod_nodes.len());
                    lod_nodes.push(Value::Object(lod));
                }
                node.insert("extensions".into(), json!({ "MSFT_lod": { "ids": ids } }));
                node.insert(
                    "extras".into(),
                    json!({ "MSFT_screencoverage": out.screen_coverage }),
                );
            }
        }
        if n.hidden {
            let extras = node.entry("extras").or_insert_with(|| json!({}));
            if let Some(e) = extras.as_object_mut() {
                e.insert("cadmesh_hidden".into(), json!(true));
            }
        }
        if !n.metadata.is_empty() {
            // The CAD metadata as strings, which Blender's importer makes custom properties;
            // a key cadmesh's own extras use is not overwritten.
            let extras = node.entry("extras").or_insert_with(|| json!({}));
            if let Some(e) = extras.as_object_mut() {
                for (key, value) in &n.metadata {
                    e.entry(key.clone()).or_insert_with(|| json!(value));
                }
            }
        }
        nodes.push(Value::Object(node));
    }

    nodes.extend(lod_nodes);
    let roots: Vec<usize> = (0..scene.nodes.len())
        .filter(|&i| scene.nodes[i].parent.is_none())
        .collect();
    let materials: Vec<Value> = scene
        .materials
        .iter()
        .map(|m| {
            let mut v = json!({
                "name": m.name,
                "pbrMetallicRoughness": {
                    "baseColorFactor": m.linear.map(|c| c.clamp(0.0, 1.0)),
                    "metallicFactor": 0.0,
                    "roughnessFactor": 0.6
                }
            });
            if m.linear[3] < 1.0 {
                v["alphaMode"] = json!("BLEND");
            }
            v
        })
        .collect();

    let mut bin = buf.data;
    // GLB chunks are 4-byte aligned; the buffer may end inside the padding (u16 indices).
    while !bin.len().is_multiple_of(4) {
        bin.push(0);
    }
    if bin.len() > u32::MAX as usize - 1024 {
        return Err(ExportError::TooLarge(format!(
            "the binary buffer would be {} bytes; glTF binary files hold at most 4 GiB (use FBX or a coarser tolerance)",
            bin.len()
        )));
    }
    let mut doc = json!({
        "asset": { "version": "2.0", "generator": concat!("cadmesh ", env!("CARGO_PKG_VERSION")) },
        "scene": 0,
        "scenes": [{ "name": scene.name, "nodes": roots }],
        "nodes": nodes,
    });
    if lods_used {
        doc["extensionsUsed"] = json!(["MSFT_lod"]);
    }
    if !gltf_meshes.is_empty() {
        doc["meshes"] = json!(gltf_meshes);
        doc["materials"] = json!(materials);
        doc["accessors"] = json!(buf.accessors);
        doc["bufferViews"] = json!(buf.views);
        doc["buffers"] = json!([{ "byteLength": bin.len() }]);
    }
    let mut json_bytes = serde_json::to_vec(&doc).map_err(|e| ExportError::Io(e.into()))?;
    while !json_bytes.len().is_multiple_of(4) {
        json_bytes.push(b' ');
    }
    let with_bin = !gltf_meshes.is_empty();
    let total = 12 + 8 + json_bytes.len() + if with_bin { 8 + bin.len() } else { 0 };
    out.write_all(b"glTF")?;
    out.write_all(&2u32.to_le_bytes())?;
    out.write_all(&(total as u32).to_le_bytes())?;
    out.write_all(&(json_bytes.len() as u32).to_le_bytes())?;
    out.write_all(b"JSON")?;
    out.write_all(&json_bytes)?;
    if with_bin {
        out.write_all(&(bin.len() as u32).to_le_bytes())?;
        out.write_all(b"BIN\0")?;
        out.write_all(&bin)?;
    }
    Ok(())
}

/// The accessors of one mesh (one level of one output mesh).
struct Accessors {
    position: usize,
    normal: usize,
    uv: Option<usize>,
    uv1: Option<usize>,
    /// Per slot (none for a slot without triangles).
    indices: Vec<Option<usize>>,
}

/// Writes `mesh` (model units, scaled by `scale`) into `buf`: positions, normals, UV sets and
/// one index list per slot.
fn accessors(
    buf: &mut Builder,
    mesh: &Mesh,
    triangle_slots: &[u32],
    slot_count: u32,
    scale: f64,
) -> Accessors {
    let scale = scale as f32;
    let positions: Vec<[f32; 3]> = mesh
        .vertex_points
        .iter()
        .map(|&p| mesh.points[p as usize].map(|c| c * scale))
        .collect();
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for p in &positions {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let position = buf.accessor(
        bytes_f32(positions.iter().flatten()),
        ARRAY_BUFFER,
        FLOAT,
        positions.len(),
        "VEC3",
        Some((lo.to_vec(), hi.to_vec())),
    );
    let normal = buf.accessor(
        bytes_f32(mesh.normals.iter().flatten()),
        ARRAY_BUFFER,
        FLOAT,
        mesh.normals.len(),
        "VEC3",
        None,
    );
    // glTF puts the texture origin top-left, ours (and FBX's) is bottom-left.
    let mut uv_accessor = |uvs: &Vec<[f32; 2]>| {
        let flipped: Vec<f32> = uvs.iter().flat_map(|p| [p[0], 1.0 - p[1]]).collect();
        buf.accessor(
            bytes_f32(flipped.iter()),
            ARRAY_BUFFER,
            FLOAT,
            uvs.len(),
            "VEC2",
            None,
        )
    };
    let uv = mesh.uvs.as_ref().map(&mut uv_accessor);
    let uv1 = mesh.lightmap_uvs.as_ref().map(&mut uv_accessor);
    let small = mesh.vertex_points.len() < 65_536;
    let mut indices = Vec::with_capacity(slot_count as usize);
    for slot in 0..slot_count {
        let tris = mesh
            .triangles
            .iter()
            .zip(triangle_slots)
            .filter(|(_, &s)| s == slot);
        let flat: Vec<u32> = tris.flat_map(|(t, _)| t.iter().copied()).collect();
        let (bytes, kind) = if small {
            (
                flat.iter()
                    .flat_map(|&i| (i as u16).to_le_bytes())
                    .collect(),
                UNSIGNED_SHORT,
            )
        } else {
            (
                flat.iter().flat_map(|&i| i.to_le_bytes()).collect(),
                UNSIGNED_INT,
            )
        };
        // A slot this level has no triangles in (a face a coarser level lost) gets no
        // primitive: glTF accessors hold at least one element.
        indices.push((!flat.is_empty()).then(|| {
            buf.accessor(
                bytes,
                ELEMENT_ARRAY_BUFFER,
                kind,
                flat.len(),
                "SCALAR",
                None,
            )
        }));
    }
    Accessors {
        position,
        normal,
        uv,
        uv1,
        indices,
    }
}

fn write_transform(node: &mut serde_json::Map<String, Value>, t: &Transform) {
    if t.is_identity() {
        return;
    }
    let m = &t.0;
    if t.determinant() < 0.0 {
        // Column-major 4x4.
        let matrix = [
            m[0], m[4], m[8], 0.0, m[1], m[5], m[9], 0.0, m[2], m[6], m[10], 0.0, m[3], m[7],
            m[11], 1.0,
        ];
        node.insert("matrix".into(), json!(matrix));
        return;
    }
    let translation = [m[3], m[7], m[11]];
    if translation.iter().any(|v| *v != 0.0) {
        node.insert("translation".into(), json!(translation));
    }
    let q = quaternion(t);
    if (q[3] - 1.0).abs() > 1e-12 {
        node.insert("rotation".into(), json!(q));
    }
}

/// The unit quaternion (x, y, z, w) of the rotation part of a proper rigid transform.
pub fn quaternion(t: &Transform) -> [f64; 4] {
    let m = &t.0;
    let (r00, r01, r02, r10, r11, r12, r20, r21, r22) =
        (m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]);
    let trace = r00 + r11 + r22;
    let q = if trace > 0.0 {
        let s = (trace + 1.0).sqrt() * 2.0;
        [(r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s, 0.25 * s]
    } else if r00 > r11 && r00 > r22 {
        let s = (1.0 + r00 - r11 - r22).sqrt() * 2.0;
        [0.25 * s, (r01 + r10) / s, (r02 + r20) / s, (r21 - r12) / s]
    } else if r11 > r22 {
        let s = (1.0 + r11 - r00 - r22).sqrt() * 2.0;
        [(r01 + r10) / s, 0.25 * s, (r12 + r21) / s, (r02 - r20) / s]
    } else {
        let s = (1.0 + r22 - r00 - r11).sqrt() * 2.0;
        [(r02 + r20) / s, (r12 + r21) / s, 0.25 * s, (r10 - r01) / s]
    };
    let len = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    let mut q = q.map(|v| v / len);
    if q[3] < 0.0 {
        q = q.map(|v| -v);
    }
    q
}

fn bytes_f32<'a>(values: impl Iterator<Item = &'a f32>) -> Vec<u8> {
    values.flat_map(|v| v.to_le_bytes()).collect()
}

#[derive(Default)]
struct Builder {
    data: Vec<u8>,
    views: Vec<Value>,
    accessors: Vec<Value>,
}

impl Builder {
    fn accessor(
        &mut self,
        bytes: Vec<u8>,
        target: u32,
        component: u32,
        count: usize,
        kind: &str,
        bounds: Option<(Vec<f32>, Vec<f32>)>,
    ) -> usize {
        while !self.data.len().is_multiple_of(4) {
            self.data.push(0);
        }
        let offset = self.data.len();
        self.data.extend_from_slice(&bytes);
        self.views.push(json!({
            "buffer": 0, "byteOffset": offset, "byteLength": bytes.len(), "target": target
        }));
        let mut a = json!({
            "bufferView": self.views.len() - 1, "componentType": component, "count": count, "type": kind
        });
        if let Some((lo, hi)) = bounds {
            a["min"] = json!(lo);
            a["max"] = json!(hi);
        }
        self.accessors.push(a);
        self.accessors.len() - 1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quaternion_of_a_quarter_turn_about_z() {
        let t = Transform([0.0, -1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0]);
        let q = quaternion(&t);
        let h = std::f64::consts::FRAC_1_SQRT_2;
        assert!(
            (q[2] - h).abs() < 1e-12 && (q[3] - h).abs() < 1e-12,
            "{q:?}"
        );
    }
}
