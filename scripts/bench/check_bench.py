"""`cadmesh check` over a corpus (scripts/bench-check.sh): per file and in total, faces within
the chord tolerance, the worst ratio of measured chord error to tolerance, holes, triangles
and seconds. Extra arguments before `--` go to every `cadmesh check`.

Usage: python check_bench.py CADMESH DATA_DIR [CHECK_ARGS...] -- FILE...
"""
import json
import os
import subprocess
import sys
import time


def main():
    cadmesh, data = sys.argv[1:3]
    split = sys.argv.index("--")
    extra, files = sys.argv[3:split], sys.argv[split + 1 :]
    print(f"{'file':<44} {'faces':>7} {'within':>8} {'worst':>7} {'holes':>6} {'triangles':>10} {'s':>7}")
    totals = {"faces": 0, "within": 0, "holes": 0, "triangles": 0, "seconds": 0.0, "failed": 0}
    worst_all = (0.0, "")
    for f in files:
        t0 = time.monotonic()
        out = subprocess.run([cadmesh, "--data-dir", data, "--quiet", "check", f, "--json", *extra],
                             capture_output=True, text=True)
        seconds = time.monotonic() - t0
        name = os.path.basename(f)
        if out.returncode != 0:
            totals["failed"] += 1
            print(f"{name:<44} failed: {out.stderr.strip().splitlines()[-1] if out.stderr else out.returncode}")
            continue
        r = json.loads(out.stdout)
        faces = sum(p["faces"] for p in r["parts"])
        within = sum(p["faces_within"] for p in r["parts"])
        holes = sum(p["failed_faces"] for p in r["parts"])
        triangles = sum(p["triangles"] for p in r["parts"])
        worst = max((p["max_chord_error"] / p["chord_tolerance"] for p in r["parts"] if p["chord_tolerance"] > 0), default=0.0)
        if worst > worst_all[0]:
            worst_all = (worst, name)
        for k, v in (("faces", faces), ("within", within), ("holes", holes), ("triangles", triangles), ("seconds", seconds)):
            totals[k] += v
        share = 100.0 * within / faces if faces else 100.0
        print(f"{name[:44]:<44} {faces:>7} {share:>7.2f}% {worst:>7.2f} {holes:>6} {triangles:>10} {seconds:>7.2f}")
    share = 100.0 * totals["within"] / totals["faces"] if totals["faces"] else 100.0
    print(f"total: {len(files)} files ({totals['failed']} failed), {totals['faces']} faces, {share:.2f} % within "
          f"tolerance, {totals['faces'] - totals['within']} over, {totals['holes']} holes, "
          f"{totals['triangles']} triangles, worst ratio {worst_all[0]:.2f} ({worst_all[1]}), "
          f"{totals['seconds']:.1f} s")


if __name__ == "__main__":
    main()
