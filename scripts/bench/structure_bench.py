"""Game-ready output, measured (scripts/bench-structure.sh): for each STEP file, cold caches
each time, `convert` plain, with `--remove-hidden parts`, with `--merge by-material`, with both,
and with triangle budgets; per run the draw calls, nodes and triangles the written .glb holds
(read from the file, not from our report), the time over the plain conversion, and for each
budget the triangles the file draws against the target.

Usage: python structure_bench.py CADMESH FILE...
"""

import json
import os
import struct
import subprocess
import sys
import tempfile
import time


def convert(cadmesh, step, out, extra):
    with tempfile.TemporaryDirectory() as data:
        started = time.monotonic()
        r = subprocess.run(
            [
                cadmesh,
                "--quiet",
                "--data-dir",
                data,
                "convert",
                step,
                "-o",
                out,
                "--json",
                *extra,
            ],
            check=True,
            capture_output=True,
            text=True,
        )
        return json.loads(r.stdout), time.monotonic() - started


def glb_counts(path):
    """Draw calls (primitives of the nodes shown at full detail), nodes, meshes and triangles
    drawn, read from the file's JSON chunk."""
    with open(path, "rb") as f:
        raw = f.read()
    (length,) = struct.unpack_from("<I", raw, 12)
    gltf = json.loads(raw[20 : 20 + length])
    alternates = {
        i
        for n in gltf["nodes"]
        for i in n.get("extensions", {}).get("MSFT_lod", {}).get("ids", [])
    }
    draws = triangles = 0
    for i, n in enumerate(gltf["nodes"]):
        if i in alternates or "mesh" not in n:
            continue
        for p in gltf["meshes"][n["mesh"]]["primitives"]:
            draws += 1
            triangles += gltf["accessors"][p["indices"]]["count"] // 3
    return {
        "draw_calls": draws,
        "nodes": len(gltf["nodes"]),
        "meshes": len(gltf["meshes"]),
        "triangles": triangles,
    }


def main(cadmesh, files):
    for step in files:
        print(f"## {os.path.basename(step)}\n")
        with tempfile.TemporaryDirectory() as tmp:
            runs = [
                ("plain", []),
                ("--remove-hidden parts", ["--remove-hidden", "parts"]),
                ("--merge by-material", ["--merge", "by-material"]),
                (
                    "--merge by-material --merge-depth 1",
                    ["--merge", "by-material", "--merge-depth", "1"],
                ),
                (
                    "--remove-hidden parts --merge by-material",
                    ["--remove-hidden", "parts", "--merge", "by-material"],
                ),
            ]
            print(
                "| options | draw calls | nodes | meshes | triangles drawn | wall time | × plain |"
            )
            print("|---|---|---|---|---|---|---|")
            plain_time = None
            for name, extra in runs:
                out = os.path.join(tmp, "out.glb")
                _, seconds = convert(cadmesh, step, out, extra)
                plain_time = plain_time or seconds
                c = glb_counts(out)
                print(
                    f"| {name} | {c['draw_calls']} | {c['nodes']} | {c['meshes']} | {c['triangles']} | "
                    f"{seconds:.2f} s | {seconds / plain_time:.2f}× |"
                )
            print()
            print(
                "| --target-triangles | the file draws | off by | relative chord | trials | search time |"
            )
            print("|---|---|---|---|---|---|")
            for target in (50_000, 200_000, 1_000_000):
                out = os.path.join(tmp, "budget.glb")
                report, _ = convert(
                    cadmesh, step, out, ["--target-triangles", str(target)]
                )
                b = report["export"]["budget"]
                drawn = glb_counts(out)["triangles"]
                note = "" if b["reached"] else " (not reachable: the closest)"
                print(
                    f"| {target} | {drawn} | {100 * (drawn / target - 1):+.1f} %{note} | "
                    f"{b['relative_chord']:.2e} | {b['evaluations']} | {b['seconds']:.2f} s |"
                )
            print()


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2:])
