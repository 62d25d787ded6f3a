"""The add-on's preferences and its sidebar tab in the 3D view."""

import os

import bpy
from bpy.props import StringProperty

from . import build, ops


class CadmeshPreferences(bpy.types.AddonPreferences):
    bl_idname = __package__

    server_url: StringProperty(
        name="Server",
        default=os.environ.get("CADMESH_SERVER", "http://127.0.0.1:50551"),
        description="cadmeshd's address (CADMESH_SERVER fills the default)",
    )
    token: StringProperty(
        name="Token",
        default=os.environ.get("CADMESH_TOKEN", ""),
        subtype="PASSWORD",
        description="Bearer token, when the daemon has one (CADMESH_TOKEN)",
    )
    ca_file: StringProperty(
        name="CA certificate",
        default=os.environ.get("CADMESH_CA_CERT", ""),
        subtype="FILE_PATH",
        description="PEM file to trust for an https:// server (CADMESH_CA_CERT)",
    )

    def draw(self, context):
        col = self.layout.column()
        col.prop(self, "server_url")
        col.prop(self, "token")
        col.prop(self, "ca_file")
        col.operator("cadmesh.test_connection")


class CadmeshSidebarSettings(bpy.types.PropertyGroup, ops.TessellationFields):
    """The sidebar's tessellation fields (per Blender scene), given to its buttons."""


class VIEW3D_PT_cadmesh(bpy.types.Panel):
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "cadmesh"
    bl_label = "cadmesh"

    def draw(self, context):
        layout = self.layout
        obj = context.active_object
        if obj is None or build.PART_PROP not in obj:
            layout.label(text="Select an object imported with cadmesh.")
            return
        me = obj.data
        box = layout.box()
        box.label(text=f"Part: {me.name if me else '?'}")
        users = sum(1 for o in bpy.data.objects if o.data == me) if me else 0
        box.label(text=f"Instances here: {users}")
        if me is not None and hasattr(me, "polygons"):
            box.label(text=f"Triangles: {len(me.polygons):,}")
        settings = context.scene.cadmesh
        col = layout.column(align=True)
        col.label(text="Tolerance:")
        col.prop(settings, "chord_mode", text="")
        if settings.chord_mode == "RELATIVE":
            col.prop(settings, "relative")
        elif settings.chord_mode == "ABSOLUTE":
            col.prop(settings, "chord")
        elif settings.chord_mode == "TRIANGLES":
            col.prop(settings, "triangles")
        if settings.chord_mode != "OWN":
            col.prop(settings, "angle")
            col.prop(settings, "max_edge")
        col = layout.column(align=True)
        for target, text in (
            ("SELECTED", "Re-tessellate selected"),
            ("TYPE", "Same type"),
            ("MATERIAL", "Same material"),
            ("ALL", "All"),
        ):
            op = col.operator("cadmesh.retessellate", text=text)
            op.target = target
            for field in ("chord_mode", "relative", "chord", "angle", "triangles", "max_edge"):
                setattr(op, field, getattr(settings, field))
        layout.operator("cadmesh.sync", text="Sync (others' changes)")
        layout.operator("cadmesh.export", text="Export game-ready…")
        layout.label(text="UV charts (select faces in Edit Mode):")
        col = layout.column(align=True)
        for edit, text in (
            ("MERGE", "Merge charts"),
            ("SPLIT", "Split chart"),
            ("RESET", "Reset UVs"),
            ("REPACK", "Repack"),
        ):
            col.operator("cadmesh.edit_charts", text=text).edit = edit


CLASSES = (CadmeshPreferences, CadmeshSidebarSettings, VIEW3D_PT_cadmesh)
