"""The add-on's operators: test the connection, import a CAD file through the daemon,
re-tessellate parts in place."""

import os
import threading
from concurrent.futures import ThreadPoolExecutor, as_completed

import bpy
import numpy as np
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty
from bpy_extras.io_utils import ExportHelper, ImportHelper
from cadmesh.v1 import cadmesh_pb2 as pb

from . import api, build

CHORD_MODES = [
    ("OWN", "Each part's own", "Keep each part's parameters (the defaults for a new file)"),
    ("RELATIVE", "Relative", "Chord as a fraction of each part's size"),
    ("ABSOLUTE", "Chord (mm)", "Chord tolerance in millimetres (model units)"),
    ("TRIANGLES", "Triangles per part", "Each part meshed to about this many triangles"),
]


def prefs(context):
    return context.preferences.addons[__package__].preferences


def connect(context) -> api.Daemon:
    p = prefs(context)
    return api.Daemon(p.server_url, p.token, p.ca_file)


def params_of(op):
    """The operator's tessellation fields as a message, or None to keep each part's own."""
    if op.chord_mode == "OWN":
        return None
    params = pb.TessellationParams(angular_tolerance=op.angle, max_edge_length=op.max_edge)
    if op.chord_mode == "RELATIVE":
        params.relative = op.relative
    elif op.chord_mode == "ABSOLUTE":
        params.absolute = op.chord
    # TRIANGLES: the daemon searches each part's chord (TessellateRequest.part_triangles).
    return params


def part_triangles_of(op) -> int:
    """The triangle count per part the operator asks for, or 0."""
    return op.triangles if op.chord_mode == "TRIANGLES" else 0


class TessellationFields:
    chord_mode: EnumProperty(name="Tolerance", items=CHORD_MODES, default="OWN")
    relative: FloatProperty(name="Relative chord", default=0.002, min=1e-6, max=0.5, precision=4)
    chord: FloatProperty(name="Chord (mm)", default=0.1, min=1e-6, precision=3)
    angle: FloatProperty(name="Angle (°)", default=20.0, min=0.1, max=90.0)
    triangles: IntProperty(name="Triangles per part", default=5000, min=1, max=10**9)
    max_edge: FloatProperty(
        name="Max edge",
        description="Largest triangle edge in the CAD file's units (mm, usually); 0 for none",
        default=0.0,
        min=0.0,
        precision=3,
    )


class CADMESH_OT_test_connection(bpy.types.Operator):
    bl_idname = "cadmesh.test_connection"
    bl_label = "Test connection"
    bl_description = "Ask the daemon whether it answers, and its version"

    def execute(self, context):
        try:
            d = connect(context)
            version = d.health()
            d.close()
        except (api.DaemonError, OSError) as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        self.report({"INFO"}, f"cadmeshd {version} answers at {prefs(context).server_url}")
        return {"FINISHED"}


def fetch_meshes(daemon, scene_pb, part_ids, on_progress):
    """part id → MeshData for `part_ids`, several at a time (each is one FetchMesh; the
    channel is shared, and the daemon answers cached meshes without waiting for a worker)."""
    out = {}
    with ThreadPoolExecutor(max_workers=8) as pool:
        futures = {pool.submit(daemon.mesh, scene_pb.scene_id, pid): pid for pid in part_ids}
        for k, f in enumerate(as_completed(futures)):
            out[futures[f]] = f.result()
            on_progress("meshes", (k + 1) / max(len(part_ids), 1))
    return out


class Fetched:
    """What an import brings from the daemon before anything is added to the file."""

    def __init__(self, imported, scene_pb, datas, warnings):
        self.imported, self.scene_pb, self.datas, self.warnings = (
            imported,
            scene_pb,
            datas,
            warnings,
        )


def fetch_scene(daemon, path, params, uv, on_progress, part_triangles=0) -> Fetched:
    """Import, mesh at the options, and fetch every part's mesh (no Blender data touched: this
    may run on a thread)."""
    if not os.path.isfile(path):
        raise api.DaemonError(f"{path}: no such file")
    imported = daemon.import_file(path, lambda ph, f: on_progress(f"import: {ph}", f))
    result = daemon.tessellate(
        imported.scene.scene_id,
        pb.Selector(all=True),
        params,
        uv,
        lambda ph, f: on_progress(f"meshing: {ph}", f),
        part_triangles=part_triangles,
    )
    scene_pb = daemon.scene(imported.scene.scene_id)
    # A part that could not be meshed (reported as a warning) has no mesh to fetch.
    ids = [p.part_id for p in result.parts if p.triangles > 0]
    datas = fetch_meshes(daemon, scene_pb, ids, on_progress)
    notes = [f"skipped {f}" for f in result.failures]
    if part_triangles:
        notes += list(result.warnings)
    return Fetched(imported, scene_pb, datas, notes)


def materialize(context, fetched: Fetched, path: str, exact_normals: bool = True):
    """Adds the fetched scene to the file: meshes, then its collection and objects."""
    scene_pb = fetched.scene_pb
    unit = scene_pb.unit_to_meter or 0.001
    parts = {p.part_id: p for p in scene_pb.parts}
    meshes = {}
    for pid, data in fetched.datas.items():
        me = bpy.data.meshes.new(parts[pid].name or pid)
        build.fill_mesh(me, data, parts[pid], scene_pb, unit, exact_normals)
        meshes[pid] = me
    collection = bpy.data.collections.new(os.path.basename(scene_pb.source_name or path))
    context.scene.collection.children.link(collection)
    collection[build.SCENE_PROP] = scene_pb.scene_id
    # Whether the daemon had the scene already (no STEP read), for scripts and tests.
    collection["cadmesh_import_cached"] = fetched.imported.cached
    build.build_scene(scene_pb, meshes, collection)
    cached = " (from the daemon's cache)" if fetched.imported.cached else ""
    return f"imported {len(scene_pb.nodes)} nodes, {len(meshes)} parts{cached}"


class IMPORT_SCENE_OT_cadmesh(bpy.types.Operator, ImportHelper, TessellationFields):
    """Import a STEP file through cadmeshd: its hierarchy, parts shared by their occurrences,
    CAD colours, UVs"""

    bl_idname = "import_scene.cadmesh"
    bl_label = "Import CAD (cadmesh)"
    bl_options = {"REGISTER", "UNDO", "PRESET"}

    filename_ext = ".step"
    filter_glob: StringProperty(
        default="*.step;*.stp;*.step.gz;*.stp.gz;*.igs;*.iges;*.brep;*.zip", options={"HIDDEN"}
    )
    uvs: BoolProperty(name="UVs", default=True)
    exact_normals: BoolProperty(
        name="Exact normals",
        description="Custom split normals from the B-rep where Blender's own smooth normals "
        "differ; off, Blender's own (a million-triangle part loads about three times faster)",
        default=True,
    )
    uv_resolution: IntProperty(name="UV atlas", default=1024, min=64, max=16384)
    lightmap: IntProperty(name="Lightmap atlas (0: none)", default=0, min=0, max=16384)

    def tessellation_options(self):
        uv = pb.UvOptions(
            disabled=not self.uvs,
            resolution=self.uv_resolution,
            lightmap_resolution=self.lightmap,
        )
        return params_of(self), uv

    def finish(self, context, fetched: Fetched, path: str):
        # Everything arrived: only now is anything added to the file (a failure before leaves
        # no half-built hierarchy behind).
        for w in fetched.warnings:
            self.report({"WARNING"}, w)
        self.report({"INFO"}, materialize(context, fetched, path, self.exact_normals))
        return {"FINISHED"}

    def execute(self, context):
        path = os.path.abspath(bpy.path.abspath(self.filepath))
        if not bpy.app.background and context.window is not None:
            return self.start_modal(context, path)
        # Scripts and headless Blender: at once, with the window manager's progress.
        wm = context.window_manager
        wm.progress_begin(0, 100)
        daemon = None
        try:
            daemon = connect(context)
            params, uv = self.tessellation_options()
            fetched = fetch_scene(
                daemon,
                path,
                params,
                uv,
                lambda ph, f: wm.progress_update(int(100 * f)),
                part_triangles_of(self),
            )
        except (api.DaemonError, OSError, ValueError) as e:
            self.report({"ERROR"}, f"cadmesh: {e}")
            return {"CANCELLED"}
        finally:
            wm.progress_end()
            if daemon:
                daemon.close()
        return self.finish(context, fetched, path)

    # From the UI: the daemon is asked on a thread, Blender stays responsive, the status bar
    # shows the phase, and Esc cancels (closing the channel cancels the call on the daemon).
    def start_modal(self, context, path):
        try:
            self._daemon = connect(context)
        except (api.DaemonError, OSError) as e:
            self.report({"ERROR"}, f"cadmesh: {e}")
            return {"CANCELLED"}
        self._path = path
        self._state = {"phase": "starting", "fraction": 0.0, "done": False}
        params, uv = self.tessellation_options()

        def work():
            try:
                self._state["result"] = fetch_scene(
                    self._daemon, path, params, uv, self._progress, part_triangles_of(self)
                )
            except (api.DaemonError, OSError, ValueError) as e:
                self._state["error"] = str(e)
            self._state["done"] = True

        self._thread = threading.Thread(target=work, daemon=True)
        self._thread.start()
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.1, window=context.window)
        wm.progress_begin(0, 100)
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def _progress(self, phase, fraction):
        self._state["phase"], self._state["fraction"] = phase, fraction

    def _stop_modal(self, context):
        wm = context.window_manager
        wm.event_timer_remove(self._timer)
        wm.progress_end()
        context.workspace.status_text_set(None)
        self._daemon.close()

    def modal(self, context, event):
        if event.type == "ESC":
            self._state["cancelled"] = True
            self._daemon.close()
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        state = self._state
        context.window_manager.progress_update(int(100 * state["fraction"]))
        name = os.path.basename(self._path)
        context.workspace.status_text_set(
            f"cadmesh: {name}: {state['phase']} {100 * state['fraction']:.0f} % (Esc cancels)"
        )
        if not state["done"]:
            return {"RUNNING_MODAL"}
        self._stop_modal(context)
        if state.get("cancelled"):
            self.report({"WARNING"}, f"cadmesh: import of {name} cancelled")
            return {"CANCELLED"}
        if "error" in state:
            self.report({"ERROR"}, f"cadmesh: {state['error']}")
            return {"CANCELLED"}
        return self.finish(context, state["result"], self._path)


TARGETS = [
    ("SELECTED", "Selected", "The parts of the selected objects"),
    ("TYPE", "Same type", "Every part of the same type as the active object's"),
    ("MATERIAL", "Same material", "Every part of the active object's colour"),
    ("ALL", "All", "Every part of the scene"),
]


class CADMESH_OT_retessellate(bpy.types.Operator, TessellationFields):
    """Re-tessellate parts through cadmeshd; only their meshes are replaced, in place"""

    bl_idname = "cadmesh.retessellate"
    bl_label = "Re-tessellate"
    bl_options = {"REGISTER", "UNDO"}

    target: EnumProperty(name="Apply to", items=TARGETS, default="SELECTED")

    @classmethod
    def poll(cls, context):
        return any(build.PART_PROP in o for o in context.selected_objects)

    def execute(self, context):
        chosen = [o for o in context.selected_objects if build.PART_PROP in o]
        active = context.active_object if context.active_object in chosen else chosen[0]
        scene_id = active[build.SCENE_PROP]
        part = active[build.PART_PROP]
        if self.target == "SELECTED":
            ids = sorted({o[build.PART_PROP] for o in chosen if o[build.SCENE_PROP] == scene_id})
            selector = pb.Selector(parts=pb.PartIds(ids=ids))
        elif self.target == "TYPE":
            selector = pb.Selector(same_type_as=part)
        elif self.target == "MATERIAL":
            selector = pb.Selector(same_material_as=part)
        else:
            selector = pb.Selector(all=True)
        params = params_of(self) or pb.TessellationParams(
            relative=self.relative, angular_tolerance=self.angle
        )
        wm = context.window_manager
        wm.progress_begin(0, 100)
        daemon = None
        try:
            daemon = connect(context)
            result = daemon.tessellate(
                scene_id, selector, params, part_triangles=part_triangles_of(self)
            )
            scene_pb = daemon.scene(scene_id)
            changed = [p.part_id for p in result.parts if p.triangles > 0]
            datas = fetch_meshes(
                daemon, scene_pb, changed, lambda ph, f: wm.progress_update(int(100 * f))
            )
        except (api.DaemonError, ValueError) as e:
            self.report({"ERROR"}, f"cadmesh: {e}")
            return {"CANCELLED"}
        finally:
            wm.progress_end()
            if daemon:
                daemon.close()
        unit = scene_pb.unit_to_meter or 0.001
        parts = {p.part_id: p for p in scene_pb.parts}
        replaced = 0
        for me in bpy.data.meshes:
            pid = me.get(build.PART_PROP)
            if pid in datas and any(
                o.get(build.SCENE_PROP) == scene_id for o in bpy.data.objects if o.data == me
            ):
                build.fill_mesh(me, datas[pid], parts[pid], scene_pb, unit)
                replaced += 1
        triangles = sum(p.triangles for p in result.parts)
        for w in result.warnings:
            self.report({"WARNING"}, w)
        self.report(
            {"INFO"},
            f"re-tessellated {len(changed)} part(s), {replaced} mesh(es) replaced, "
            f"{triangles} triangles",
        )
        return {"FINISHED"}


class CADMESH_OT_sync(bpy.types.Operator):
    """Pull the parts other clients (the CLI, another Blender, the browser editor) changed
    since this file got them: only meshes whose revision on the daemon differs are fetched"""

    bl_idname = "cadmesh.sync"
    bl_label = "Sync with cadmeshd"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        here = {}
        for me in bpy.data.meshes:
            users = [o for o in bpy.data.objects if o.data == me and build.SCENE_PROP in o]
            if users and build.PART_PROP in me:
                here.setdefault(users[0][build.SCENE_PROP], []).append(me)
        if not here:
            self.report({"INFO"}, "cadmesh: nothing imported through cadmesh in this file")
            return {"CANCELLED"}
        daemon = None
        updated = 0
        try:
            daemon = connect(context)
            for scene_id, meshes in here.items():
                scene_pb = daemon.scene(scene_id)
                parts = {p.part_id: p for p in scene_pb.parts}
                stale = [
                    me
                    for me in meshes
                    if me[build.PART_PROP] in parts
                    and parts[me[build.PART_PROP]].revision != me.get(build.REVISION_PROP)
                ]
                datas = fetch_meshes(
                    daemon, scene_pb, sorted({me[build.PART_PROP] for me in stale}), lambda *_: None
                )
                unit = scene_pb.unit_to_meter or 0.001
                for me in stale:
                    pid = me[build.PART_PROP]
                    build.fill_mesh(me, datas[pid], parts[pid], scene_pb, unit)
                    updated += 1
        except (api.DaemonError, ValueError) as e:
            self.report({"ERROR"}, f"cadmesh: {e}")
            return {"CANCELLED"}
        finally:
            if daemon:
                daemon.close()
        self.report({"INFO"}, f"cadmesh: {updated} mesh(es) brought up to date")
        return {"FINISHED"}


CHART_EDITS = [
    ("MERGE", "Merge charts", "The charts of the selected faces become one"),
    ("SPLIT", "Split chart", "The charts of the selected faces go back to their B-rep faces"),
    ("RESET", "Reset UVs", "Forget this part's chart edits"),
    ("REPACK", "Repack", "Pack the charts again at this atlas size and padding"),
]


class CADMESH_OT_edit_charts(bpy.types.Operator):
    """Edit the UV charts of the active part through cadmeshd (select faces in Edit Mode)"""

    bl_idname = "cadmesh.edit_charts"
    bl_label = "Edit charts"
    bl_options = {"REGISTER", "UNDO"}

    edit: EnumProperty(name="Edit", items=CHART_EDITS, default="MERGE")
    resolution: IntProperty(name="Atlas", default=1024, min=64, max=16384)
    padding: IntProperty(name="Padding", default=4, min=0, max=64)

    @classmethod
    def poll(cls, context):
        o = context.active_object
        return o is not None and o.type == "MESH" and build.PART_PROP in o

    def execute(self, context):
        obj = context.active_object
        me = obj.data
        was_editing = obj.mode == "EDIT"
        if was_editing:
            bpy.ops.object.mode_set(mode="OBJECT")
        try:
            return self.run(context, obj, me)
        finally:
            if was_editing:
                bpy.ops.object.mode_set(mode="EDIT")

    def run(self, context, obj, me):
        attr = me.attributes.get(build.CHART_ATTR)
        if attr is None:
            self.report({"ERROR"}, "cadmesh: this part has no UV charts (import it with UVs)")
            return {"CANCELLED"}
        charts = np.zeros(len(me.polygons), dtype=np.int32)
        attr.data.foreach_get("value", charts)
        chosen = np.zeros(len(me.polygons), dtype=bool)
        me.polygons.foreach_get("select", chosen)
        ids = sorted({int(c) for c in charts[chosen]})
        if self.edit == "MERGE" and len(ids) < 2:
            self.report({"ERROR"}, "cadmesh: select faces of at least two charts to merge")
            return {"CANCELLED"}
        if self.edit == "SPLIT" and not ids:
            self.report({"ERROR"}, "cadmesh: select faces of the chart to split")
            return {"CANCELLED"}
        scene_id, part = obj[build.SCENE_PROP], obj[build.PART_PROP]
        options = None
        if self.edit == "REPACK":
            options = pb.UvOptions(resolution=self.resolution)
            options.padding.value = self.padding
        daemon = None
        try:
            daemon = connect(context)
            result = daemon.edit_charts(
                scene_id,
                part,
                merge=ids if self.edit == "MERGE" else None,
                split=ids if self.edit == "SPLIT" else None,
                reset=self.edit == "RESET",
                options=options,
            )
            scene_pb = daemon.scene(scene_id)
            data = daemon.mesh(scene_id, part)
        except (api.DaemonError, ValueError) as e:
            # A refused merge changes nothing: the UVs stay as they were.
            self.report({"ERROR"}, f"cadmesh: {e}")
            return {"CANCELLED"}
        finally:
            if daemon:
                daemon.close()
        parts = {p.part_id: p for p in scene_pb.parts}
        build.fill_mesh(me, data, parts[part], scene_pb, scene_pb.unit_to_meter or 0.001)
        self.report({"INFO"}, f"{len(result.charts)} charts now")
        return {"FINISHED"}


HIDDEN_MODES = [
    ("OFF", "Keep all", "Every occurrence is written"),
    ("PARTS", "Drop hidden parts", "Occurrences no view from outside reaches are left out"),
    ("FACES", "Drop hidden parts and faces", "Those, and B-rep faces no view reaches"),
]
STRUCTURES = [
    ("OFF", "Keep parts", "One node per occurrence, the CAD hierarchy"),
    ("BY_MATERIAL", "Merge by material", "One mesh per material: the fewest draw calls"),
    ("ALL", "Merge into one mesh", "One mesh, a material slot per material"),
    ("FLATTEN", "Flatten", "Every occurrence under one root"),
]


class CADMESH_OT_export(bpy.types.Operator, ExportHelper):
    """Write the active object's CAD scene as a game-ready file, made by cadmeshd from its
    cache: levels of detail from the B-rep, hidden geometry left out, parts merged (or a
    saved export profile)"""

    bl_idname = "cadmesh.export"
    bl_label = "Export game-ready (cadmesh)"
    bl_options = {"REGISTER"}

    filename_ext = ".glb"
    filter_glob: StringProperty(default="*.glb;*.fbx", options={"HIDDEN"})
    file_format: EnumProperty(
        name="Format",
        items=[("GLB", "glTF binary (.glb)", ""), ("FBX", "FBX 7.4 (.fbx)", "")],
        default="GLB",
    )
    lods: IntProperty(name="Levels of detail", default=1, min=1, max=8)
    hidden: EnumProperty(name="Hidden geometry", items=HIDDEN_MODES, default="OFF")
    structure: EnumProperty(name="Structure", items=STRUCTURES, default="OFF")
    profile: StringProperty(
        name="Profile",
        default="",
        description="A saved export profile of the scene (its options replace the ones above)",
    )

    @classmethod
    def poll(cls, context):
        return context.active_object is not None and build.SCENE_PROP in context.active_object

    def check(self, context):
        # The extension follows the format, as Blender's own exporters do.
        ext = ".fbx" if self.file_format == "FBX" else ".glb"
        if self.filename_ext != ext:
            self.filename_ext = ext
            self.filepath = os.path.splitext(self.filepath)[0] + ext
            return True
        return False

    def request(self) -> pb.ExportRequest:
        fmt = pb.FORMAT_FBX if self.file_format == "FBX" else pb.FORMAT_GLB
        if self.profile.strip():
            return pb.ExportRequest(format=fmt, profile=self.profile.strip())
        r = pb.ExportRequest(format=fmt, lods=self.lods)
        if self.hidden != "OFF":
            r.hidden.mode = pb.HIDDEN_MODE_PARTS if self.hidden == "PARTS" else pb.HIDDEN_MODE_FACES
        if self.structure == "FLATTEN":
            r.structure.flatten = True
        elif self.structure != "OFF":
            r.structure.merge = (
                pb.MERGE_MODE_BY_MATERIAL if self.structure == "BY_MATERIAL" else pb.MERGE_MODE_ALL
            )
        return r

    def execute(self, context):
        scene_id = context.active_object[build.SCENE_PROP]
        path = os.path.abspath(bpy.path.abspath(self.filepath))
        wm = context.window_manager
        wm.progress_begin(0, 100)
        daemon = None
        try:
            daemon = connect(context)
            header = daemon.export(
                scene_id, path, self.request(), lambda ph, f: wm.progress_update(int(100 * f))
            )
        except (api.DaemonError, OSError) as e:
            self.report({"ERROR"}, f"cadmesh: {e}")
            return {"CANCELLED"}
        finally:
            wm.progress_end()
            if daemon:
                daemon.close()
        said = f"wrote {path}"
        if header.lod_triangles:
            said += f"; triangles per level {' / '.join(map(str, header.lod_triangles))}"
        if header.HasField("structure"):
            s = header.structure
            said += f"; draw calls {s.draw_calls_before} -> {s.draw_calls_after}"
        if header.HasField("hidden"):
            said += f"; {len(header.hidden.occurrences)} hidden occurrence(s) left out"
        self.report({"INFO"}, said)
        return {"FINISHED"}


def menu_export(self, context):
    self.layout.operator(
        CADMESH_OT_export.bl_idname, text="Game-ready (cadmesh daemon) (.glb, .fbx)"
    )


def menu_import(self, context):
    self.layout.operator(
        IMPORT_SCENE_OT_cadmesh.bl_idname, text="CAD (cadmesh daemon) (.step, .stp, .step.gz)"
    )


CLASSES = (
    CADMESH_OT_test_connection,
    IMPORT_SCENE_OT_cadmesh,
    CADMESH_OT_export,
    CADMESH_OT_retessellate,
    CADMESH_OT_edit_charts,
    CADMESH_OT_sync,
)
