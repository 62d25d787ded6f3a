//! Texel coverage of UV triangles: utilization, chart overlaps, and the atlas picture.

use crate::mesh::Mesh;
use std::collections::HashSet;

/// Calls `f(x, y)` for every texel of a `resolution`² grid whose centre lies in triangle `uv`
/// (coordinates in [0, 1]²; edges shared by two triangles are counted once, top-left rule).
pub fn texels(uv: [[f32; 2]; 3], resolution: u32, mut f: impl FnMut(u32, u32)) {
    let r = resolution as f64;
    let mut p = uv.map(|q| [q[0] as f64 * r, q[1] as f64 * r]);
    let area =
        (p[1][0] - p[0][0]) * (p[2][1] - p[0][1]) - (p[2][0] - p[0][0]) * (p[1][1] - p[0][1]);
    if area == 0.0 || !area.is_finite() {
        return;
    }
    if area < 0.0 {
        p.swap(1, 2);
    }
    let lo_x = p
        .iter()
        .map(|q| q[0])
        .fold(f64::INFINITY, f64::min)
        .floor()
        .max(0.0) as u32;
    let hi_x = (p
        .iter()
        .map(|q| q[0])
        .fold(f64::NEG_INFINITY, f64::max)
        .ceil() as i64)
        .clamp(0, resolution as i64) as u32;
    let lo_y = p
        .iter()
        .map(|q| q[1])
        .fold(f64::INFINITY, f64::min)
        .floor()
        .max(0.0) as u32;
    let hi_y = (p
        .iter()
        .map(|q| q[1])
        .fold(f64::NEG_INFINITY, f64::max)
        .ceil() as i64)
        .clamp(0, resolution as i64) as u32;
    let edge = |a: [f64; 2], b: [f64; 2], c: [f64; 2]| {
        (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
    };
    // Top-left rule: a centre exactly on an edge belongs to one side only.
    let owns = |a: [f64; 2], b: [f64; 2]| {
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        dy < 0.0 || (dy == 0.0 && dx > 0.0)
    };
    for y in lo_y..hi_y {
        for x in lo_x..hi_x {
            let c = [x as f64 + 0.5, y as f64 + 0.5];
            let inside = (0..3).all(|k| {
                let (a, b) = (p[k], p[(k + 1) % 3]);
                let e = edge(a, b, c);
                e > 0.0 || (e == 0.0 && owns(a, b))
            });
            if inside {
                f(x, y);
            }
        }
    }
}

/// Calls `f(x, y)` for every texel of a `resolution`² grid that triangle `uv` touches (as
/// xatlas counts occupied texels): no separating axis among the texel's two and the
/// triangle's three edge normals.
pub fn touched_texels(uv: [[f32; 2]; 3], resolution: u32, mut f: impl FnMut(u32, u32)) {
    let r = resolution as f64;
    let mut p = uv.map(|q| [q[0] as f64 * r, q[1] as f64 * r]);
    let area =
        (p[1][0] - p[0][0]) * (p[2][1] - p[0][1]) - (p[2][0] - p[0][0]) * (p[1][1] - p[0][1]);
    if !area.is_finite() || p.iter().flatten().any(|v| !v.is_finite()) {
        return;
    }
    if area < 0.0 {
        p.swap(1, 2);
    }
    let clamp = |v: f64| (v.max(0.0) as u32).min(resolution);
    let (lo_x, hi_x) = (
        clamp(p.iter().map(|q| q[0]).fold(f64::INFINITY, f64::min).floor()),
        clamp(
            p.iter()
                .map(|q| q[0])
                .fold(f64::NEG_INFINITY, f64::max)
                .ceil(),
        ),
    );
    let (lo_y, hi_y) = (
        clamp(p.iter().map(|q| q[1]).fold(f64::INFINITY, f64::min).floor()),
        clamp(
            p.iter()
                .map(|q| q[1])
                .fold(f64::NEG_INFINITY, f64::max)
                .ceil(),
        ),
    );
    for y in lo_y..hi_y {
        for x in lo_x..hi_x {
            let touches = (0..3).all(|k| {
                let (a, b) = (p[k], p[(k + 1) % 3]);
                [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)]
                    .iter()
                    .any(|(dx, dy)| {
                        let c = [x as f64 + dx, y as f64 + dy];
                        (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]) >= 0.0
                    })
            });
            if touches {
                f(x, y);
            }
        }
    }
}

/// Texels touched by any triangle, and the number of chart pairs that share a texel.
pub fn coverage(mesh: &Mesh, resolution: u32) -> (u64, u32) {
    let Some(uvs) = &mesh.uvs else { return (0, 0) };
    let charts = mesh.triangle_charts.as_deref().unwrap_or(&[]);
    let mut owner = vec![u32::MAX; resolution as usize * resolution as usize];
    let mut covered = 0u64;
    let mut pairs: HashSet<(u32, u32)> = HashSet::new();
    for (t, tri) in mesh.triangles.iter().enumerate() {
        let chart = charts.get(t).copied().unwrap_or(0);
        touched_texels(tri.map(|v| uvs[v as usize]), resolution, |x, y| {
            let slot = &mut owner[(y * resolution + x) as usize];
            if *slot == u32::MAX {
                *slot = chart;
                covered += 1;
            } else if *slot != chart {
                pairs.insert((chart.min(*slot), chart.max(*slot)));
            }
        });
    }
    (covered, pairs.len() as u32)
}

/// An RGB picture of the atlas, `size`² pixels, v up: each chart a checker of its own tint,
/// chart outlines dark, empty space grey.
pub fn picture(mesh: &Mesh, size: u32) -> Vec<u8> {
    let mut rgb = vec![48u8; size as usize * size as usize * 3];
    let Some(uvs) = &mesh.uvs else { return rgb };
    let charts = mesh.triangle_charts.as_deref().unwrap_or(&[]);
    let mut chart_at = vec![u32::MAX; size as usize * size as usize];
    for (t, tri) in mesh.triangles.iter().enumerate() {
        let chart = charts.get(t).copied().unwrap_or(0);
        texels(tri.map(|v| uvs[v as usize]), size, |x, y| {
            chart_at[(y * size + x) as usize] = chart;
        });
    }
    let checker = (size / 64).max(2);
    for y in 0..size {
        for x in 0..size {
            let c = chart_at[(y * size + x) as usize];
            if c == u32::MAX {
                continue;
            }
            let edge = [(1i64, 0i64), (-1, 0), (0, 1), (0, -1)]
                .iter()
                .any(|&(dx, dy)| {
                    let (nx, ny) = (x as i64 + dx, y as i64 + dy);
                    nx < 0
                        || ny < 0
                        || nx >= size as i64
                        || ny >= size as i64
                        || chart_at[(ny as u32 * size + nx as u32) as usize] != c
                });
            // A tint per chart from a hash of its id; light and dark squares of it.
            let h = c.wrapping_mul(2654435761);
            let tint = [(h >> 16) as u8, (h >> 8) as u8, h as u8].map(|v| 96 + v / 2);
            let dark = ((x / checker) + (y / checker)).is_multiple_of(2);
            let colour = if edge {
                [20, 20, 20]
            } else if dark {
                tint.map(|v| v / 2 + 40)
            } else {
                tint
            };
            // Rows top to bottom, so v = 1 is at the top.
            let row = size - 1 - y;
            let i = ((row * size + x) * 3) as usize;
            rgb[i..i + 3].copy_from_slice(&colour);
        }
    }
    rgb
}
