"""Comparison (not a test) of cadmesh's UVs with xatlas on the very same meshes.

For each STEP file: cadmesh converts it to .glb twice, without and with UVs (fresh caches, so
the difference is the UV time); xatlas then unwraps each part's mesh from that .glb, welded by
position, at the same resolution and padding. Both results are measured by one independent
ruler (tests/readers/uv_metrics.py). Prints a Markdown table per part and a total.

Usage: python uv_compare.py CADMESH_BIN RESOLUTION PADDING FILE...
"""
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np
import xatlas

here = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(here, "../../tests/readers"))
import uv_metrics  # noqa: E402


def convert(cadmesh, step, out, extra):
    with tempfile.TemporaryDirectory() as data:
        t = time.perf_counter()
        subprocess.run([cadmesh, "--quiet", "--data-dir", data, "convert", step, "-o", out, *extra], check=True)
        return time.perf_counter() - t


def weld(positions, faces):
    key, inverse = np.unique(np.round(positions, 7), axis=0, return_inverse=True)
    return key.astype(np.float32), inverse.reshape(-1)[faces].astype(np.uint32)


def xatlas_uv(positions, faces, resolution, padding):
    """xatlas at `resolution`: its own estimate of the density leaves the atlas smaller than
    asked, which would make `padding` relatively larger than ours, so the density is raised
    until one atlas just fits. The time is that of the final run."""

    def run(texels_per_unit):
        atlas = xatlas.Atlas()
        atlas.add_mesh(positions, faces)
        pack = xatlas.PackOptions()
        pack.resolution = resolution
        pack.padding = padding
        pack.texels_per_unit = texels_per_unit
        t = time.perf_counter()
        atlas.generate(xatlas.ChartOptions(), pack)
        return atlas, time.perf_counter() - t

    atlas, elapsed = run(0.0)
    used = lambda a: float(np.max(a[0][2])) if a.atlas_count == 1 else 2.0
    best = (atlas, elapsed, used(atlas))
    tpu = atlas.texels_per_unit
    # With a resolution, xatlas always reports a resolution² atlas; how much of it the charts
    # use shows in their coordinates. Grow the density until they reach the far side.
    for _ in range(8):
        u = used(atlas)
        tpu *= 0.98 / u if u <= 1.0 else 0.93
        atlas, elapsed = run(tpu)
        u = used(atlas)
        if u <= 1.0 and (best[2] > 1.0 or u * tpu > best[2] * best[0].texels_per_unit):
            best = (atlas, elapsed, u)
    atlas, elapsed, _ = best
    vmapping, indices, uvs = atlas[0]
    # Utilization over xatlas's own (possibly narrower) rectangle, not our square: a texture of
    # that size would do.
    return positions[vmapping], uvs, indices, elapsed, (atlas.width or resolution, atlas.height or resolution)


def row(name, m, seconds):
    return (f"{m['charts']} | {m['stretch_l2']:.3f} | {m['utilization'] * 100:.0f}% | {m['seam_ratio']:.2f} | "
            f"{m['flipped']} | {m['overlapping_pairs']} | {m['mirrored']} | {seconds}")


def main(cadmesh, resolution, padding, files):
    resolution, padding = int(resolution), int(padding)
    lines = [
        "| part | tool | charts | L2 stretch | utilization | seams/√area | flipped | overlapping pairs | mirrored charts | time |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    totals = {"cadmesh": [], "xatlas": []}
    labels = []
    times = {"cadmesh": 0.0, "xatlas": 0.0}
    for step in files:
        with tempfile.TemporaryDirectory() as tmp:
            plain = os.path.join(tmp, "plain.glb")
            ours = os.path.join(tmp, "ours.glb")
            base = convert(cadmesh, step, plain, ["--no-uv"])
            with_uv = convert(cadmesh, step, ours, ["--uv-resolution", str(resolution), "--uv-padding", str(padding)])
            ours_time = max(with_uv - base, 0.0)
            times["cadmesh"] += ours_time
            file_x = 0.0
            for name, v, uv, f in uv_metrics.glb_meshes(ours):
                if uv is None or len(f) == 0:
                    continue
                area = float(0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1).sum())
                m_ours = uv_metrics.measure(v, uv, f, resolution)
                wv, wf = weld(v, f)
                xv, xuv, xf, xt, (width, height) = xatlas_uv(wv, wf, resolution, padding)
                # xatlas does not say which way its v axis points: judge it in the orientation
                # that flips fewer of its triangles.
                m_x = uv_metrics.measure(xv, xuv, xf, width, height)
                turned = np.column_stack([xuv[:, 0], 1.0 - xuv[:, 1]])
                m_t = uv_metrics.measure(xv, turned, xf, width, height)
                if m_t["flipped"] < m_x["flipped"]:
                    m_x = m_t
                file_x += xt
                totals["cadmesh"].append((m_ours, area))
                totals["xatlas"].append((m_x, area))
                labels.append(f"{os.path.basename(step)}: {name}")
                label = f"{os.path.basename(step)}: {name}"[:60]
                lines.append(f"| {label} | cadmesh | {row(name, m_ours, '')} |")
                lines.append(f"| | xatlas | {row(name, m_x, f'{xt:.2f} s')} |")
            times["xatlas"] += file_x
            lines.append(f"| {os.path.basename(step)} (all parts) | cadmesh | | | | | | | | {ours_time:.2f} s |")
            lines.append(f"| | xatlas | | | | | | | | {file_x:.2f} s |")
        print(f"uv_compare: {step} done", file=sys.stderr)
    lines.append("")
    lines.append("| total | charts | L2 stretch (area-weighted) | utilization (mean) | seams/√area (mean) | flipped | overlapping pairs | mirrored charts | time |")
    lines.append("|---|---|---|---|---|---|---|---|---|")
    for tool, parts in totals.items():
        w = sum(a for _, a in parts) or 1.0
        s = np.sqrt(sum(m["stretch_l2"] ** 2 * a for m, a in parts) / w)
        lines.append(
            f"| {tool} ({len(parts)} parts) | {sum(m['charts'] for m, _ in parts)} | {s:.3f} | "
            f"{np.mean([m['utilization'] for m, _ in parts]) * 100:.1f}% | {np.mean([m['seam_ratio'] for m, _ in parts]):.2f} | "
            f"{sum(m['flipped'] for m, _ in parts)} | {sum(m['overlapping_pairs'] for m, _ in parts)} | "
            f"{sum(m['mirrored'] for m, _ in parts)} | {times[tool]:.2f} s |")
    # Per part, where cadmesh loses to xatlas: more charts, or less of the atlas used (by more
    # than half a percentage point: the ruler's own rounding).
    losses, unusable = [], []
    for label, (ours, _), (theirs, _) in zip(labels, totals["cadmesh"], totals["xatlas"]):
        if theirs["utilization"] == 0:
            # xatlas's UVs for the part cover no texel (it failed on it): nothing to compare with.
            unusable.append(label)
            continue
        why = []
        if ours["charts"] > theirs["charts"]:
            why.append(f"charts {ours['charts']} vs {theirs['charts']}")
        if ours["utilization"] < theirs["utilization"] - 0.005:
            why.append(f"utilization {ours['utilization'] * 100:.1f}% vs {theirs['utilization'] * 100:.1f}%")
        if why:
            losses.append(f"- {label}: {', '.join(why)}")
    lines.append("")
    lines.append(f"cadmesh loses to xatlas on {len(losses)} of {len(labels)} parts:" if losses
                 else f"cadmesh loses to xatlas on none of the {len(labels)} parts.")
    lines.extend(losses)
    if unusable:
        lines.append(f"xatlas's UVs cover no texel (no atlas to compare with) for: {', '.join(unusable)}")
    print("\n".join(lines))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4:])
