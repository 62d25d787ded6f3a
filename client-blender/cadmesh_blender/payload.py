"""The mesh payload FetchMesh streams (cadmesh.v1.MeshHeader and its bytes), as numpy arrays.

Layout (little-endian, see cadmesh.proto): positions f32[v*3], normals f32[v*3], indices
u32[t*3], B-rep face per triangle u32[t], then with UVs: uvs f32[v*2] and chart per triangle
u32[t], with a lightmap: f32[v*2], then the welded point of each vertex u32[v] and the points
f32[p*3].
"""

from dataclasses import dataclass

import numpy as np


@dataclass
class MeshData:
    positions: np.ndarray  # (v, 3) float32
    normals: np.ndarray  # (v, 3) float32
    indices: np.ndarray  # (t, 3) uint32
    faces: np.ndarray  # (t,) uint32
    uvs: np.ndarray | None  # (v, 2) float32
    charts: np.ndarray | None  # (t,) uint32
    lightmap: np.ndarray | None  # (v, 2) float32


def decode(header, data: bytes) -> MeshData:
    """Splits `data` by `header`; raises ValueError when they disagree."""
    v, t, p = header.vertices, header.triangles, header.points
    words = v * 6 + t * 4 + (v * 2 + t if header.has_uv else 0)
    words += (v * 2 if header.has_lightmap else 0) + v + p * 3
    if len(data) != words * 4:
        raise ValueError(f"mesh payload of {len(data)} bytes, the header says {words * 4}")
    at = 0

    def take(dtype, n):
        nonlocal at
        a = np.frombuffer(data, dtype=dtype, count=n, offset=at * 4)
        at += n
        return a

    positions = take("<f4", v * 3).reshape(v, 3)
    normals = take("<f4", v * 3).reshape(v, 3)
    indices = take("<u4", t * 3).reshape(t, 3)
    faces = take("<u4", t)
    uvs = take("<f4", v * 2).reshape(v, 2) if header.has_uv else None
    charts = take("<u4", t) if header.has_uv else None
    lightmap = take("<f4", v * 2).reshape(v, 2) if header.has_lightmap else None
    if t and int(indices.max()) >= v:
        raise ValueError(f"mesh payload: index {int(indices.max())} with {v} vertices")
    return MeshData(positions, normals, indices, faces, uvs, charts, lightmap)
