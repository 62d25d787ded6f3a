"""Benchmark (not a test) of what UVs cost, in one run on this machine:

1. cold conversions (fresh cache each) of each file with `--no-uv` and with the default UVs,
   alternated, best of REPEAT, and the UV step's profile from `convert --json`;
2. through a real cadmeshd: the cold import, then re-tessellating the whole scene from the
   cache at new parameters (every part meshed and unwrapped again, no STEP read), as a ratio.

Prints Markdown. Usage: python uv_bench.py TARGET_DIR REPEAT FILE...
"""
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time


def convert(cli, path, extra):
    data = tempfile.mkdtemp()
    out = os.path.join(data, "out.glb")
    t = time.perf_counter()
    r = subprocess.run([cli, "--quiet", "--data-dir", data, "convert", path, "-o", out, "--json", *extra],
                       capture_output=True, text=True)
    elapsed = time.perf_counter() - t
    shutil.rmtree(data, ignore_errors=True)
    if r.returncode != 0:
        raise SystemExit(f"convert {path} {extra} failed: {r.stderr[-1500:]}")
    return elapsed, json.loads(r.stdout)


def daemon_ratio(bin_dir, path):
    data = tempfile.mkdtemp()
    proc = subprocess.Popen([os.path.join(bin_dir, "cadmeshd"), "--listen", "127.0.0.1:0", "--data-dir", data],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    url = "http://" + proc.stdout.readline().strip().rsplit(" ", 1)[-1]
    cli = os.path.join(bin_dir, "cadmesh")
    try:
        def timed(*args):
            t = time.perf_counter()
            r = subprocess.run([cli, "-q", "--server", url, *args, "--json"], capture_output=True, text=True)
            if r.returncode != 0:
                raise SystemExit(f"{args} failed: {r.stderr[-1500:]}")
            return time.perf_counter() - t, json.loads(r.stdout)

        cold, imported = timed("import", path)
        whole, _ = timed("retessellate", imported["scene_id"], "--all", "--relative", "0.0025")
        return cold, whole
    finally:
        proc.terminate()
        proc.wait()
        shutil.rmtree(data, ignore_errors=True)


def main(argv):
    bin_dir, repeat, files = argv[0], int(argv[1]), argv[2:]
    cli = os.path.join(bin_dir, "cadmesh")
    rows = ["| file | convert --no-uv | convert (UVs) | UVs add | UV step: charts / merges / packing (CPU s) | solves (CG steps) | merges tried: accepted / refused |",
            "|---|---|---|---|---|---|---|"]
    daemon_rows = ["| file | cold import (daemon) | whole scene re-tessellated from the cache, UVs on | ratio |", "|---|---|---|---|"]
    for f in files:
        print(f"bench: {f}", file=sys.stderr)
        plain, uv, profile = [], [], None
        for _ in range(repeat):
            plain.append(convert(cli, f, ["--no-uv"])[0])
            t, report = convert(cli, f, [])
            uv.append(t)
            if t == min(uv):
                profile = report["tessellation"]["uv"]
        a, b = min(plain), min(uv)
        p = profile
        accepted = p["merged_aligned"] + p["merged_solved"]
        refused = p["refused_misfit"] + p["refused_folded"] + p["refused_stretch"] + p["refused_slender"]
        rows.append(
            f"| {os.path.basename(f)} | {a:.2f} s | {b:.2f} s | {(b - a) / a:.2f}x | "
            f"{p['face_charts_seconds']:.2f} / {p['smooth_merge_seconds']:.2f} / {p['pack_seconds']:.2f} | "
            f"{p['lscm_solves']} ({p['cg_iterations']}) | {p['merge_attempts']}: {accepted} / {refused} |")
        cold, whole = daemon_ratio(bin_dir, f)
        daemon_rows.append(f"| {os.path.basename(f)} | {cold:.2f} s | {whole:.2f} s | {whole / cold:.2f}x |")
    print("\n".join(rows))
    print()
    print("\n".join(daemon_rows))


if __name__ == "__main__":
    main(sys.argv[1:])
