"""UV quality measured independently of cadmesh's own code (numpy only), for the tests and for
the xatlas comparison (scripts/bench/uv_compare.py), so both tools are judged by one ruler.

measure(positions, uvs, faces, resolution) -> dict with: charts, stretch_l2 (Sander et al.
2001, area-weighted, texture area scaled to the surface area), stretch_max, angle_mean_deg,
angle_max_deg, utilization (texels some triangle touches / all texels, as xatlas counts
occupied texels), seam_ratio (seam length / sqrt(surface area)), flipped, overlapping_pairs (pairs of
charts sharing a texel), mirrored (charts with negative total texture area).

Used as a script: python uv_metrics.py FILE.glb [RESOLUTION [TEXCOORD_n]] prints one JSON object per glTF
mesh ({"name": {...metrics, "uv_min", "uv_max"}}), reading TEXCOORD_0 with v flipped back to
the bottom-left origin that FBX and the metrics use.
"""
import json
import math
import sys

import numpy as np


def _charts(uvs, faces):
    """Faces sharing an edge with the same UVs at both ends are in one chart."""
    n = len(faces)
    parent = np.arange(n)

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    key = {}
    for f, tri in enumerate(faces):
        for k in range(3):
            a, b = int(tri[k]), int(tri[(k + 1) % 3])
            e = (min(a, b), max(a, b))
            if e in key:
                ra, rb = find(f), find(key[e])
                parent[ra] = rb
            else:
                key[e] = f
    return np.array([find(i) for i in range(n)])


def measure(positions, uvs, faces, resolution, height=None):
    """`resolution` is the atlas width in texels; `height` its height (default: square)."""
    positions = np.asarray(positions, dtype=np.float64)
    uvs = np.asarray(uvs, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    # Vertices are unique per (position, uv) in a glTF; weld identical ones so that charts
    # are found through shared edges.
    key = np.round(np.hstack([positions, uvs]), 9)
    _, inverse = np.unique(key, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    f = inverse[faces]
    p = np.zeros((inverse.max() + 1, 3))
    t = np.zeros((inverse.max() + 1, 2))
    p[inverse] = positions
    t[inverse] = uvs
    q0, q1, q2 = p[f[:, 0]], p[f[:, 1]], p[f[:, 2]]
    s0, s1, s2 = t[f[:, 0]], t[f[:, 1]], t[f[:, 2]]
    a3 = 0.5 * np.linalg.norm(np.cross(q1 - q0, q2 - q0), axis=1)
    a2 = 0.5 * ((s1[:, 0] - s0[:, 0]) * (s2[:, 1] - s0[:, 1]) - (s2[:, 0] - s0[:, 0]) * (s1[:, 1] - s0[:, 1]))
    total3 = a3.sum()
    eps = 1e-12 * max(total3, 1e-300)
    solid = a3 > eps
    flipped = int(np.count_nonzero(solid & (a2 <= 0)))
    good = solid & (a2 > 0)
    k = math.sqrt(total3 / max(np.abs(a2).sum(), 1e-300))
    ts0, ts1, ts2 = s0 * k, s1 * k, s2 * k
    A = 0.5 * ((ts1[:, 0] - ts0[:, 0]) * (ts2[:, 1] - ts0[:, 1]) - (ts2[:, 0] - ts0[:, 0]) * (ts1[:, 1] - ts0[:, 1]))
    with np.errstate(divide="ignore", invalid="ignore"):
        Ss = (q0 * (ts1[:, 1] - ts2[:, 1])[:, None] + q1 * (ts2[:, 1] - ts0[:, 1])[:, None] + q2 * (ts0[:, 1] - ts1[:, 1])[:, None]) / (2 * A)[:, None]
        St = (q0 * (ts2[:, 0] - ts1[:, 0])[:, None] + q1 * (ts0[:, 0] - ts2[:, 0])[:, None] + q2 * (ts1[:, 0] - ts0[:, 0])[:, None]) / (2 * A)[:, None]
        l2 = np.sqrt(((Ss * Ss).sum(1) + (St * St).sum(1)) / 2)
    w = a3[good]
    stretch_l2 = float(np.sqrt((l2[good] ** 2 * w).sum() / w.sum())) if w.sum() > 0 else 0.0
    stretch_max = float(l2[good].max()) if good.any() else 0.0

    def angles(a, b, c):
        def ang(x, y, z):
            u, v = y - x, z - x
            d = np.linalg.norm(u, axis=1) * np.linalg.norm(v, axis=1)
            with np.errstate(divide="ignore", invalid="ignore"):
                return np.arccos(np.clip((u * v).sum(1) / d, -1, 1))
        return np.stack([ang(a, b, c), ang(b, c, a), ang(c, a, b)], axis=1)

    pad = lambda x: np.hstack([x, np.zeros((len(x), 1))])
    d = np.abs(angles(q0, q1, q2) - angles(pad(ts0), pad(ts1), pad(ts2)))[good]
    d = np.degrees(d[np.isfinite(d)])

    chart = _charts(t, f)
    ids, chart = np.unique(chart, return_inverse=True)
    chart_area = np.bincount(chart, weights=a2)
    mirrored = int(np.count_nonzero(chart_area < 0))

    # Seams: position edges whose two triangles disagree on the UVs there.
    pkey = np.unique(np.round(p, 9), axis=0, return_inverse=True)[1].reshape(-1)
    sides = {}
    for fi, tri in enumerate(f):
        for kk in range(3):
            a, b = int(tri[kk]), int(tri[(kk + 1) % 3])
            pa, pb = int(pkey[a]), int(pkey[b])
            e = (pa, pb) if pa < pb else (pb, pa)
            ends = (a, b) if pa < pb else (b, a)
            sides.setdefault(e, []).append(ends)
    seam = 0.0
    for e, s in sides.items():
        if len(s) == 2 and (s[0][0] != s[1][0] or s[0][1] != s[1][1]):
            seam += float(np.linalg.norm(p[s[0][0]] - p[s[0][1]]))

    # Texel coverage at texel centres, owner chart per texel.
    R = int(resolution)
    H = int(height or resolution)
    owner = np.full((H, R), -1, dtype=np.int64)
    pairs = set()
    for fi in range(len(f)):
        tri = t[f[fi]] * np.array([R, H])
        if (tri[1, 0] - tri[0, 0]) * (tri[2, 1] - tri[0, 1]) - (tri[2, 0] - tri[0, 0]) * (tri[1, 1] - tri[0, 1]) < 0:
            tri = tri[[0, 2, 1]]
        if not np.isfinite(tri).all():
            continue
        lo = np.maximum(np.floor(tri.min(0)).astype(int), 0)
        hi = np.minimum(np.ceil(tri.max(0)).astype(int), [R, H])
        if hi[0] <= lo[0] or hi[1] <= lo[1]:
            continue
        # A texel counts when the triangle touches it (as xatlas counts occupied texels):
        # separating axes are the texel's two and the triangle's three edge normals.
        xs, ys = np.meshgrid(np.arange(lo[0], hi[0]) + 0.5, np.arange(lo[1], hi[1]) + 0.5)
        inside = np.ones(xs.shape, dtype=bool)
        for kk in range(3):
            a, b = tri[kk], tri[(kk + 1) % 3]
            best = None
            for dx in (-0.5, 0.5):
                for dy in (-0.5, 0.5):
                    e = (b[0] - a[0]) * (ys + dy - a[1]) - (b[1] - a[1]) * (xs + dx - a[0])
                    best = e if best is None else np.maximum(best, e)
            inside &= best >= 0
        yy = (ys[inside] - 0.5).astype(int)
        xx = (xs[inside] - 0.5).astype(int)
        cur = owner[yy, xx]
        c = int(chart[fi])
        for o in np.unique(cur[(cur >= 0) & (cur != c)]):
            pairs.add((min(c, int(o)), max(c, int(o))))
        owner[yy, xx] = np.where(cur < 0, c, cur)
    return {
        "charts": int(len(ids)),
        "stretch_l2": stretch_l2,
        "stretch_max": stretch_max,
        "angle_mean_deg": float(d.mean()) if len(d) else 0.0,
        "angle_max_deg": float(d.max()) if len(d) else 0.0,
        "utilization": float(np.count_nonzero(owner >= 0)) / (R * H),
        "seam_ratio": seam / math.sqrt(total3) if total3 > 0 else 0.0,
        "flipped": flipped,
        "overlapping_pairs": len(pairs),
        "mirrored": mirrored,
        "uv_min": [float(x) for x in uvs.min(0)] if len(uvs) else [0, 0],
        "uv_max": [float(x) for x in uvs.max(0)] if len(uvs) else [0, 0],
    }


def _accessor(gltf, binary, index):
    acc = gltf["accessors"][index]
    view = gltf["bufferViews"][acc["bufferView"]]
    dtype = {5126: np.float32, 5125: np.uint32, 5123: np.uint16, 5121: np.uint8}[acc["componentType"]]
    width = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}[acc["type"]]
    start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
    data = np.frombuffer(binary, dtype=dtype, count=acc["count"] * width, offset=start)
    return data.reshape(acc["count"], width) if width > 1 else data


def glb_meshes(path, texcoord="TEXCOORD_0"):
    """(name, positions, uvs with v up, faces) per glTF mesh, its primitives concatenated;
    read straight from the GLB container (no glTF library in between)."""
    import struct

    raw = open(path, "rb").read()
    magic, _, _ = struct.unpack_from("<4sII", raw, 0)
    assert magic == b"glTF", path
    offset, gltf, binary = 12, None, b""
    while offset < len(raw):
        length, kind = struct.unpack_from("<I4s", raw, offset)
        chunk = raw[offset + 8: offset + 8 + length]
        if kind == b"JSON":
            gltf = json.loads(chunk)
        elif kind == b"BIN\x00":
            binary = chunk
        offset += 8 + length
    for mesh in gltf["meshes"]:
        pos, uvs, faces, base = [], [], [], 0
        for prim in mesh["primitives"]:
            attrs = prim["attributes"]
            v = _accessor(gltf, binary, attrs["POSITION"]).astype(np.float64)
            if texcoord not in attrs:
                uvs = None
            elif uvs is not None:
                uv = _accessor(gltf, binary, attrs[texcoord]).astype(np.float64).copy()
                uv[:, 1] = 1.0 - uv[:, 1]
                uvs.append(uv)
            idx = _accessor(gltf, binary, prim["indices"]).astype(np.int64).reshape(-1, 3)
            pos.append(v)
            faces.append(idx + base)
            base += len(v)
        yield (mesh.get("name", ""), np.vstack(pos), None if uvs is None else np.vstack(uvs), np.vstack(faces))


def main(path, resolution=1024, texcoord="TEXCOORD_0"):
    out = {}
    for name, v, uv, f in glb_meshes(path, texcoord):
        out[name] = None if uv is None else measure(v, uv, f, resolution)
    print(json.dumps(out, ensure_ascii=False))


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 1024,
         sys.argv[3] if len(sys.argv) > 3 else "TEXCOORD_0")
