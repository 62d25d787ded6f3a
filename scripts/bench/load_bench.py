"""Load benchmark (not a test) of one cadmeshd shared by many clients, as a team would use it:
N clients for S seconds, each looping over a mix of calls through `cadmesh --server` on two
shared scenes — cached imports, one-part re-tessellations (fresh parameters each time, so they
really mesh), same-type re-tessellations, stats, and FBX exports of a whole scene (which mesh
every part whose parameters changed). Prints per call kind: count, errors, p50 and p95 latency;
the daemon's and its workers' resident memory (sampled every second: start, peak, end); and
what the scheduler says at the end (GetServerStatus).

Usage: python load_bench.py TARGET_DIR CLIENTS SECONDS FILE...   (loopback only)
"""
import concurrent.futures
import json
import os
import random
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time


def rss_mb(pid):
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return 0.0


def children(pid):
    out = []
    for p in os.listdir("/proc"):
        if not p.isdigit():
            continue
        try:
            with open(f"/proc/{p}/stat") as f:
                if int(f.read().rsplit(")", 1)[1].split()[1]) == pid:
                    out.append(int(p))
        except (OSError, ValueError, IndexError):
            pass
    return out


def main(argv):
    bin_dir, clients, seconds, files = argv[0], int(argv[1]), float(argv[2]), argv[3:]
    cli = os.path.join(bin_dir, "cadmesh")
    data = tempfile.mkdtemp()
    out_dir = tempfile.mkdtemp()
    daemon = subprocess.Popen([os.path.join(bin_dir, "cadmeshd"), "--listen", "127.0.0.1:0", "--data-dir", data,
                               "--workers", "2"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    url = "http://" + daemon.stdout.readline().strip().rsplit(" ", 1)[-1]

    def call(*args):
        t = time.perf_counter()
        r = subprocess.run([cli, "-q", "--server", url, *args], capture_output=True, text=True)
        return time.perf_counter() - t, r

    scenes = []
    for f in files:
        _, r = call("import", f, "--json")
        if r.returncode != 0:
            raise SystemExit(f"import {f}: {r.stderr}")
        imported = json.loads(r.stdout)
        parts = sorted(imported["parts"], key=lambda p: p["triangles"])
        scenes.append((f, imported["scene_id"], [p["id"] for p in parts]))

    memory = {"daemon": [], "workers": []}
    stop = threading.Event()

    def sample():
        while not stop.is_set():
            memory["daemon"].append(rss_mb(daemon.pid))
            memory["workers"].append(sum(rss_mb(c) for c in children(daemon.pid)))
            stop.wait(1.0)

    sampler = threading.Thread(target=sample)
    sampler.start()
    results = {}
    lock = threading.Lock()
    deadline = time.perf_counter() + seconds

    def client(k):
        rng = random.Random(k)
        n = 0
        while time.perf_counter() < deadline:
            f, scene, parts = scenes[rng.randrange(len(scenes))]
            part = parts[rng.randrange(len(parts))]
            n += 1
            rel = f"{0.001 + 0.002 * rng.random():.6f}"
            kind = rng.choices(["one part", "same type", "stats", "cached import", "export"], [5, 1, 2, 1, 1])[0]
            if kind == "one part":
                elapsed, r = call("retessellate", scene, "--part", part, "--relative", rel, "--json")
            elif kind == "same type":
                elapsed, r = call("retessellate", scene, "--same-type-as", part, "--relative", rel, "--json")
            elif kind == "stats":
                elapsed, r = call("stats", scene, "--json")
            elif kind == "cached import":
                elapsed, r = call("import", f, "--json")
            else:
                elapsed, r = call("convert", f, "-o", os.path.join(out_dir, f"c{k}-{n}.fbx"))
            with lock:
                row = results.setdefault(kind, {"times": [], "errors": 0, "messages": [], "waited": 0})
                row["times"].append(elapsed)
                # The CLI waits out a busy daemon's refusals and says so.
                row["waited"] += r.stderr.count("trying again")
                if r.returncode != 0:
                    row["errors"] += 1
                    row["messages"].append(r.stderr.strip()[-300:])

    with concurrent.futures.ThreadPoolExecutor(clients) as pool:
        list(pool.map(client, range(clients)))
    stop.set()
    sampler.join()
    _, status = call("status", "--json")
    status = json.loads(status.stdout) if status.returncode == 0 else {}
    daemon.terminate()
    daemon.wait()
    shutil.rmtree(data, ignore_errors=True)
    shutil.rmtree(out_dir, ignore_errors=True)

    print(f"{clients} clients x {seconds:.0f} s on {', '.join(os.path.basename(f) for f in files)}")
    print()
    print("| call | completed | errors | busy refusals waited out | p50 | p95 |")
    print("|---|---|---|---|---|---|")
    total = errors = 0
    for kind in ["one part", "same type", "stats", "cached import", "export"]:
        row = results.get(kind)
        if not row:
            continue
        t = sorted(row["times"])
        total += len(t)
        errors += row["errors"]
        p95 = t[min(len(t) - 1, int(0.95 * len(t)))]
        print(f"| {kind} | {len(t)} | {row['errors']} | {row['waited']} | {statistics.median(t):.2f} s | {p95:.2f} s |")
    print(f"| all | {total} | {errors} | | | |")
    d, w = memory["daemon"], memory["workers"]
    if d:
        print()
        print(f"memory, MiB: daemon {d[0]:.0f} -> peak {max(d):.0f} -> end {d[-1]:.0f}; "
              f"workers {w[0]:.0f} -> peak {max(w):.0f} -> end {w[-1]:.0f}")
    if status:
        print(f"scheduler: waits p50/p95 interactive {status['interactive_wait_p50']:.2f}/{status['interactive_wait_p95']:.2f} s, "
              f"bulk {status['bulk_wait_p50']:.2f}/{status['bulk_wait_p95']:.2f} s; {status['units_run']} units, "
              f"{status['superseded']} superseded, {status['refused_busy']} refused; utilization {100 * status['utilization']:.0f} %")
    for kind, row in results.items():
        for m in row["messages"][:3]:
            print(f"error ({kind}): {m}", file=sys.stderr)


if __name__ == "__main__":
    main(sys.argv[1:])
