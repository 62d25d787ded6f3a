"""Depth images of two .glb files from 26 directions, compared: what hidden-geometry removal
left out must not be visible, so every ray's first hit must be at the same distance in both.

Independent of cadmesh's own ray caster: trimesh's ray queries (rtree) over the scene flattened
to world space, from the 26 directions of a cube's faces, edges and corners, on a square grid
over the first file's bounding sphere, and on a small grid over each occurrence's own bounding
sphere (a part far smaller than the big grid's spacing would slip between its rays). Prints
JSON: rays cast, rays whose first hit differs (hit in one and not the other, or farther than
1e-6 of the diagonal apart), a few examples. The differing rays are also told apart by which way
they moved: `farther` (the second file's first hit is farther, or missing) is what removing
something visible does; `nearer` (a hit nearer, or where the first file had none) removal cannot
do — it is the ray test itself missing a triangle on a silhouette in one of the two runs (a ray
grazing an edge: moved by 1e-9 of the size, it may hit in both or miss in either), which a
comparison of two different files cannot rule out.
"""

import itertools
import json
import sys

import numpy as np
import trimesh


def world_mesh(path):
    scene = trimesh.load(path, force="scene")
    return scene, scene.to_geometry()


def occurrence_spheres(scene):
    """(centre, radius) of every occurrence's mesh, placed."""
    out = []
    for node in scene.graph.nodes_geometry:
        transform, geometry = scene.graph[node]
        corners = trimesh.transform_points(scene.geometry[geometry].bounds, transform)
        out.append(
            ((corners[0] + corners[1]) / 2, np.linalg.norm(corners[1] - corners[0]) / 2)
        )
    return out


def grid(centre, radius, direction, n, back):
    """`n` × `n` ray origins over the disc of (centre, radius), `back` behind it along the
    direction."""
    u = np.cross(
        direction, [0.0, 0.0, 1.0] if abs(direction[2]) < 0.9 else [1.0, 0.0, 0.0]
    )
    u /= np.linalg.norm(u)
    v = np.cross(direction, u)
    a = (np.arange(n) + 0.5) / n * 2 - 1
    ga, gb = np.meshgrid(a * radius, a * radius)
    start = centre - direction * back
    return start + ga.reshape(-1, 1) * u + gb.reshape(-1, 1) * v


def depths(mesh, origins, direction, batch=512):
    """First-hit distance of each ray (inf for a miss), in batches: trimesh's candidate lists
    grow with rays × the triangles their boxes cross, which on a plant is more than memory."""
    out = np.full(len(origins), np.inf)
    for at in range(0, len(origins), batch):
        o = origins[at : at + batch]
        dirs = np.tile(direction, (len(o), 1))
        locations, index_ray, _ = mesh.ray.intersects_location(
            o, dirs, multiple_hits=False
        )
        if len(index_ray):
            out[at + index_ray] = np.einsum(
                "ij,j->i", locations - o[index_ray], direction
            )
    return out


def main():
    (scene, before), (_, after) = world_mesh(sys.argv[1]), world_mesh(sys.argv[2])
    n = int(sys.argv[3]) if len(sys.argv) > 3 else 32
    per_part = int(sys.argv[4]) if len(sys.argv) > 4 else 6
    spheres = occurrence_spheres(scene)
    lo, hi = before.bounds
    centre, radius = (lo + hi) / 2, np.linalg.norm(hi - lo) / 2
    tolerance = 1e-6 * 2 * radius
    rays = differing = farther = nearer = 0
    examples = []
    for d in itertools.product((-1, 0, 1), repeat=3):
        if d == (0, 0, 0):
            continue
        direction = np.array(d, dtype=float)
        direction /= np.linalg.norm(direction)
        sheets = [grid(centre, radius, direction, n, 2 * radius)]
        for c, r in spheres:
            if r > 0:
                back = np.linalg.norm(c - centre) + 2 * radius
                sheets.append(grid(c, r, direction, per_part, back))
        origins = np.concatenate(sheets)
        d0, d1 = depths(before, origins, direction), depths(after, origins, direction)
        both_miss = np.isinf(d0) & np.isinf(d1)
        # inf − inf where both miss: excluded by both_miss anyway.
        with np.errstate(invalid="ignore"):
            diff = ~both_miss & ~(np.abs(d0 - d1) <= tolerance)
        rays += len(origins)
        differing += int(diff.sum())
        farther += int((diff & (d1 > d0)).sum())
        nearer += int((diff & (d1 < d0)).sum())
        for i in np.flatnonzero(diff)[:2]:
            if len(examples) < 8:
                examples.append(
                    {"direction": d, "before": float(d0[i]), "after": float(d1[i])}
                )
    print(
        json.dumps(
            {
                "directions": 26,
                "occurrences": len(spheres),
                "rays": rays,
                "differing": differing,
                "farther": farther,
                "nearer": nearer,
                "triangles_before": len(before.faces),
                "triangles_after": len(after.faces),
                "examples": examples,
            }
        )
    )


if __name__ == "__main__":
    main()
