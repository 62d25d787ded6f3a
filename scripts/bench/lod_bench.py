"""Levels of detail, measured (scripts/bench-lods.sh): for each STEP file, cold conversions
with one level and with three (LOD1 and LOD2 at 2× and 4× the chord, the default doubling),
the time the levels add against LOD0's tessellation, triangles per level, each level's worst
measured chord error (`cadmesh check` at the level's parameters) and the UV difference
between levels at the nodes they share with LOD0; then levels given as triangle counts
(`--lod-triangles`: the search per level, the parts simplified by edge collapse) and merged
levels (`--merge by-material`: the parts left out of each level as too small to see).

Usage: python lod_bench.py CADMESH FILE...
"""
import json
import os
import subprocess
import sys
import tempfile

import numpy as np

here = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(here, "../../tests/readers"))
import uv_metrics  # noqa: E402

# LOD0's defaults and the chain's rule (daemon/engine/src/lod.rs): chord × f, angle × f ≤ 60°.
RELATIVE, ANGLE, FACTORS = 0.002, 20.0, [1.0, 2.0, 4.0]


def convert(cadmesh, step, out, extra):
    with tempfile.TemporaryDirectory() as data:
        r = subprocess.run([cadmesh, "--quiet", "--data-dir", data, "convert", step, "-o", out, "--json", *extra],
                           check=True, capture_output=True, text=True)
        return json.loads(r.stdout)


def worst_chord(cadmesh, step, factor):
    with tempfile.TemporaryDirectory() as data:
        r = subprocess.run([cadmesh, "--quiet", "--data-dir", data, "check", step, "--json",
                            "--relative", str(RELATIVE * factor),
                            "--angular-tolerance", str(min(ANGLE * factor, 60.0))],
                           check=True, capture_output=True, text=True)
        parts = json.loads(r.stdout)["parts"]
        ratios = [p["max_chord_error"] / p["chord_tolerance"] for p in parts if p["chord_tolerance"] > 0]
        within = sum(p["faces_within"] for p in parts) / max(sum(p["faces"] for p in parts), 1)
        return max(ratios, default=0.0), within


NEAR = 1e-3  # metres


def uv_difference(glb, resolution):
    """How far, in texels, each level node's UV is from LOD0's at the nodes the levels share
    with LOD0 (same position to the micrometre), over every mesh with levels: the nearest LOD0 UV
    at that node (max, mean), and the nearest LOD0 UV of any LOD0 node within NEAR of it (max).
    The two differ at a node on the border of two charts of one B-rep face: LOD0 has it in one
    chart, while the level's triangle there belongs to the other, whose LOD0 nodes lie a fraction
    of a millimetre away. Returns (max, mean, max within NEAR, nodes)."""
    meshes = {name: (v, uv) for name, v, uv, _ in uv_metrics.glb_meshes(glb)}
    diffs, near_diffs = [], []
    for name, (v0, uv0) in meshes.items():
        if name.endswith(("_LOD1", "_LOD2")) or f"{name}_LOD1" not in meshes:
            continue
        at = {}
        for p, uv in zip(np.round(v0 * 1e6).astype(np.int64), uv0):
            at.setdefault(tuple(p), []).append(uv)
        for level in ("_LOD1", "_LOD2"):
            v, uv = meshes[name + level]
            for p, pm, q in zip(np.round(v * 1e6).astype(np.int64), v, uv):
                c = at.get(tuple(p))
                if not c:
                    continue
                d = min(np.hypot(*(np.array(c) - q).T)) * resolution
                diffs.append(d)
                if d > 1.0:
                    around = np.linalg.norm(v0 - pm, axis=1) <= NEAR
                    d = min(d, min(np.hypot(*(uv0[around] - q).T)) * resolution)
                near_diffs.append(d)
    if not diffs:
        return 0.0, 0.0, 0.0, 0
    return float(np.max(diffs)), float(np.mean(diffs)), float(np.max(near_diffs)), len(diffs)


def main(cadmesh, files):
    for step in files:
        with tempfile.TemporaryDirectory() as tmp:
            one = convert(cadmesh, step, os.path.join(tmp, "one.glb"), [])
            glb = os.path.join(tmp, "three.glb")
            three = convert(cadmesh, step, glb, ["--lods", "3"])
            lod0 = one["tessellation"]["seconds"]
            added = three["export"]["seconds"] - one["export"]["seconds"]
            print(f"## {os.path.basename(step)}\n")
            print(f"- LOD0 tessellation (with UVs): {lod0:.2f} s; levels 1 and 2 add {added:.2f} s "
                  f"= {added / lod0:.2f}× of it (export phase, cold cache, one run each)")
            print(f"- convert, one level: {one['import']['seconds'] + lod0 + one['export']['seconds']:.2f} s; "
                  f"three levels: {three['import']['seconds'] + three['tessellation']['seconds'] + three['export']['seconds']:.2f} s")
            mx, mean, near, n = uv_difference(glb, 1024)
            print(f"- UVs of LOD1/LOD2 at the {n} nodes they share with LOD0: max {mx:.4f} texels, "
                  f"mean {mean:.5f} (1024² atlas); from the nearest LOD0 UV within {NEAR * 1000:g} mm "
                  f"(the same chart's, where a node borders two charts of one face): max {near:.4f}\n")
            print("| level | chord factor | triangles | worst chord error / tolerance | faces within |")
            print("|---|---|---|---|---|")
            for k, f in enumerate(FACTORS):
                worst, within = worst_chord(cadmesh, step, f)
                print(f"| LOD{k} | {f:g}× | {three['export']['lod_triangles'][k]} | {worst:.2f} | {within * 100:.2f}% |")
            print()
            counted_levels(cadmesh, step, tmp, three)
            merged_levels(cadmesh, step, tmp)


def counted_levels(cadmesh, step, tmp, three):
    """Levels given as triangles drawn: one within reach of the B-rep, one below its coarsest
    chord (met by edge collapse)."""
    asked = [100_000, 40_000]
    r = convert(cadmesh, step, os.path.join(tmp, "counted.glb"),
                ["--lod-triangles", ",".join(map(str, asked))])
    print(f"Levels as counts (`--lod-triangles {','.join(map(str, asked))}`): export "
          f"{r['export']['seconds']:.2f} s against {three['export']['seconds']:.2f} s for `--lods 3`\n")
    print("| level | asked (drawn) | B-rep at the chord found (drawn) | relative chord | counts | reached | parts simplified | the level draws |")
    print("|---|---|---|---|---|---|---|---|")
    for k, level in enumerate(r["export"]["lod_levels"]):
        b = level["budget"]
        print(f"| LOD{k + 1} | {b['target']} | {b['triangles']} | {b['relative_chord']:.4f} | {b['evaluations']} | "
              f"{'yes' if b['reached'] else 'no'} | {level['simplified']} | {level['drawn']} |")
    print()


def merged_levels(cadmesh, step, tmp):
    """Merged levels leave out the parts too small to see while they show."""
    r = convert(cadmesh, step, os.path.join(tmp, "merged.glb"), ["--lods", "6", "--merge", "by-material"])
    s = r["export"]["structure"]
    print(f"`--lods 6 --merge by-material`: draw calls {s['draw_calls'][0]} → {s['draw_calls'][1]}; "
          f"parts left out of LOD1..LOD5 (each occurrence counted): {' / '.join(map(str, s['dropped']))} "
          f"of {s['nodes'][0]} nodes; triangles per level before merging (each part once): "
          f"{' / '.join(map(str, r['export']['lod_triangles']))}\n")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2:])
