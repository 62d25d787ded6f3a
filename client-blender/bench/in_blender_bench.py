"""Runs inside headless Blender (scripts/bench-blender.sh): imports one scene three ways, each
in a fresh file, and prints the times and the process's memory.

blender -b --factory-startup -P in_blender_bench.py -- ZIP SERVER STEP GLB FBX [PART]

With PART (a one-part STEP file), also the time to load one part of over a million triangles.
"""

import resource
import sys
import time

import bpy
import numpy

args = sys.argv[sys.argv.index("--") + 1 :]
zip_path, server, step, glb, fbx = args[:5]
big = args[5] if len(args) > 5 else None
# Blender 3.4's glTF importer uses numpy.bool, which Debian's numpy 1.24 dropped.
if not hasattr(numpy, "bool"):
    numpy.bool = bool

bpy.ops.preferences.addon_install(filepath=zip_path, overwrite=True)
bpy.ops.preferences.addon_enable(module="cadmesh_blender")
bpy.context.preferences.addons["cadmesh_blender"].preferences.server_url = server


def rss_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def timed(label, run):
    bpy.ops.wm.read_homefile(use_empty=True)
    t0 = time.perf_counter()
    run()
    seconds = time.perf_counter() - t0
    meshes = len(bpy.data.meshes)
    objects = len(bpy.data.objects)
    polys = sum(len(m.polygons) for m in bpy.data.meshes)
    print(
        f"BENCH {label}: {seconds:.2f} s, {objects} objects, {meshes} meshes, "
        f"{polys} polygons in the meshes, peak memory so far {rss_mb():.0f} MB"
    )
    return seconds


# A first round warms Python's imports and the daemon's channel; then ROUNDS rounds, the three
# importers taking turns, each figure the median of its rounds (one run each is too noisy to
# compare: two single runs here gave ratios of 1.18 and 0.93).
ROUNDS = 3
IMPORTERS = [
    ("cadmesh add-on (daemon cache warm)", lambda: bpy.ops.import_scene.cadmesh(filepath=step)),
    (
        "Blender glTF importer (.glb from cadmesh convert)",
        lambda: bpy.ops.import_scene.gltf(filepath=glb),
    ),
    (
        "Blender FBX importer (.fbx from cadmesh convert)",
        lambda: bpy.ops.import_scene.fbx(filepath=fbx),
    ),
]
for label, run in IMPORTERS:
    timed(f"warm-up {label}", run)
times = {label: [] for label, _ in IMPORTERS}
for _ in range(ROUNDS):
    for label, run in IMPORTERS:
        times[label].append(timed(label, run))
median = {label: sorted(t)[len(t) // 2] for label, t in times.items()}
for label, t in times.items():
    shown = ", ".join(f"{x:.2f}" for x in t)
    print(f"BENCH median of {ROUNDS}: {label}: {median[label]:.2f} s ({shown})")
cadmesh, gltf, fbx_s = (median[label] for label, _ in IMPORTERS)
print(
    f"BENCH ratio of medians: add-on / glTF importer {cadmesh / gltf:.2f}, "
    f"add-on / FBX importer {cadmesh / fbx_s:.2f}; peak memory {rss_mb():.0f} MB"
)

# One part of over a million triangles (the shared shell at a chord of 2e-5 of its size and 2°,
# no UVs): the daemon meshes it once, untimed, then a fresh file loads it through the add-on.
if big:
    million = dict(filepath=big, chord_mode="RELATIVE", relative=0.00002, angle=2.0, uvs=False)
    timed(
        "warm-up: the daemon meshes one part finely",
        lambda: bpy.ops.import_scene.cadmesh(**million),
    )
    timed(
        "one part of over 1M triangles (daemon cache warm)",
        lambda: bpy.ops.import_scene.cadmesh(**million),
    )
    timed(
        "the same with Exact normals off (Blender's own smooth normals)",
        lambda: bpy.ops.import_scene.cadmesh(**million, exact_normals=False),
    )

    # Where that part's time goes: the add-on's own steps, timed one by one on the same part.
    from cadmesh_blender import api, build  # noqa: E402

    me = max(bpy.data.meshes, key=lambda m: len(m.polygons))
    scene_id = next(o["cadmesh_scene"] for o in bpy.data.objects if o.data == me)
    daemon = api.Daemon(server)
    scene_pb = daemon.scene(scene_id)
    part_pb = next(p for p in scene_pb.parts if p.part_id == me["cadmesh_part"])
    t0 = time.perf_counter()
    data = daemon.mesh(scene_id, part_pb.part_id)
    t1 = time.perf_counter()
    fresh = bpy.data.meshes.new("bench")
    build.fill_mesh(fresh, data, part_pb, scene_pb, scene_pb.unit_to_meter or 0.001)
    t2 = time.perf_counter()
    print(
        f"BENCH that part step by step: fetch and decode {t1 - t0:.2f} s "
        f"({len(data.indices)} triangles), Blender mesh data {t2 - t1:.2f} s, "
        f"custom split normals {'set' if fresh.has_custom_normals else 'not needed'}"
    )
    daemon.close()
