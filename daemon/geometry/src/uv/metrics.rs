//! How good a part's UVs are, measured as the literature and xatlas measure them.

use super::geom::{angles2, angles3, area3, l2_stretch, signed_area};
use crate::mesh::Mesh;
use glam::Vec3;
use std::collections::{HashMap, HashSet};

/// Quality of one part's UVs.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct UvMetrics {
    /// Charts.
    pub charts: u32,
    /// Sander et al.'s L2 stretch over the part, area-weighted, with texture area scaled to
    /// the surface area (1 = no stretch).
    pub stretch_l2: f64,
    /// The largest per-triangle L2 stretch, same scaling.
    pub stretch_max: f64,
    /// Mean and largest difference between a triangle's corner angles on the surface and in
    /// texture space, degrees.
    pub angle_mean_deg: f64,
    /// See `angle_mean_deg`.
    pub angle_max_deg: f64,
    /// Texels some triangle touches over all texels (xatlas's count of occupied texels).
    pub utilization: f64,
    /// Length of the seams (edges whose two sides have different UVs) over √(surface area).
    pub seam_ratio: f64,
    /// Triangles with non-positive texture area (while having surface area).
    pub flipped: u32,
    /// Pairs of charts that share a texel.
    pub overlapping_pairs: u32,
    /// Charts whose texture area is negative (mirrored).
    pub mirrored: u32,
}

/// One chart of a meshed part, as listed to users.
#[derive(Debug, Clone, PartialEq)]
pub struct ChartSummary {
    /// The chart's id (its index in the part's charts).
    pub id: u32,
    /// B-rep faces it covers.
    pub faces: Vec<u32>,
    /// Triangles in it.
    pub triangles: u32,
    /// Its area-weighted L2 stretch.
    pub stretch: f64,
    /// Its surface area, model units².
    pub area: f64,
}

/// The charts of a mesh with UVs (empty without).
pub fn charts(mesh: &Mesh) -> Vec<ChartSummary> {
    let (Some(uvs), Some(ids)) = (&mesh.uvs, &mesh.triangle_charts) else {
        return Vec::new();
    };
    let count = ids.iter().map(|&c| c as usize + 1).max().unwrap_or(0);
    let mut out: Vec<ChartSummary> = (0..count)
        .map(|id| ChartSummary {
            id: id as u32,
            faces: Vec::new(),
            triangles: 0,
            stretch: 0.0,
            area: 0.0,
        })
        .collect();
    let mut area2 = vec![0.0f64; count];
    let mut tris: Vec<Vec<usize>> = vec![Vec::new(); count];
    for (t, &c) in ids.iter().enumerate() {
        let c = c as usize;
        let q = mesh.corner_positions(t);
        let u = mesh.corner_uvs(uvs, t);
        out[c].faces.push(mesh.triangle_faces[t]);
        out[c].triangles += 1;
        out[c].area += area3(q);
        area2[c] += signed_area(u).max(0.0);
        tris[c].push(t);
    }
    for (c, chart) in out.iter_mut().enumerate() {
        chart.faces.sort_unstable();
        chart.faces.dedup();
        if chart.area <= 0.0 || area2[c] <= 0.0 {
            continue;
        }
        let k = (chart.area / area2[c]).sqrt();
        let mut sum = 0.0;
        for &t in &tris[c] {
            let q = mesh.corner_positions(t);
            let u = mesh.corner_uvs(uvs, t).map(|p| p * k);
            if let Some(s) = l2_stretch(q, u) {
                sum += s * s * area3(q);
            }
        }
        chart.stretch = (sum / chart.area).sqrt();
    }
    out.retain(|c| c.triangles > 0);
    out
}

/// Measures `mesh`'s `uvs` (with `triangle_charts`) in a `resolution`² atlas.
pub fn measure(mesh: &Mesh, resolution: u32) -> UvMetrics {
    let Some(uvs) = &mesh.uvs else {
        return UvMetrics::default();
    };
    let charts = mesh.triangle_charts.clone().unwrap_or_default();
    let q = |t: usize| mesh.corner_positions(t);
    let u = |t: usize| mesh.corner_uvs(uvs, t);
    let n = mesh.triangles.len();
    let a3: Vec<f64> = (0..n).map(|t| area3(q(t))).collect();
    let a2: Vec<f64> = (0..n).map(|t| signed_area(u(t))).collect();
    let total3: f64 = a3.iter().sum();
    let total2: f64 = a2.iter().map(|a| a.abs()).sum();
    let eps = 1e-12 * total3.max(1e-300);
    let mut m = UvMetrics {
        charts: charts.iter().copied().collect::<HashSet<u32>>().len() as u32,
        ..UvMetrics::default()
    };
    if total3 <= 0.0 || total2 <= 0.0 {
        return m;
    }
    let k = (total3 / total2).sqrt();
    let mut sum = 0.0;
    let mut weight = 0.0;
    let mut angle_sum = 0.0;
    let mut angle_count = 0usize;
    let mut chart_area: HashMap<u32, f64> = HashMap::new();
    for t in 0..n {
        if let Some(&c) = charts.get(t) {
            *chart_area.entry(c).or_default() += a2[t];
        }
        if a3[t] <= eps {
            continue;
        }
        if a2[t] <= 0.0 {
            m.flipped += 1;
            continue;
        }
        let uv = u(t).map(|p| p * k);
        if let Some(s) = l2_stretch(q(t), uv) {
            sum += s * s * a3[t];
            weight += a3[t];
            m.stretch_max = m.stretch_max.max(s);
        }
        let (x, y) = (angles3(q(t)), angles2(uv));
        for j in 0..3 {
            let d = (x[j] - y[j]).abs().to_degrees();
            angle_sum += d;
            angle_count += 1;
            m.angle_max_deg = m.angle_max_deg.max(d);
        }
    }
    m.stretch_l2 = if weight > 0.0 {
        (sum / weight).sqrt()
    } else {
        0.0
    };
    m.angle_mean_deg = if angle_count > 0 {
        angle_sum / angle_count as f64
    } else {
        0.0
    };
    m.mirrored = chart_area.values().filter(|&&a| a < 0.0).count() as u32;

    // Seams: point edges whose triangles on the two sides disagree on the UVs.
    let mut sides: HashMap<(u32, u32), Vec<(u32, u32)>> = HashMap::new();
    for tri in &mesh.triangles {
        for j in 0..3 {
            let (va, vb) = (tri[j], tri[(j + 1) % 3]);
            let (pa, pb) = (
                mesh.vertex_points[va as usize],
                mesh.vertex_points[vb as usize],
            );
            let (key, ends) = if pa < pb {
                ((pa, pb), (va, vb))
            } else {
                ((pb, pa), (vb, va))
            };
            sides.entry(key).or_default().push(ends);
        }
    }
    // Summed in a fixed order, so that the figure is the same in every process (hash maps
    // iterate in a per-process random order).
    let mut edges: Vec<_> = sides.iter().collect();
    edges.sort_unstable_by_key(|(k, _)| **k);
    let mut seam = 0.0;
    for ((pa, pb), ends) in edges {
        if ends.len() != 2 {
            continue;
        }
        let same = |x: u32, y: u32| uvs[x as usize] == uvs[y as usize];
        if !(same(ends[0].0, ends[1].0) && same(ends[0].1, ends[1].1)) {
            let (a, b) = (mesh.points[*pa as usize], mesh.points[*pb as usize]);
            seam += Vec3::from(a).as_dvec3().distance(Vec3::from(b).as_dvec3());
        }
    }
    m.seam_ratio = seam / total3.sqrt();

    let (covered, pairs) = super::raster::coverage(mesh, resolution);
    m.utilization = covered as f64 / (resolution as f64 * resolution as f64);
    m.overlapping_pairs = pairs;
    m
}
