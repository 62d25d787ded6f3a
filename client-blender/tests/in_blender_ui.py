"""Runs in Blender with its whole user interface (a virtual X display; tests/tests/blender.rs
starts it with xvfb-run against a real cadmeshd), the way a person uses the add-on: the import
runs modally on its thread with the phase in the status bar, Esc (a simulated key press)
cancels an import on the daemon, and the sidebar is drawn for a selected part. Screenshots of
the window are saved along the way; what it saw is written as JSON.

xvfb-run -a -s "-screen 0 1600x900x24" blender --factory-startup --enable-event-simulate \
    --python-exit-code 1 -P in_blender_ui.py -- ZIP SERVER OUT_DIR SMALL_FILE BIG_FILE
"""

import json
import os
import sys
import time
import traceback

import bpy

zip_path, server, out_dir, small, big = sys.argv[sys.argv.index("--") + 1 :]
report = {"status_texts": [], "screenshots": [], "steps": []}


def save_report():
    with open(os.path.join(out_dir, "report.json"), "w") as f:
        json.dump(report, f, indent=1)


def window_context():
    window = bpy.context.window_manager.windows[0]
    area = next(a for a in window.screen.areas if a.type == "VIEW_3D")
    region = next(r for r in area.regions if r.type == "WINDOW")
    return window, area, region


def screenshot(name):
    path = os.path.join(out_dir, name)
    window, area, _ = window_context()
    # Properties set from Python do not redraw the regions showing them by themselves.
    for a in window.screen.areas:
        a.tag_redraw()
    bpy.ops.wm.redraw_timer(type="DRAW_WIN_SWAP", iterations=1)
    with bpy.context.temp_override(window=window, area=area):
        bpy.ops.screen.screenshot(filepath=path)
    report["screenshots"].append(path)


def cadmesh_collections():
    return [c for c in bpy.data.collections if "cadmesh_scene" in c]


def start_import(path):
    window, area, region = window_context()
    with bpy.context.temp_override(window=window, area=area, region=region):
        return bpy.ops.import_scene.cadmesh("EXEC_DEFAULT", filepath=path)


def show_sidebar():
    """Opens the 3D view's sidebar on the cadmesh tab and frames the selection."""
    window, area, region = window_context()
    space = area.spaces.active
    space.show_region_ui = True
    space.shading.type = "SOLID"
    space.shading.color_type = "MATERIAL"
    with bpy.context.temp_override(window=window, area=area, region=region):
        bpy.ops.view3d.view_selected()


def click_sidebar_tab(from_top):
    """Clicks the sidebar's tab `from_top` pixels below the region's top, in the tab strip at
    its right edge, as a user picks a tab (Blender 3.4 has no Python setter for the active
    tab). Factory settings, 1600x900: Item, Tool, View, then cadmesh at about 170."""
    window, area, _ = window_context()
    ui = next(r for r in area.regions if r.type == "UI")
    x, y = ui.x + ui.width - 10, ui.y + ui.height - from_top
    window.event_simulate(type="MOUSEMOVE", value="NOTHING", x=x, y=y)
    window.event_simulate(type="LEFTMOUSE", value="PRESS", x=x, y=y)
    window.event_simulate(type="LEFTMOUSE", value="RELEASE", x=x, y=y)


def dismiss_splash():
    window, _, _ = window_context()
    window.event_simulate(type="MOUSEMOVE", value="NOTHING", x=200, y=200)
    window.event_simulate(type="ESC", value="PRESS")
    window.event_simulate(type="ESC", value="RELEASE")


# The steps, each run from a timer so Blender's event loop (and the modal operator) turns.
def steps():
    bpy.ops.preferences.addon_install(filepath=zip_path, overwrite=True)
    bpy.ops.preferences.addon_enable(module="cadmesh_blender")
    prefs = bpy.context.preferences.addons["cadmesh_blender"].preferences
    prefs.server_url = server
    for obj in list(bpy.data.objects):
        bpy.data.objects.remove(obj)
    dismiss_splash()
    yield 0.5

    # 1. The big file, cancelled with Esc while the daemon works on it (its import takes
    # seconds); the status bar shows the phase meanwhile.
    started = start_import(big)
    report["steps"].append({"big_import_started": list(started)})
    yield 1.5
    screenshot("importing.png")
    window, _, _ = window_context()
    window.event_simulate(type="ESC", value="PRESS")
    window.event_simulate(type="ESC", value="RELEASE")
    yield 3.0
    report["after_cancel"] = {
        "collections": len(cadmesh_collections()),
        "objects": len(bpy.data.objects),
    }

    # 2. The small file, imported from the UI path to the end.
    start_import(small)
    deadline = time.monotonic() + 120
    while not cadmesh_collections() and time.monotonic() < deadline:
        yield 0.1
    collections = cadmesh_collections()
    report["small_import"] = {
        "collections": len(collections),
        "objects": len(collections[0].all_objects) if collections else 0,
    }
    yield 0.3

    # 3. A part selected, the sidebar's cadmesh tab open: what a user sees.
    meshes = [o for o in bpy.data.objects if o.type == "MESH"]
    meshes.sort(key=lambda o: -len(o.data.polygons))
    for o in bpy.data.objects:
        o.select_set(False)
    meshes[0].select_set(True)
    bpy.context.view_layer.objects.active = meshes[0]
    show_sidebar()
    yield 0.5
    click_sidebar_tab(170)
    yield 0.5
    screenshot("sidebar.png")
    report["sidebar_part"] = meshes[0].data.name
    report["sidebar_triangles"] = len(meshes[0].data.polygons)

    # 4. A finer tolerance in the sidebar's fields, then what its "Re-tessellate selected"
    # button runs (the operator with the fields' values).
    before = len(meshes[0].data.polygons)
    settings = bpy.context.scene.cadmesh
    settings.chord_mode, settings.relative = "RELATIVE", 0.0005
    yield 0.5
    screenshot("sidebar-fields.png")
    window, area, region = window_context()
    with bpy.context.temp_override(window=window, area=area, region=region):
        bpy.ops.cadmesh.retessellate(
            target="SELECTED",
            chord_mode=settings.chord_mode,
            relative=settings.relative,
            angle=settings.angle,
        )
    yield 0.5
    report["retessellated"] = {"before": before, "after": len(meshes[0].data.polygons)}
    screenshot("sidebar-finer.png")


def driver(gen):
    def tick():
        try:
            delay = next(gen)
            return delay
        except StopIteration:
            report["finished"] = True
        except Exception:
            report["error"] = traceback.format_exc()
        save_report()
        bpy.ops.wm.quit_blender()
        return None

    return tick


bpy.app.timers.register(driver(steps()), first_interval=1.0)
