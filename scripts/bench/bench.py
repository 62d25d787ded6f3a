"""Benchmark (not a test): cadmesh's cold conversion, its second (cached) conversion, and the
yardstick (OpenCascade's Python binding doing the same read, translation and tessellation),
side by side in one run. Prints a Markdown table; `--json FILE` also writes the raw figures.

Usage: python bench.py CADMESH_BIN FILE... [--json OUT]
"""
import gzip
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
RELATIVE = 0.002  # cadmesh's default chord: 0.2 % of each part's bounding-box diagonal
ANGLE = 20.0  # cadmesh's default angular tolerance, degrees


def run_json(cmd):
    started = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - started
    if proc.returncode != 0:
        raise SystemExit(f"{cmd[0]} failed ({proc.returncode}): {proc.stderr[-2000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1]), wall


def plain_copy(path, workdir):
    """The STEP text on disk (the yardstick reads files, not gzip), outside the timings."""
    if not path.endswith(".gz"):
        return path
    out = os.path.join(workdir, os.path.basename(path)[:-3])
    with gzip.open(path, "rb") as src, open(out, "wb") as dst:
        shutil.copyfileobj(src, dst)
    return out


def mb(b):
    return f"{b / 2**20:.0f} MB" if b else "-"


def bench(cadmesh, path, workdir):
    step = plain_copy(path, workdir)
    data = tempfile.mkdtemp(dir=workdir)
    # The yardstick makes no UVs, so neither does cadmesh here (scripts/uv-compare.sh times them).
    cold, cold_wall = run_json([cadmesh, "-q", "--data-dir", data, "convert", step, "-o",
                                os.path.join(workdir, "out.glb"), "--no-uv", "--json"])
    warm, warm_wall = run_json([cadmesh, "-q", "--data-dir", data, "convert", step, "-o",
                                os.path.join(workdir, "out2.glb"), "--no-uv", "--json"])
    fbx, fbx_wall = run_json([cadmesh, "-q", "--data-dir", data, "convert", step, "-o",
                              os.path.join(workdir, "out.fbx"), "--no-uv", "--json"])
    python = os.environ.get("CADMESH_PYTHON", sys.executable)
    ocp, ocp_wall = run_json([python, os.path.join(HERE, "ocp_yardstick.py"), step, str(RELATIVE), str(ANGLE)])
    shutil.rmtree(data, ignore_errors=True)
    return {
        "file": os.path.basename(path),
        "cadmesh_cold": cold, "cadmesh_cold_wall": cold_wall,
        "cadmesh_cached": warm, "cadmesh_cached_wall": warm_wall,
        "cadmesh_cached_fbx": fbx, "cadmesh_cached_fbx_wall": fbx_wall,
        "ocp": ocp, "ocp_wall": ocp_wall,
    }


def table(results):
    rows = ["| file | step | cadmesh cold | cadmesh cached | OCP yardstick |", "|---|---|---|---|---|"]
    for r in results:
        c, w, o = r["cadmesh_cold"], r["cadmesh_cached"], r["ocp"]
        k = c["import"]["kernel_phases"]
        rows.append(f"| {r['file']} | read (parse) | {k.get('parse', 0):.2f} s | - | {o['read']['seconds']:.2f} s, {mb(o['read']['peak_rss_bytes'])} |")
        rows.append(f"| | translate | {k.get('transfer', 0):.2f} s | - | {o['transfer']['seconds']:.2f} s, {mb(o['transfer']['peak_rss_bytes'])} |")
        rows.append(f"| | import total (+ describe, cache write) | {c['import']['seconds']:.2f} s, {mb(c['import']['peak_rss_bytes'])} | {w['import']['seconds']:.3f} s (cache) | - |")
        rows.append(f"| | tessellate | {c['tessellation']['seconds']:.2f} s, {mb(c['tessellation']['peak_rss_bytes'])} | {w['tessellation']['seconds']:.3f} s (cache) | {o['tessellate']['seconds']:.2f} s, {mb(o['tessellate']['peak_rss_bytes'])} |")
        rows.append(f"| | export .glb / .fbx | {c['export']['seconds']:.2f} s, {mb(c['export']['peak_rss_bytes'])} | {w['export']['seconds']:.3f} s / {r['cadmesh_cached_fbx']['export']['seconds']:.3f} s | - |")
        ocp_sum = o["read"]["seconds"] + o["transfer"]["seconds"] + o["tessellate"]["seconds"]
        cold_sum = c["import"]["seconds"] + c["tessellation"]["seconds"] + c["export"]["seconds"]
        rows.append(f"| | **total** (process wall) | **{cold_sum:.2f} s** ({r['cadmesh_cold_wall']:.2f} s), peak {mb(c['export']['peak_rss_bytes'])} | **{r['cadmesh_cached_wall']:.2f} s** | **{ocp_sum:.2f} s** ({r['ocp_wall']:.2f} s), peak {mb(o['tessellate']['peak_rss_bytes'])} |")
        rows.append(f"| | cold / yardstick | {cold_sum / ocp_sum:.2f} | {r['cadmesh_cached_wall'] / ocp_sum:.3f} | 1 |")
        rows.append(f"| | parts; triangles (per part summed) | {c['parts']}; scene {c['triangles']} | | {o['parts']}; {o['triangles_per_part_sum']} |")
    return "\n".join(rows)


def main(argv):
    out_json = None
    if "--json" in argv:
        i = argv.index("--json")
        out_json = argv[i + 1]
        argv = argv[:i] + argv[i + 2:]
    cadmesh, files = argv[0], argv[1:]
    results = []
    with tempfile.TemporaryDirectory() as workdir:
        for f in files:
            print(f"bench: {f}", file=sys.stderr)
            results.append(bench(cadmesh, f, workdir))
    print(table(results))
    if out_json:
        with open(out_json, "w") as fh:
            json.dump(results, fh, indent=1)


if __name__ == "__main__":
    main(sys.argv[1:])
