"""Depth images of two .glb files from 26 directions, compared: what hidden-geometry removal
left out must not be visible, so every ray's first hit must be at the same distance in both.

Independent of cadmesh's own ray caster: trimesh's ray queries (rtree) over the scene flattened
to world space, from the 26 directions of a cube's faces, edges and corners, on a square grid
over the first file's bounding sphere. Prints JSON: rays cast, rays whose first hit differs
(hit in one and not the other, or farther than 1e-6 of the diagonal apart), a few examples.
"""

import itertools
import json
import sys

import numpy as np
import trimesh


def world_mesh(path):
    scene = trimesh.load(path, force="scene")
    return scene.dump(concatenate=True)


def depths(mesh, origins, direction):
    dirs = np.tile(direction, (len(origins), 1))
    out = np.full(len(origins), np.inf)
    locations, index_ray, _ = mesh.ray.intersects_location(origins, dirs, multiple_hits=False)
    if len(index_ray):
        d = np.einsum("ij,j->i", locations - origins[index_ray], direction)
        out[index_ray] = d
    return out


def main():
    before, after = world_mesh(sys.argv[1]), world_mesh(sys.argv[2])
    n = int(sys.argv[3]) if len(sys.argv) > 3 else 32
    lo, hi = before.bounds
    centre, radius = (lo + hi) / 2, np.linalg.norm(hi - lo) / 2
    tolerance = 1e-6 * 2 * radius
    rays = differing = 0
    examples = []
    for d in itertools.product((-1, 0, 1), repeat=3):
        if d == (0, 0, 0):
            continue
        direction = np.array(d, dtype=float)
        direction /= np.linalg.norm(direction)
        u = np.cross(direction, [0.0, 0.0, 1.0] if abs(direction[2]) < 0.9 else [1.0, 0.0, 0.0])
        u /= np.linalg.norm(u)
        v = np.cross(direction, u)
        a = (np.arange(n) + 0.5) / n * 2 - 1
        ga, gb = np.meshgrid(a * radius, a * radius)
        start = centre - direction * 2 * radius
        origins = start + ga.reshape(-1, 1) * u + gb.reshape(-1, 1) * v
        d0, d1 = depths(before, origins, direction), depths(after, origins, direction)
        both_miss = np.isinf(d0) & np.isinf(d1)
        diff = ~both_miss & ~(np.abs(d0 - d1) <= tolerance)
        rays += len(origins)
        differing += int(diff.sum())
        for i in np.flatnonzero(diff)[:2]:
            if len(examples) < 8:
                examples.append({"direction": d, "before": float(d0[i]), "after": float(d1[i])})
    print(
        json.dumps(
            {
                "directions": 26,
                "rays": rays,
                "differing": differing,
                "triangles_before": len(before.faces),
                "triangles_after": len(after.faces),
                "examples": examples,
            }
        )
    )


if __name__ == "__main__":
    main()
