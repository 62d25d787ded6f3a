//! A part's mesh on the wire (`FetchMesh`): one header, then flat little-endian arrays that a
//! GPU takes as they are (the layout is documented on `MeshHeader` in the .proto), so a browser
//! uploads them without a per-vertex loop and the CLI rebuilds the engine's [`Mesh`] exactly.

use crate::v1 as pb;
use cadmesh_geometry::mesh::Mesh;

/// A payload that does not match its header.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("mesh payload: {0}")]
pub struct PayloadError(String);

/// The header and bytes of `mesh`.
pub fn mesh_to_payload(mesh: &Mesh) -> (pb::MeshHeader, Vec<u8>) {
    let v = mesh.vertex_points.len();
    let t = mesh.triangles.len();
    let uvs = mesh.uvs.as_ref().filter(|u| u.len() == v);
    let lightmap = mesh.lightmap_uvs.as_ref().filter(|u| u.len() == v);
    let mut bytes = Vec::with_capacity(v * 40 + t * 20 + mesh.points.len() * 12);
    let f32s =
        |bytes: &mut Vec<u8>, xs: &[f32]| xs.iter().for_each(|x| bytes.extend(x.to_le_bytes()));
    let u32s =
        |bytes: &mut Vec<u8>, xs: &[u32]| xs.iter().for_each(|x| bytes.extend(x.to_le_bytes()));
    for &p in &mesh.vertex_points {
        f32s(&mut bytes, &mesh.points[p as usize]);
    }
    f32s(&mut bytes, mesh.normals.as_flattened());
    u32s(&mut bytes, mesh.triangles.as_flattened());
    u32s(&mut bytes, &mesh.triangle_faces);
    if let Some(uvs) = uvs {
        f32s(&mut bytes, uvs.as_flattened());
        let charts = mesh.triangle_charts.clone().unwrap_or_else(|| vec![0; t]);
        u32s(&mut bytes, &charts);
    }
    if let Some(lightmap) = lightmap {
        f32s(&mut bytes, lightmap.as_flattened());
    }
    u32s(&mut bytes, &mesh.vertex_points);
    f32s(&mut bytes, mesh.points.as_flattened());
    let header = pb::MeshHeader {
        vertices: v as u32,
        triangles: t as u32,
        data_bytes: bytes.len() as u64,
        points: mesh.points.len() as u32,
        has_uv: uvs.is_some(),
        has_lightmap: lightmap.is_some(),
        uv_resolution: mesh.uv_resolution,
        face_count: mesh.face_count,
        failed_faces: mesh.failed_faces,
        faces_over_tolerance: mesh.faces_over_tolerance,
    };
    (header, bytes)
}

/// The mesh a payload describes; every length and index is checked.
pub fn mesh_from_payload(h: &pb::MeshHeader, data: &[u8]) -> Result<Mesh, PayloadError> {
    let (v, t, p) = (h.vertices as usize, h.triangles as usize, h.points as usize);
    let words = v * 6
        + t * 4
        + if h.has_uv { v * 2 + t } else { 0 }
        + if h.has_lightmap { v * 2 } else { 0 }
        + v
        + p * 3;
    if data.len() != words * 4 || h.data_bytes != data.len() as u64 {
        return Err(PayloadError(format!(
            "{} bytes for {v} vertices, {t} triangles and {p} points; expected {}",
            data.len(),
            words * 4
        )));
    }
    let mut words = data.chunks_exact(4).map(|c| [c[0], c[1], c[2], c[3]]);
    let mut take_f32 =
        |n: usize| -> Vec<f32> { words.by_ref().take(n).map(f32::from_le_bytes).collect() };
    let positions = take_f32(v * 3);
    let normals = take_f32(v * 3);
    let as_u32 = |xs: Vec<f32>| -> Vec<u32> { xs.into_iter().map(f32::to_bits).collect() };
    let indices = as_u32(take_f32(t * 3));
    let faces = as_u32(take_f32(t));
    let (uvs, charts) = if h.has_uv {
        (Some(take_f32(v * 2)), Some(as_u32(take_f32(t))))
    } else {
        (None, None)
    };
    let lightmap = h.has_lightmap.then(|| take_f32(v * 2));
    let vertex_points = as_u32(take_f32(v));
    let points = take_f32(p * 3);
    if let Some(bad) = indices.iter().find(|&&i| i as usize >= v) {
        return Err(PayloadError(format!("index {bad} with {v} vertices")));
    }
    if let Some(bad) = vertex_points.iter().find(|&&i| i as usize >= p) {
        return Err(PayloadError(format!("point {bad} with {p} points")));
    }
    let triples =
        |xs: &[f32]| -> Vec<[f32; 3]> { xs.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect() };
    let pairs =
        |xs: Vec<f32>| -> Vec<[f32; 2]> { xs.chunks_exact(2).map(|c| [c[0], c[1]]).collect() };
    let _ = positions; // Positions per vertex are the points, resolved; the points are kept.
    Ok(Mesh {
        points: triples(&points),
        vertex_points,
        normals: triples(&normals),
        uvs: uvs.map(pairs),
        lightmap_uvs: lightmap.map(pairs),
        triangle_charts: charts,
        uv_resolution: h.uv_resolution,
        triangles: indices
            .chunks_exact(3)
            .map(|c| [c[0], c[1], c[2]])
            .collect(),
        triangle_faces: faces,
        face_count: h.face_count,
        failed_faces: h.failed_faces,
        faces_over_tolerance: h.faces_over_tolerance,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_mesh_survives_the_wire_and_a_short_payload_is_refused() {
        let mut mesh = Mesh::unit_tetrahedron();
        mesh.uvs = Some(vec![[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]]);
        mesh.triangle_charts = Some(vec![0, 1, 1, 2]);
        mesh.uv_resolution = 256;
        let (header, bytes) = mesh_to_payload(&mesh);
        assert_eq!(mesh_from_payload(&header, &bytes), Ok(mesh));
        assert!(mesh_from_payload(&header, &bytes[..bytes.len() - 4]).is_err());
        let mut bad = bytes.clone();
        // The first index (after 4 vertices' positions and normals) points past the end.
        bad[4 * 24..4 * 24 + 4].copy_from_slice(&9u32.to_le_bytes());
        assert!(mesh_from_payload(&header, &bad).is_err());
    }
}
