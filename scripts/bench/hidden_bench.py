"""Hidden-geometry removal, measured (scripts/bench-hidden.sh): for each STEP file, cold
conversions without removal and with `--remove-hidden parts` and `faces`: what went, the
step's time against the cold conversion, and whether anything visible went (trimesh's depth
images from 26 directions, tests/readers/visible_depth.py: rays whose first hit moved farther
— something visible removed — must be 0; a hit moved nearer is the ray test's own miss on a
silhouette, which removal cannot cause, counted apart).

Usage: python hidden_bench.py CADMESH FILE...
"""
import json
import os
import subprocess
import sys
import tempfile

here = os.path.dirname(os.path.abspath(__file__))
depth_script = os.path.join(here, "../../tests/readers/visible_depth.py")


def convert(cadmesh, step, out, extra):
    with tempfile.TemporaryDirectory() as data:
        r = subprocess.run([cadmesh, "--quiet", "--data-dir", data, "convert", step, "-o", out, "--json", *extra],
                           check=True, capture_output=True, text=True)
        return json.loads(r.stdout)


def total(report):
    return report["import"]["seconds"] + report["tessellation"]["seconds"] + report["export"]["seconds"]


def main(cadmesh, files):
    for step in files:
        with tempfile.TemporaryDirectory() as tmp:
            whole = os.path.join(tmp, "whole.glb")
            base = convert(cadmesh, step, whole, [])
            print(f"## {os.path.basename(step)}\n")
            print(f"cold conversion without removal: {total(base):.2f} s, "
                  f"{base['triangles']} triangles in the scene\n")
            print("| mode | occurrences hidden | faces hidden | triangles drawn | step time | × cold conversion | rays | depth rays moved farther | moved nearer (the reader's misses) |")
            print("|---|---|---|---|---|---|---|---|---|")
            for mode in ("parts", "faces"):
                out = os.path.join(tmp, f"{mode}.glb")
                h = convert(cadmesh, step, out, ["--remove-hidden", mode])["export"]["hidden"]
                depth = json.loads(subprocess.run([sys.executable, depth_script, whole, out],
                                                  check=True, capture_output=True, text=True).stdout)
                print(f"| {mode} | {len(h['hidden_occurrences'])} of {h['occurrences_before']} | "
                      f"{h['hidden_faces']} | {h['triangles_before']} → {h['triangles_after']} "
                      f"(−{100 * (1 - h['triangles_after'] / max(h['triangles_before'], 1)):.1f} %) | "
                      f"{h['seconds']:.2f} s | {h['seconds'] / total(base):.2f}× | {h['rays']} | "
                      f"{depth['farther']} of {depth['rays']} | {depth['nearer']} |")
            print()


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2:])
