"""Runs inside headless Blender (tests/tests/blender.rs starts it against a real cadmeshd):
installs the built zip, imports the files given, re-tessellates, provokes the errors, and
writes what it saw as JSON for the Rust side to check against the daemon.

blender -b --factory-startup --python-exit-code 1 -P in_blender.py -- ZIP SERVER OUT.json FILE...
"""

import json
import os
import sys

import bpy
import numpy as np

zip_path, server, out_path, *files = sys.argv[sys.argv.index("--") + 1 :]
bpy.ops.preferences.addon_install(filepath=zip_path, overwrite=True)
bpy.ops.preferences.addon_enable(module="cadmesh_blender")
prefs = bpy.context.preferences.addons["cadmesh_blender"].preferences
prefs.server_url = server
assert bpy.ops.cadmesh.test_connection() == {"FINISHED"}
report = {"imports": {}}

# The add-on's own API module, importable once the add-on is installed: the test reads the
# daemon's meshes through it to compare them with what Blender shows, and plays another client.
from cadmesh.v1 import cadmesh_pb2 as cm_pb  # noqa: E402

from cadmesh_blender import api as cm_api  # noqa: E402


def mesh_objects(objs):
    return [o for o in objs if o.type == "MESH"]


def local_bbox(me):
    xs = [v.co for v in me.vertices]
    lo = [min(c[i] for c in xs) for i in range(3)]
    hi = [max(c[i] for c in xs) for i in range(3)]
    return lo + hi


def shading_error_degrees(scene_id, meshes):
    """The largest angle, over every corner of `meshes`, between the normal Blender shades
    with (custom split normals where the add-on set them, its own smooth ones elsewhere) and
    the daemon's exact normal of that corner."""
    daemon, worst = cm_api.Daemon(server), 0.0
    for me in meshes:
        data = daemon.mesh(scene_id, me["cadmesh_part"])
        me.calc_normals_split()
        shaded = np.empty(len(me.loops) * 3, dtype=np.float32)
        me.loops.foreach_get("normal", shaded)
        exact = data.normals[data.indices.astype(np.int64).ravel()]
        cosines = np.einsum("ij,ij->i", shaded.reshape(-1, 3), exact)
        worst = max(worst, float(np.degrees(np.arccos(np.clip(cosines.min(), -1.0, 1.0)))))
    daemon.close()
    return worst


def select_only(obj):
    """`obj` selected and active, nothing else selected: what the sidebar's buttons act on."""
    bpy.ops.object.select_all(action="DESELECT")
    obj.select_set(True)
    bpy.context.view_layer.objects.active = obj


for f in files:
    before = set(bpy.data.objects)
    assert bpy.ops.import_scene.cadmesh(filepath=f) == {"FINISHED"}
    new = [o for o in bpy.data.objects if o not in before]
    meshes = {o.data for o in mesh_objects(new)}
    collection = next(
        c for c in bpy.data.collections if c.get("cadmesh_scene") == new[0]["cadmesh_scene"]
    )
    report["imports"][os.path.basename(f)] = {
        "scene_id": new[0]["cadmesh_scene"],
        "import_cached": bool(collection["cadmesh_import_cached"]),
        "mesh_objects": len(mesh_objects(new)),
        "empties": sum(1 for o in new if o.type == "EMPTY"),
        "meshes": len(meshes),
        "names": sorted(o.name for o in new),
        "mesh_names": sorted(me.name for me in meshes),
        "materials": sorted({m.name for me in meshes for m in me.materials if m}),
        "uv_layers": sorted({layer.name for me in meshes for layer in me.uv_layers}),
        "custom_normals": sum(1 for me in meshes if me.has_custom_normals),
        "shading_error_degrees": shading_error_degrees(new[0]["cadmesh_scene"], meshes),
        # the CAD metadata, as custom properties
        "product_ids": sorted({o["product id"] for o in new if "product id" in o}),
        "layers": sorted({o["layers"] for o in new if "layers" in o}),
        "parts": {
            me["cadmesh_part"]: {
                "polygons": len(me.polygons),
                "users": sum(1 for o in new if o.data == me),
                "bbox": local_bbox(me),
                "slots": [m.name if m else None for m in me.materials],
                "polygons_per_slot": np.bincount(
                    np.array([p.material_index for p in me.polygons], dtype=np.int64),
                    minlength=len(me.materials),
                ).tolist(),
            }
            for me in meshes
        },
    }

# Re-tessellate one part of the first file finer: only its mesh changes, in place.
first = report["imports"][os.path.basename(files[0])]
objs = [
    o for o in bpy.data.objects if o.get("cadmesh_scene") == first["scene_id"] and o.type == "MESH"
]
many = max(objs, key=lambda o: sum(1 for x in objs if x.data == o.data))
before = {o.name: (len(o.data.polygons), tuple(o.matrix_world.col[3])) for o in objs}
select_only(many)
assert bpy.ops.cadmesh.retessellate(
    target="SELECTED", chord_mode="RELATIVE", relative=0.0003, angle=8
) == {"FINISHED"}
after = {o.name: (len(o.data.polygons), tuple(o.matrix_world.col[3])) for o in objs}
report["retessellate"] = {
    "part": many["cadmesh_part"],
    "changed": sorted({o["cadmesh_part"] for o in objs if after[o.name][0] != before[o.name][0]}),
    "finer": len(many.data.polygons) > before[many.name][0],
    "moved": [n for n in before if before[n][1] != after[n][1]],
    "same_mesh_for_every_occurrence": len(
        {o.data.name for o in objs if o["cadmesh_part"] == many["cadmesh_part"]}
    )
    == 1,
}
# A largest edge (model units: the bracket is in mm, Blender in metres).
select_only(many)
assert bpy.ops.cadmesh.retessellate(
    target="SELECTED", chord_mode="RELATIVE", relative=0.002, angle=20, max_edge=4.0
) == {"FINISHED"}
co = np.empty(len(many.data.vertices) * 3)
many.data.vertices.foreach_get("co", co)
ends = np.empty(len(many.data.edges) * 2, dtype=np.int64)
many.data.edges.foreach_get("vertices", ends)
co, ends = co.reshape(-1, 3), ends.reshape(-1, 2)
report["max_edge"] = {
    "bound_mm": 4.0,
    "longest_mm": float(np.linalg.norm(co[ends[:, 0]] - co[ends[:, 1]], axis=1).max() * 1000),
}
polys = {o.name: len(o.data.polygons) for o in objs}
assert bpy.ops.cadmesh.retessellate(
    target="TYPE", chord_mode="RELATIVE", relative=0.01, angle=30
) == {"FINISHED"}
report["same_type_changed"] = sorted(
    {o["cadmesh_part"] for o in objs if len(o.data.polygons) != polys[o.name]}
)


# Charts: merge two adjacent charts of one part (faces selected as in Edit Mode), then a
# merge of every chart of a closed solid, which cannot flatten and is refused.
def chart_state(me):
    charts = np.zeros(len(me.polygons), dtype=np.int32)
    me.attributes["cadmesh_chart"].data.foreach_get("value", charts)
    uvs = np.zeros(len(me.loops) * 2, dtype=np.float32)
    me.uv_layers["UVMap"].data.foreach_get("uv", uvs)
    return charts, uvs


def select_charts(obj, wanted):
    charts, _ = chart_state(obj.data)
    obj.data.polygons.foreach_set("select", np.isin(charts, list(wanted)))
    select_only(obj)


plate = max(objs, key=lambda o: len(o.data.polygons) if o.data.users == 1 else 0)
me = plate.data
charts, uvs = chart_state(me)
co = np.zeros(len(me.vertices) * 3, dtype=np.float32)
me.vertices.foreach_get("co", co)
co = np.round(co.reshape(-1, 3), 6)
loops = np.zeros(len(me.loops), dtype=np.int32)
me.loops.foreach_get("vertex_index", loops)
points = {}
for poly in range(len(me.polygons)):
    for v in loops[poly * 3 : poly * 3 + 3]:
        points.setdefault(tuple(co[v]), set()).add(int(charts[poly]))
pairs = sorted({(a, b) for s in points.values() for a in s for b in s if a < b})
merged = None
refusals = []
for a, b in pairs[:8]:
    select_charts(plate, {a, b})
    try:
        assert bpy.ops.cadmesh.edit_charts(edit="MERGE") == {"FINISHED"}
        merged = (a, b)
        break
    except RuntimeError as e:
        refusals.append(str(e))
after_charts, after_uvs = chart_state(plate.data)
report["charts"] = {
    "part": plate["cadmesh_part"],
    "before": len(set(charts.tolist())),
    "after": len(set(after_charts.tolist())),
    "merged": merged,
    "uvs_changed": bool(len(after_uvs) != len(uvs) or np.abs(after_uvs - uvs).max() > 0),
    "refusals_before_a_merge": refusals,
}
select_charts(plate, set(after_charts.tolist()))
_, kept = chart_state(plate.data)
try:
    bpy.ops.cadmesh.edit_charts(edit="MERGE")
    report["charts"]["merge_all"] = "accepted"
except RuntimeError as e:
    report["charts"]["merge_all"] = str(e)
_, now = chart_state(plate.data)
report["charts"]["refused_kept_uvs"] = bool(len(now) == len(kept) and np.abs(now - kept).max() == 0)

# Another client re-tessellates a part (here through the add-on's own API module, as the CLI
# would): Sync pulls exactly that mesh.
other = cm_api.Daemon(server)
victim = min(objs, key=lambda o: len(o.data.polygons))
before_sync = {o.data.name: len(o.data.polygons) for o in objs}
other.tessellate(
    first["scene_id"],
    cm_pb.Selector(parts=cm_pb.PartIds(ids=[victim["cadmesh_part"]])),
    cm_pb.TessellationParams(relative=0.0002, angular_tolerance=5),
)
other.close()
assert bpy.ops.cadmesh.sync() == {"FINISHED"}
report["sync"] = {
    "part": victim["cadmesh_part"],
    "changed": sorted(
        {o["cadmesh_part"] for o in objs if len(o.data.polygons) != before_sync[o.data.name]}
    ),
}

# A triangle count per part: the daemon searches the part's chord, its mesh is replaced.
select_only(victim)
assert bpy.ops.cadmesh.retessellate(
    target="SELECTED", chord_mode="TRIANGLES", triangles=900, angle=20
) == {"FINISHED"}
report["part_triangles"] = {"part": victim["cadmesh_part"], "polygons": len(victim.data.polygons)}

# A game-ready file from the daemon's cache: two levels, merged by material.
exported = os.path.splitext(out_path)[0] + "-export.glb"
assert bpy.ops.cadmesh.export(
    filepath=exported, file_format="GLB", lods=2, structure="BY_MATERIAL"
) == {"FINISHED"}
report["export"] = {"path": exported, "scene_id": victim["cadmesh_scene"]}

# "Exact normals" off: Blender's own smooth normals, no custom split normals on any mesh.
known = set(bpy.data.meshes)
assert bpy.ops.import_scene.cadmesh(filepath=files[0], exact_normals=False) == {"FINISHED"}
plain = [m for m in bpy.data.meshes if m not in known]
report["own_normals"] = {
    "meshes": len(plain),
    "with_custom_normals": sum(1 for m in plain if m.has_custom_normals),
}

# Errors are reports (RuntimeError from bpy.ops), and nothing half-built is left.
junk = os.path.join(os.path.dirname(out_path), "notes.step")
with open(junk, "w") as f:
    f.write("not ISO 10303-21\n")
count = len(bpy.data.objects)
errors = {}
try:
    bpy.ops.import_scene.cadmesh(filepath=junk)
except RuntimeError as e:
    errors["not_step"] = str(e)
prefs.server_url = "http://127.0.0.1:9"
try:
    bpy.ops.import_scene.cadmesh(filepath=files[0])
except RuntimeError as e:
    errors["daemon_down"] = str(e)
report["errors"] = errors
report["objects_unchanged_by_errors"] = len(bpy.data.objects) == count

with open(out_path, "w") as f:
    json.dump(report, f, indent=1)
