"""Benchmark (not a test) of issue 15, import that scales: per file, in one run,

- the OCP yardstick (OpenCascade's Python binding: read, translate, tessellate) and cadmesh's
  cold conversion without UVs read whole and read part by part (its default for large files),
  as ratios;
- the same import read part by part with 1 and with 2 worker processes: the speed-up, the
  serial fraction it implies (the import's time outside the parts' reads, over the 1-worker import) and what that predicts for
  16 and 64 cores;
- when the first part was available to clients (stored and meshable) against the whole import;
- peak resident memory of the cadmesh process and of its largest worker, sampled from /proc;
- and, in a second table, where the parts' reads spent their CPU (parse, transfer, healing,
  the summary's coarse triangulation, ...), from the import's kernel phases.

Usage: python import_bench.py CADMESH_BIN FILE... [--no-yardstick FILE...] [--json OUT]
       python import_bench.py --table OUT   (the table again, from a run's --json)
Files after --no-yardstick (a generated 1 GB plant) skip the yardstick and the whole read,
which would take minutes and tens of GB.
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
RELATIVE = 0.002
ANGLE = 20.0


def rss_kb(pid, field):
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith(field + ":"):
                    return int(line.split()[1])
    except OSError:
        pass
    return 0


def children(pid):
    """The process's children, whichever of its threads started them."""
    out = []
    try:
        tasks = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return out
    for tid in tasks:
        try:
            with open(f"/proc/{pid}/task/{tid}/children") as f:
                out.extend(int(c) for c in f.read().split())
        except OSError:
            pass
    return out


def is_worker(pid):
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read().rstrip(b"\0").split(b"\0")[1:] == [b"worker"]
    except OSError:
        return False


def run_sampled(cmd):
    """Runs `cmd`, sampling its and its children's peak resident memory every 50 ms."""
    started = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    peak_main, peak_worker = 0, {}
    out, err = "", ""
    while proc.poll() is None:
        peak_main = max(peak_main, rss_kb(proc.pid, "VmHWM"))
        for c in children(proc.pid):
            # Only once it runs as a worker: a child between fork and exec still shows the
            # parent's memory.
            if is_worker(c):
                peak_worker[c] = max(peak_worker.get(c, 0), rss_kb(c, "VmHWM"))
        time.sleep(0.05)
    out, err = proc.communicate()
    wall = time.perf_counter() - started
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({proc.returncode}): {err[-2000:]}")
    report = json.loads(out.strip().splitlines()[-1])
    return report, wall, peak_main * 1024, max(peak_worker.values(), default=0) * 1024


def plain_copy(path, workdir):
    if not path.endswith(".gz"):
        return path
    out = os.path.join(workdir, os.path.basename(path)[:-3])
    with gzip.open(path, "rb") as src, open(out, "wb") as dst:
        shutil.copyfileobj(src, dst)
    return out


def convert(cadmesh, step, workdir, *flags):
    data = tempfile.mkdtemp(dir=workdir)
    try:
        cmd = [cadmesh, "-q", "--data-dir", data, *flags, "convert", step, "-o",
               os.path.join(workdir, "out.glb"), "--no-uv", "--json"]
        report, wall, main, worker = run_sampled(cmd)
    finally:
        shutil.rmtree(data, ignore_errors=True)
    imp = report["import"]
    return {
        "wall": wall,
        "import": imp["seconds"],
        "phases": imp.get("kernel_phases", {}),
        "total": imp["seconds"] + report["tessellation"]["seconds"] + report["export"]["seconds"],
        "peak_main": main,
        "peak_worker": worker,
        "parts": report["parts"],
    }


def yardstick(step):
    python = os.environ.get("CADMESH_PYTHON", sys.executable)
    proc = subprocess.run([python, os.path.join(HERE, "ocp_yardstick.py"), step, str(RELATIVE), str(ANGLE)],
                          capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"yardstick failed: {proc.stderr[-2000:]}")
    o = json.loads(proc.stdout.strip().splitlines()[-1])
    return {"total": o["read"]["seconds"] + o["transfer"]["seconds"] + o["tessellate"]["seconds"],
            "peak": o["tessellate"]["peak_rss_bytes"]}


def gb(b):
    return f"{b / 2**30:.2f} GB" if b else "-"


def bench(cadmesh, path, workdir, with_yardstick):
    step = plain_copy(path, workdir)
    size = os.path.getsize(step)
    r = {"file": os.path.basename(path), "bytes": size}
    print(f"bench: {path} ({size / 1e6:.0f} MB)", file=sys.stderr)
    if with_yardstick:
        r["ocp"] = yardstick(step)
        r["whole"] = convert(cadmesh, step, workdir, "--read", "whole")
    r["parts2"] = convert(cadmesh, step, workdir, "--read", "parts", "--workers", "2")
    r["parts1"] = convert(cadmesh, step, workdir, "--read", "parts", "--workers", "1")
    if step != path:
        os.remove(step)
    return r


def first_available(run):
    """When a client could see and mesh the first part (its importing record stored), from the
    import's start, against the whole import; runs from before it was measured give the first
    part's read."""
    phases = run["phases"]
    if "first part available (wall)" in phases:
        first = phases["first part available (wall)"]
        return f"{first:.1f} s / {run['import']:.1f} s ({first / run['import']:.0%})"
    return f"read {phases.get('split first part read (wall)', 0):.1f} s"


def table(results):
    rows = [
        "| file | OCP yardstick | cadmesh, read whole | cadmesh, by parts (2 workers) | by parts vs yardstick | import, 1 worker → 2 | serial share (time); Amdahl for 16 / 64 cores | first part available / whole import (2 workers) | peak memory: cadmesh, largest worker |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        p1, p2 = r["parts1"], r["parts2"]
        speedup = p1["import"] / p2["import"]
        # The serial part: everything in the import but the parts' reads (the index, putting
        # the tree together, the scene and its B-reps stored), measured, as a share of the
        # 1-worker import; Amdahl's law from it for more workers.
        serial_s = p2["import"] - p2["phases"].get("split reads (wall)", 0.0)
        serial = max(0.0, min(1.0, serial_s / p1["import"]))
        model = [1 / (serial + (1 - serial) / n) for n in (16, 64)]
        ocp, whole = r.get("ocp"), r.get("whole")
        ocp_cell = f"{ocp['total']:.2f} s" if ocp else "-"
        whole_cell = f"{whole['total']:.2f} s (import {whole['import']:.2f} s)" if whole else "-"
        ratio_cell = f"{p2['total'] / ocp['total']:.2f}" if ocp else "-"
        rows.append(
            f"| {r['file']} ({r['bytes'] / 1e6:.0f} MB, {p2['parts']} parts) | {ocp_cell} | {whole_cell} "
            f"| {p2['total']:.2f} s (import {p2['import']:.2f} s; index {p2['phases'].get('split index', 0):.2f} s) "
            f"| {ratio_cell} | {p1['import']:.2f} → {p2['import']:.2f} s: {speedup:.2f}× "
            f"| {serial:.2f} ({serial_s:.1f} s); {model[0]:.1f}× / {model[1]:.1f}× "
            f"| {first_available(p2)} "
            f"| {gb(p2['peak_main'])}, {gb(p2['peak_worker'])} (1 worker: {gb(p1['peak_main'])}, {gb(p1['peak_worker'])}) |"
        )
    rows += ["", where_reads_go(results)]
    return "\n".join(rows)


# The kernel's phases of a part's read, summed over the parts (CPU seconds), in the order a
# read runs them; the describe phase's steps after it.
READ_PHASES = ["parse", "transfer", "walk", "describe", "describe: heal", "describe: repair wires",
               "describe: serialize", "describe: summary", "describe: validation"]


def where_reads_go(results):
    """A second table: where the parts' reads (2 workers) spent their CPU, per phase."""
    rows = ["| file (by parts, 2 workers; CPU s over the parts) | " + " | ".join(READ_PHASES) + " |",
            "|---|" + "---|" * len(READ_PHASES)]
    for r in results:
        phases = r["parts2"]["phases"]
        cells = [f"{phases[k]:.2f}" if k in phases else "-" for k in READ_PHASES]
        rows.append(f"| {r['file']} | " + " | ".join(cells) + " |")
    return "\n".join(rows)


def main(argv):
    out_json = None
    if "--json" in argv:
        i = argv.index("--json")
        out_json = argv[i + 1]
        argv = argv[:i] + argv[i + 2:]
    if "--table" in argv:
        # Prints the table of figures written before with --json.
        with open(argv[argv.index("--table") + 1]) as fh:
            print(table(json.load(fh)))
        return
    cadmesh, rest = argv[0], argv[1:]
    if "--no-yardstick" in rest:
        i = rest.index("--no-yardstick")
        files = [(f, True) for f in rest[:i]] + [(f, False) for f in rest[i + 1:]]
    else:
        files = [(f, True) for f in rest]
    results = []
    with tempfile.TemporaryDirectory() as workdir:
        for f, with_yardstick in files:
            results.append(bench(cadmesh, f, workdir, with_yardstick))
    print(table(results))
    if out_json:
        with open(out_json, "w") as fh:
            json.dump(results, fh, indent=1)


if __name__ == "__main__":
    main(sys.argv[1:])
