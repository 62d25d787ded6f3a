"""cadmesh for Blender: import CAD assemblies through a cadmeshd daemon (its shared cache,
its meshes and UVs) and re-tessellate parts in place. No geometry logic here: every call is a
documented cadmesh.v1 RPC."""

import os
import sys

bl_info = {
    "name": "cadmesh",
    "author": "cadmesh",
    "version": (0, 1, 0),
    "blender": (3, 4, 0),
    "location": "File > Import > CAD (cadmesh daemon); View3D > Sidebar > cadmesh",
    "description": "Import STEP through cadmeshd: hierarchy, instanced parts, CAD colours, UVs",
    "category": "Import-Export",
}

# The generated stubs (built into the zip from cadmesh.proto) import themselves as `cadmesh.v1`.
_GEN = os.path.join(os.path.dirname(__file__), "gen")
if _GEN not in sys.path:
    sys.path.insert(0, _GEN)

import bpy  # noqa: E402

from . import ops, ui  # noqa: E402

_CLASSES = ui.CLASSES + ops.CLASSES


def register():
    for c in _CLASSES:
        bpy.utils.register_class(c)
    bpy.types.Scene.cadmesh = bpy.props.PointerProperty(type=ui.CadmeshSidebarSettings)
    bpy.types.TOPBAR_MT_file_import.append(ops.menu_import)
    bpy.types.TOPBAR_MT_file_export.append(ops.menu_export)


def unregister():
    bpy.types.TOPBAR_MT_file_export.remove(ops.menu_export)
    bpy.types.TOPBAR_MT_file_import.remove(ops.menu_import)
    del bpy.types.Scene.cadmesh
    for c in reversed(_CLASSES):
        bpy.utils.unregister_class(c)
