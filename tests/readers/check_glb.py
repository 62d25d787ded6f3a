"""Loads a .glb with trimesh (an independent reader) and prints, per glTF mesh, whether its
vertices merged by position form a watertight, consistently wound volume, its signed volume in
cubic metres, its open edges (used by one triangle only), its longest edge in metres and its
triangles facing away from the normals the file gives their corners (folded over the surface
the normals come from); plus the scene's bounds in metres."""
import json
import sys

import numpy as np
import trimesh


def facing_away(mesh):
    """Triangles with area whose normal points against the mean of their corners' normals."""
    v, f = mesh.vertices, mesh.faces
    if len(f) == 0:
        return 0
    normals = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    corners = mesh.vertex_normals[f].mean(axis=1)
    has_area = np.linalg.norm(normals, axis=1) > 1e-18
    return int(((np.einsum("ij,ij->i", normals, corners) < 0) & has_area).sum())


def main(path):
    # One trimesh geometry per glTF mesh (its primitives, one per material, merged).
    scene = trimesh.load(path, force="scene", process=False, merge_primitives=True)
    meshes = {}
    for name, geom in scene.geometry.items():
        m = geom.copy()
        m.merge_vertices(merge_tex=True, merge_norm=True)
        meshes[name] = {
            "facing_away": facing_away(geom),
            "triangles": int(len(m.faces)),
            "watertight": bool(m.is_watertight),
            "winding_consistent": bool(m.is_winding_consistent),
            "open_edges": len(trimesh.grouping.group_rows(m.edges_sorted, require_count=1)),
            "longest_edge": float(m.edges_unique_length.max()) if len(m.faces) else 0.0,
            "volume": float(m.volume) if m.is_watertight else None,
        }
    lo, hi = scene.bounds if scene.bounds is not None else ([0, 0, 0], [0, 0, 0])
    print(json.dumps({
        "meshes": meshes,
        "instances": len(scene.graph.nodes_geometry),
        "bounds": [list(map(float, lo)), list(map(float, hi))],
    }, ensure_ascii=False))


if __name__ == "__main__":
    main(sys.argv[1])
