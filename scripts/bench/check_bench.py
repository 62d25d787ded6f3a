"""`cadmesh check` over a corpus (scripts/bench-check.sh): per file and in total, faces within
the chord tolerance from BRepMesh alone ("mesher") and after cadmesh refined the parts over it,
the worst ratio of measured chord error to tolerance after refining, faces BRepMesh left
empty that cadmesh's own triangulation filled, slivers that need no triangles (their boundary
nodes meet each other; "slivr"), faces triangulated again because BRepMesh's triangles folded
over the surface ("unfld"), holes (faces still without triangles), triangles and what the
refinement cost in triangles, and seconds; then, for each model the corpus has both as IGES and
as STEP (same file stem), the import time of each. Extra arguments before `--` go to every
`cadmesh check`.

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
    print(f"{'file':<44} {'faces':>7} {'mesher':>8} {'cadmesh':>8} {'worst':>6} {'filled':>6} {'slivr':>5} {'unfld':>5} {'holes':>6} "
          f"{'triangles':>10} {'cost':>7} {'s':>6}")
    totals = {"faces": 0, "within": 0, "within0": 0, "holes": 0, "triangles": 0, "triangles0": 0,
              "seconds": 0.0, "failed": 0, "filled": 0, "collapsed": 0, "unfolded": 0}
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
        filled = sum(p.get("filled_faces", 0) for p in r["parts"])
        collapsed = sum(p.get("collapsed_faces", 0) for p in r["parts"])
        unfolded = sum(p.get("unfolded_faces", 0) for p in r["parts"])
        triangles = sum(p["triangles"] for p in r["parts"])
        within0 = sum(p["faces_within_unrefined"] for p in r["parts"])
        triangles0 = sum(p["triangles_unrefined"] for p in r["parts"])
        worst = max((p["max_chord_error"] / p["chord_tolerance"] for p in r["parts"] if p["chord_tolerance"] > 0), default=0.0)
        if worst > worst_all[0]:
            worst_all = (worst, name)
        for k, v in (("faces", faces), ("within", within), ("within0", within0), ("holes", holes), ("filled", filled),
                     ("collapsed", collapsed), ("unfolded", unfolded),
                     ("triangles", triangles), ("triangles0", triangles0), ("seconds", seconds)):
            totals[k] += v
        pct = lambda a, b: 100.0 * a / b if b else 100.0
        print(f"{name[:44]:<44} {faces:>7} {pct(within0, faces):>7.2f}% {pct(within, faces):>7.2f}% "
              f"{worst:>6.2f} {filled:>6} {collapsed:>5} {unfolded:>5} {holes:>6} {triangles:>10} {pct(triangles, triangles0) - 100:>+6.1f}% {seconds:>6.2f}")
    t = totals
    pct = lambda a, b: 100.0 * a / b if b else 100.0
    print(f"total: {len(files)} files ({t['failed']} failed), {t['faces']} faces within the chord tolerance: "
          f"BRepMesh alone {pct(t['within0'], t['faces']):.2f} % ({t['faces'] - t['within0']} not), "
          f"cadmesh {pct(t['within'], t['faces']):.2f} % ({t['faces'] - t['within']} not, of them "
          f"{t['holes']} holes; {t['filled']} faces filled where BRepMesh left none, {t['collapsed']} slivers that need no triangles, {t['unfolded']} faces triangulated again where BRepMesh's triangles folded); triangles {t['triangles0']} -> {t['triangles']} "
          f"({pct(t['triangles'], t['triangles0']) - 100:+.2f} %); worst ratio {worst_all[0]:.2f} "
          f"({worst_all[1]}); {t['seconds']:.1f} s")
    iges_against_step(cadmesh, data, files)


def import_seconds(cadmesh, data, f, runs=3):
    """Median wall time of `cadmesh inspect` (an import: read, heal, describe) into a fresh
    cache, and the faces it found."""
    times, faces = [], 0
    for k in range(runs):
        fresh = os.path.join(data, f"import-{os.path.basename(f)}-{k}")
        t0 = time.monotonic()
        out = subprocess.run([cadmesh, "--data-dir", fresh, "--quiet", "inspect", f, "--json"],
                             capture_output=True, text=True)
        times.append(time.monotonic() - t0)
        if out.returncode != 0:
            return None, 0
        faces = sum(p["faces"] for p in json.loads(out.stdout)["parts"])
    return sorted(times)[len(times) // 2], faces


def iges_against_step(cadmesh, data, files):
    """The same model as IGES and as STEP (files of one stem in the corpus): import times."""
    stem = lambda f: os.path.splitext(os.path.basename(f))[0].lower()
    steps = {stem(f): f for f in files if f.lower().endswith((".step", ".stp"))}
    pairs = [(steps[stem(f)], f) for f in files if f.lower().endswith((".igs", ".iges")) and stem(f) in steps]
    if not pairs:
        return
    print(f"\n{'model (import, median of 3)':<32} {'STEP s':>8} {'faces':>7} {'IGES s':>8} {'faces':>7} {'IGES/STEP':>10}")
    for step, iges in pairs:
        (ts, fs), (ti, fi) = import_seconds(cadmesh, data, step), import_seconds(cadmesh, data, iges)
        if ts is None or ti is None:
            print(f"{stem(step):<32} failed")
            continue
        print(f"{stem(step):<32} {ts:>8.2f} {fs:>7} {ti:>8.2f} {fi:>7} {ti / ts:>9.2f}x")


if __name__ == "__main__":
    main()
