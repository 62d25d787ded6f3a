"""Runs inside headless Blender (tests/tests/blender.rs): an import during which the daemon is
killed must end in a report and add nothing to the file.

blender -b --factory-startup --python-exit-code 1 -P in_blender_interrupted.py \
    -- ZIP SERVER OUT.json FILE
"""

import json
import sys

import bpy

zip_path, server, out_path, step = sys.argv[sys.argv.index("--") + 1 :]
bpy.ops.preferences.addon_install(filepath=zip_path, overwrite=True)
bpy.ops.preferences.addon_enable(module="cadmesh_blender")
bpy.context.preferences.addons["cadmesh_blender"].preferences.server_url = server
before = (len(bpy.data.objects), len(bpy.data.meshes), len(bpy.data.collections))
with open(out_path + ".started", "w") as f:
    f.write("importing\n")
error = None
try:
    bpy.ops.import_scene.cadmesh(filepath=step)
except RuntimeError as e:
    error = str(e)
after = (len(bpy.data.objects), len(bpy.data.meshes), len(bpy.data.collections))
with open(out_path, "w") as f:
    json.dump({"error": error, "unchanged": before == after}, f)
