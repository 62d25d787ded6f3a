"""Benchmark (not a test) of cadmeshd, driven through `cadmesh --server` as a user would:
first import vs re-import of a cached file; re-tessellating one part vs re-importing the whole
file cold; whole-scene re-tessellation from the cache; and the latency (p50/p95) of
re-tessellating one part with 8 clients at once, each asking for fresh parameters so that every
request really meshes. Times include each CLI process's start (a few ms). Prints Markdown.

Usage: python daemon_bench.py TARGET_DIR FILE...
"""
import concurrent.futures
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time


def timed(cmd):
    t = time.perf_counter()
    out = subprocess.run(cmd, capture_output=True, text=True)
    elapsed = time.perf_counter() - t
    if out.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed: {out.stderr[-1500:]}")
    return elapsed, (json.loads(out.stdout) if out.stdout.strip().startswith("{") else None)


def start_daemon(bin_dir, data):
    proc = subprocess.Popen([os.path.join(bin_dir, "cadmeshd"), "--listen", "127.0.0.1:0", "--data-dir", data],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    line = proc.stdout.readline().strip()
    return proc, "http://" + line.rsplit(" ", 1)[-1]


def bench(bin_dir, path):
    cli = os.path.join(bin_dir, "cadmesh")
    data = tempfile.mkdtemp()
    proc, url = start_daemon(bin_dir, data)
    try:
        s = ["--server", url, "-q"]
        first, imported = timed([cli, *s, "import", path, "--json"])
        again, _ = timed([cli, *s, "import", path, "--json"])
        scene = imported["scene_id"]
        part = max(imported["parts"], key=lambda p: p["triangles"])["id"]
        one, _ = timed([cli, *s, "retessellate", scene, "--part", part, "--relative", "0.0011", "--json"])
        whole, _ = timed([cli, *s, "retessellate", scene, "--all", "--relative", "0.002", "--json"])

        def job(i):
            return timed([cli, *s, "retessellate", scene, "--part", part, "--relative", f"{0.003 + i * 1e-5:.6f}", "--json"])[0]

        with concurrent.futures.ThreadPoolExecutor(8) as pool:
            latencies = sorted(pool.map(job, range(48)))
        p50 = statistics.median(latencies)
        p95 = latencies[int(0.95 * (len(latencies) - 1))]
    finally:
        proc.terminate()
        proc.wait()
        shutil.rmtree(data, ignore_errors=True)
    return {
        "file": os.path.basename(path), "first_import": first, "reimport": again,
        "one_part": one, "whole_scene_cached": whole, "p50": p50, "p95": p95,
        "parts": len(imported["parts"]),
    }


def main(argv):
    bin_dir, files = argv[0], argv[1:]
    rows = ["| file | first import | re-import (cached) | ratio | one part re-tessellated | vs cold import | whole scene from cache | 8 clients, one part: p50 / p95 |",
            "|---|---|---|---|---|---|---|---|"]
    for f in files:
        print(f"bench: {f}", file=sys.stderr)
        r = bench(bin_dir, f)
        rows.append(f"| {r['file']} ({r['parts']} parts) | {r['first_import']:.2f} s | {r['reimport']:.3f} s | {r['first_import'] / r['reimport']:.0f}x "
                    f"| {r['one_part']:.3f} s | {r['first_import'] / r['one_part']:.0f}x faster | {r['whole_scene_cached']:.3f} s "
                    f"| {r['p50']:.3f} s / {r['p95']:.3f} s |")
    print("\n".join(rows))


if __name__ == "__main__":
    main(sys.argv[1:])
