"""Loads a .glb with trimesh (an independent reader) and prints, per glTF mesh, whether its
vertices merged by position form a watertight, consistently wound volume, its signed volume in
cubic metres, its open edges (used by one triangle only) and its longest edge in metres; plus the scene's bounds in
metres."""
import json
import sys

import trimesh


def main(path):
    # One trimesh geometry per glTF mesh (its primitives, one per material, merged).
    scene = trimesh.load(path, force="scene", process=False, merge_primitives=True)
    meshes = {}
    for name, geom in scene.geometry.items():
        m = geom.copy()
        m.merge_vertices(merge_tex=True, merge_norm=True)
        meshes[name] = {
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
