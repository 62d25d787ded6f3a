"""Reads an FBX file with ufbx (an independent reader) and prints what it found as JSON:
nodes with names, parents, meshes, materials and user-defined string properties; meshes with triangle counts and instance
counts; materials with colours; LOD groups with their levels and children; the file's unit and
axes."""
import json
import sys

import ufbx

# ufbx 0.0.5's Python binding caches element wrappers without owning them: an element reached a
# second time (a material or mesh shared by instances) after its first wrapper was freed
# crashes the interpreter. Holding every wrapper for the life of the scene avoids that.
_held = []


def hold(x):
    _held.append(x)
    return x


def main(path):
    scene = hold(ufbx.load_file(path))
    meshes = []
    for m in hold(list(scene.meshes)):
        meshes.append({
            "name": m.name,
            "faces": m.num_faces,
            "triangles": m.num_triangles,
            "vertices": m.num_vertices,
            "instances": len(hold(list(m.instances))),
            "has_normals": bool(hold(m.vertex_normal).exists),
            "has_uv": bool(hold(m.vertex_uv).exists),
            "uv_sets": [hold(s).name for s in hold(list(m.uv_sets))],
        })
    nodes = []
    for n in hold(list(scene.nodes)):
        if n.is_root:
            continue
        parent = hold(n.parent)
        mesh = hold(n.mesh)
        nodes.append({
            "name": n.name,
            "parent": None if parent is None or parent.is_root else parent.name,
            "mesh": mesh.name if mesh is not None else None,
            "materials": [m.name for m in hold(list(n.materials))],
            # hidden-geometry removal's tag (a user property), false when absent
            "cadmesh_hidden": bool(hold(n.props).find_bool("cadmesh_hidden", False)),
            # user-defined string properties (the CAD metadata)
            "user_strings": {
                p.name: p.value_str
                for p in hold(list(hold(n.props).props))
                if p.flags & ufbx.PropFlags.USER_DEFINED and p.type == ufbx.PropType.STRING
            },
        })
    materials = []
    for m in hold(list(scene.materials)):
        prop = hold(hold(m.fbx).diffuse_color)
        c = prop.value_vec4 if prop.has_value else None
        materials.append({"name": m.name, "diffuse": [c.x, c.y, c.z] if c is not None else None})
    lod_groups = []
    for g in hold(list(scene.lod_groups)):
        instances = hold(list(g.instances))
        lod_groups.append({
            "name": g.name,
            "relative_distances": bool(g.relative_distances),
            "levels": [hold(lv).distance for lv in hold(list(g.lod_levels))],
            "children": [[hold(c).name for c in hold(list(hold(n).children))] for n in instances],
        })
    settings = hold(scene.settings)
    axes = hold(settings.axes)
    print(json.dumps({
        "nodes": nodes,
        "meshes": meshes,
        "materials": materials,
        "lod_groups": lod_groups,
        "unit_meters": settings.unit_meters,
        "up": int(axes.up),
        "front": int(axes.front),
        "right": int(axes.right),
    }, ensure_ascii=False))


if __name__ == "__main__":
    main(sys.argv[1])
