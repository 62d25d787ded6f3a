"""Farm benchmark (not a test): a real nats-server (JetStream, temporary store) and real
cadmeshd processes on this machine. Prints, for one farm node and for two: the wall time and
jobs per minute of 20 conversions (the assemblies of ../shared, cycled, each at its own
tolerance so every job really meshes), the time from submit to the first output in place; and
the queue's overhead per job: a tiny fixture through the farm against `cadmesh convert` alone;
the same conversions through the farm's object store (`submit --upload`, `fetch`) against paths;
and how long a running job takes to stop after `cancel`.

Usage: python farm_bench.py TARGET_DIR ASSEMBLY_DIR FIXTURE SLOW_FILE
"""
import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_daemon(bin_dir, data, args):
    p = subprocess.Popen(
        [os.path.join(bin_dir, "cadmeshd"), "--listen", "127.0.0.1:0", "--data-dir", data] + args,
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
        env={**os.environ, "CADMESH_LOG": "warn"},
    )
    line = p.stdout.readline()
    addr = line.strip().removeprefix("cadmeshd listening on ")
    return p, "http://" + addr


def cli(bin_dir, server, *args):
    out = subprocess.run([os.path.join(bin_dir, "cadmesh"), "--server", server, *args],
                         check=True, capture_output=True, text=True)
    return json.loads(out.stdout)


def run_round(bin_dir, root, nats_url, inputs, nodes, tag):
    out = os.path.join(root, f"out-{tag}")
    os.makedirs(out)
    procs = []
    api, url = start_daemon(bin_dir, os.path.join(root, f"api-{tag}"),
                            ["--nats", nats_url, "--allow-dir", root])
    procs.append(api)
    for n in range(nodes):
        p, _ = start_daemon(bin_dir, os.path.join(root, f"node-{tag}-{n}"),
                            ["--nats", nats_url, "--farm", "--node-name", f"{tag}-{n}",
                             "--allow-dir", root])
        procs.append(p)
    try:
        started = time.monotonic()
        ids = []
        for i, f in enumerate(inputs):
            # A tolerance of its own: no two jobs share a cached mesh.
            rel = str(0.002 + i * 1e-5)
            ids += [j["id"] for j in cli(bin_dir, url, "submit", f, "--out", out, "--format", "glb",
                                          "--relative", rel, "--json")["jobs"]]
        first = None
        while True:
            jobs = cli(bin_dir, url, "jobs", "--json")["jobs"]
            mine = [j for j in jobs if j["id"] in ids]
            if first is None and any(os.listdir(out)):
                first = time.monotonic() - started
            if all(j["state"] in ("done", "failed", "cancelled") for j in mine):
                break
            time.sleep(0.1)
        wall = time.monotonic() - started
        failed = [j for j in mine if j["state"] != "done"]
        node_seconds = sum(j["seconds"] for j in mine)
        return wall, first, failed, node_seconds, mine
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            p.wait()


def start_farm(bin_dir, root, nats_url, tag):
    api, url = start_daemon(bin_dir, os.path.join(root, f"api-{tag}"),
                            ["--nats", nats_url, "--allow-dir", root])
    node, _ = start_daemon(bin_dir, os.path.join(root, f"node-{tag}"),
                           ["--nats", nats_url, "--farm", "--node-name", tag, "--allow-dir", root])
    return [api, node], url


def wait_finished(bin_dir, url, job_id):
    while True:
        j = cli(bin_dir, url, "job", job_id, "--json")
        if j["state"] in ("done", "failed", "cancelled"):
            return j
        time.sleep(0.05)


def through_store(bin_dir, root, nats_url, staged):
    """Each assembly once by path and once uploaded (outputs fetched back), one node."""
    procs, url = start_farm(bin_dir, root, nats_url, "store")
    try:
        out = os.path.join(root, "out-store")
        os.makedirs(out)
        for f in staged:
            # By path first; then the same file uploaded, at another tolerance (the import is
            # then cached, so the difference is not the store's cost: the upload and the fetch
            # are timed on their own).
            t0 = time.monotonic()
            job_id = cli(bin_dir, url, "submit", f, "--out", out, "--format", "glb", "--relative",
                         "0.0031", "--json")["jobs"][0]["id"]
            wait_finished(bin_dir, url, job_id)
            by_path = time.monotonic() - t0
            t0 = time.monotonic()
            job_id = cli(bin_dir, url, "submit", f, "--upload", "--format", "glb", "--relative",
                         "0.0032", "--json")["jobs"][0]["id"]
            upload = time.monotonic() - t0
            j = wait_finished(bin_dir, url, job_id)
            t0 = time.monotonic()
            cli(bin_dir, url, "fetch", job_id, "-o", out, "--json")
            fetch = time.monotonic() - t0
            size = os.path.getsize(f) / 1e6
            glb = os.path.getsize(os.path.join(out, j["outputs"][0].split("/")[-1])) / 1e6
            print(f"  {os.path.basename(f)} ({size:.1f} MB in, {glb:.1f} MB out): by path "
                  f"{by_path:.2f} s; through the store: submit with upload {upload:.2f} s, "
                  f"fetch {fetch:.2f} s ({j['state']})")
    finally:
        for p in procs:
            p.terminate()
            p.wait()


def cancel_latency(bin_dir, root, nats_url, slow):
    """Seconds from `cancel` to the record saying cancelled, for a job mid-conversion."""
    procs, url = start_farm(bin_dir, root, nats_url, "cancel")
    slow = shutil.copy(slow, root)
    try:
        out = os.path.join(root, "out-cancel")
        os.makedirs(out)
        waits = []
        for i in range(3):
            job_id = cli(bin_dir, url, "submit", slow, "--out", out, "--format", "glb",
                         "--relative", str(0.004 + i * 1e-5), "--json")["jobs"][0]["id"]
            while cli(bin_dir, url, "job", job_id, "--json")["state"] != "running":
                time.sleep(0.05)
            time.sleep(0.5)
            t0 = time.monotonic()
            cli(bin_dir, url, "cancel", job_id, "--json")
            j = wait_finished(bin_dir, url, job_id)
            waits.append((time.monotonic() - t0, j["state"]))
        shown = ", ".join(f"{w:.2f} s ({state})" for w, state in waits)
        print(f"  cancel of a running {os.path.basename(slow)} job, to its record saying so: {shown}")
    finally:
        for p in procs:
            p.terminate()
            p.wait()


def main():
    bin_dir, assemblies, fixture, slow = sys.argv[1:5]
    files = sorted(os.path.join(assemblies, f) for f in os.listdir(assemblies))
    root = tempfile.mkdtemp(prefix="cadmesh-farm-bench-")
    try:
        staged = []
        for f in files:
            to = os.path.join(root, os.path.basename(f))
            shutil.copy(f, to)
            staged.append(to)
        inputs = [staged[i % len(staged)] for i in range(20)]
        port = free_port()
        nats = subprocess.Popen(["nats-server", "-js", "-a", "127.0.0.1", "-p", str(port), "-sd",
                                 os.path.join(root, "js")], stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
        time.sleep(0.5)
        url = f"nats://127.0.0.1:{port}"
        try:
            print(f"20 conversions of {len(staged)} assemblies (../shared/fixtures/step/assemblies), .glb, UVs on")
            results = {}
            for nodes in (1, 2):
                wall, first, failed, busy, _ = run_round(bin_dir, root, url, inputs, nodes, f"n{nodes}")
                results[nodes] = wall
                print(f"  {nodes} node(s): {wall:.1f} s, {20 / wall * 60:.1f} jobs/min, first output "
                      f"{first:.2f} s after the first submit, {len(failed)} failed; node time per job "
                      f"{busy / 20:.2f} s")
            print(f"  two nodes vs one on this {os.cpu_count()}-core machine: {results[1] / results[2]:.2f}x")
            # The queue's cost per job: the same tiny file through the farm and alone.
            tiny = os.path.join(root, "tiny.step")
            shutil.copy(fixture, tiny)
            wall, _, _, busy, _ = run_round(bin_dir, root, url, [tiny] * 10, 1, "tiny")
            t0 = time.monotonic()
            for i in range(10):
                subprocess.run([os.path.join(bin_dir, "cadmesh"), "--data-dir",
                                os.path.join(root, "cli-data"), "--quiet", "convert", tiny, "-o",
                                os.path.join(root, f"tiny-{i}.glb"), "--relative", str(0.002 + i * 1e-5)],
                               check=True)
            alone = (time.monotonic() - t0) / 10
            print(f"  queue overhead: {os.path.basename(fixture)} through the farm {wall / 10:.2f} s per job "
                  f"(node time {busy / 10:.2f} s) vs `cadmesh convert` alone {alone:.2f} s")
            through_store(bin_dir, root, url, staged)
            cancel_latency(bin_dir, root, url, slow)
        finally:
            nats.terminate()
            nats.wait()
    finally:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
