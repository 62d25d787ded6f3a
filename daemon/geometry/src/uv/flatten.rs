//! Flattening one chart: least-squares conformal maps (Lévy et al. 2002) with a free boundary,
//! solved by preconditioned conjugate gradients.
//!
//! Why LSCM for every chart, developable or not: on each triangle the energy is the squared
//! Cauchy–Riemann residual of the piecewise-linear map, so it is zero exactly for maps that are
//! a similarity on every triangle. Triangles that share an edge must then share the scale too,
//! so on a connected mesh that can be unfolded without distortion — any triangulation of a
//! plane, cylinder, cone or extrusion face, holes included — the minimum is that unfolding, up
//! to one similarity (fixed by two pinned nodes and a final rescale to the 3D area). Curved
//! faces get the conformal map, which keeps angles and spreads the area distortion smoothly.
//! Orientation-preserving maps are the only zero-energy ones, so charts come out unmirrored.
//!
//! The normal matrix is a 2n × 2n sparse symmetric positive semi-definite matrix (definite once
//! two nodes are pinned on a connected chart); CG with a Jacobi preconditioner, warm-started
//! from the surface's own (u, v) where the caller has it, converges in a few hundred iterations
//! on the charts of real parts.

use super::geom::signed_area;
use glam::{DVec2, DVec3};

/// Nodes and triangles of one connected chart.
pub struct ChartMesh<'a> {
    /// Node positions, model units.
    pub positions: &'a [DVec3],
    /// Node triples, counter-clockwise seen from outside.
    pub triangles: &'a [[u32; 3]],
}

/// Sparse symmetric matrix in compressed rows (both triangles stored).
struct Csr {
    starts: Vec<usize>,
    cols: Vec<u32>,
    vals: Vec<f64>,
}

impl Csr {
    /// The matrix summing triplets (row, column, value). Triplets are bucketed by row (a
    /// counting sort), then each row's few entries sorted and summed: O(m + Σ k log k) for m
    /// triplets and rows of k, where one global sort of all m cost a tenth of a conversion.
    fn from_triplets(n: usize, t: Vec<(u32, u32, f64)>) -> Csr {
        let mut bucket = vec![0usize; n + 1];
        for &(r, _, _) in &t {
            bucket[r as usize + 1] += 1;
        }
        for i in 0..n {
            bucket[i + 1] += bucket[i];
        }
        let mut fill = bucket.clone();
        let mut by_row: Vec<(u32, f64)> = vec![(0, 0.0); t.len()];
        for (r, c, v) in t {
            by_row[fill[r as usize]] = (c, v);
            fill[r as usize] += 1;
        }
        let mut starts = vec![0usize; n + 1];
        let mut cols = Vec::with_capacity(by_row.len());
        let mut vals: Vec<f64> = Vec::with_capacity(by_row.len());
        for r in 0..n {
            let row = &mut by_row[bucket[r]..bucket[r + 1]];
            row.sort_unstable_by_key(|&(c, _)| c);
            let mut last = None;
            for &(c, v) in row.iter() {
                if last == Some(c) {
                    if let Some(x) = vals.last_mut() {
                        *x += v;
                    }
                    continue;
                }
                last = Some(c);
                cols.push(c);
                vals.push(v);
            }
            starts[r + 1] = cols.len();
        }
        Csr { starts, cols, vals }
    }

    fn mul(&self, x: &[f64], out: &mut [f64]) {
        for (r, o) in out.iter_mut().enumerate() {
            let mut s = 0.0;
            for k in self.starts[r]..self.starts[r + 1] {
                s += self.vals[k] * x[self.cols[k] as usize];
            }
            *o = s;
        }
    }

    fn diagonal(&self) -> Vec<f64> {
        (0..self.starts.len() - 1)
            .map(|r| {
                (self.starts[r]..self.starts[r + 1])
                    .find(|&k| self.cols[k] as usize == r)
                    .map_or(0.0, |k| self.vals[k])
            })
            .collect()
    }
}

/// The LSCM normal matrix of `chart` (2 unknowns per node, u then v) and the chart's 3D area.
fn assemble(chart: &ChartMesh) -> (Csr, f64) {
    let n = chart.positions.len();
    let mut triplets = Vec::with_capacity(chart.triangles.len() * 36);
    let mut area3 = 0.0;
    for t in chart.triangles {
        let [p0, p1, p2] = t.map(|i| chart.positions[i as usize]);
        let e1 = p1 - p0;
        let e2 = p2 - p0;
        let normal = e1.cross(e2);
        let twice_area = normal.length();
        let len1 = e1.length();
        if twice_area <= 1e-300 || len1 <= 1e-300 {
            continue;
        }
        area3 += twice_area / 2.0;
        // The triangle in its own orthonormal frame, counter-clockwise.
        let ex = e1 / len1;
        let ey = normal.cross(ex) / twice_area;
        let local = [[0.0, 0.0], [len1, 0.0], [e2.dot(ex), e2.dot(ey)]];
        // Gradient of each hat function: the opposite edge turned a quarter, over twice the area.
        let grad: [[f64; 2]; 3] = std::array::from_fn(|j| {
            let a = local[(j + 1) % 3];
            let b = local[(j + 2) % 3];
            [-(b[1] - a[1]) / twice_area, (b[0] - a[0]) / twice_area]
        });
        let w = (twice_area / 2.0).sqrt();
        // Cauchy–Riemann residuals: u_x − v_y and u_y + v_x, weighted by √area.
        let mut rows = [[(0u32, 0.0f64); 6]; 2];
        for j in 0..3 {
            let (u, v) = (2 * t[j], 2 * t[j] + 1);
            rows[0][2 * j] = (u, w * grad[j][0]);
            rows[0][2 * j + 1] = (v, -w * grad[j][1]);
            rows[1][2 * j] = (u, w * grad[j][1]);
            rows[1][2 * j + 1] = (v, w * grad[j][0]);
        }
        for row in &rows {
            for &(a, va) in row {
                for &(b, vb) in row {
                    triplets.push((a, b, va * vb));
                }
            }
        }
    }
    (Csr::from_triplets(2 * n, triplets), area3)
}

/// The conformal flattening of `chart`, scaled so that its area equals the 3D area; `None`
/// when the chart has no triangle with area or the solver does not converge. `iterations`
/// counts the solver's steps.
pub fn lscm(chart: &ChartMesh, warm: Option<&[DVec2]>, iterations: &mut u64) -> Option<Vec<DVec2>> {
    let n = chart.positions.len();
    if n < 3 {
        return None;
    }
    let (q, area3) = assemble(chart);
    if area3 <= 0.0 {
        return None;
    }

    // Pins: two nodes far apart, where the warm start (or a straight line) puts them.
    let far = |from: usize| {
        (0..n)
            .max_by(|&a, &b| {
                let da = chart.positions[a].distance(chart.positions[from]);
                let db = chart.positions[b].distance(chart.positions[from]);
                da.total_cmp(&db)
            })
            .unwrap_or(0)
    };
    let a = far(0);
    let b = far(a);
    if a == b {
        return None;
    }
    let mut x = vec![0.0; 2 * n];
    match warm {
        Some(w) if w.len() == n => {
            for (i, uv) in w.iter().enumerate() {
                x[2 * i] = uv.x;
                x[2 * i + 1] = uv.y;
            }
        }
        _ => {
            x[2 * b] = chart.positions[b].distance(chart.positions[a]);
        }
    }
    let mut pinned = vec![false; 2 * n];
    for k in [2 * a, 2 * a + 1, 2 * b, 2 * b + 1] {
        pinned[k] = true;
    }
    if !conjugate_gradients(&q, &mut x, &pinned, iterations) {
        return None;
    }
    let uv: Vec<DVec2> = (0..n).map(|i| DVec2::new(x[2 * i], x[2 * i + 1])).collect();
    let area2: f64 = chart
        .triangles
        .iter()
        .map(|t| signed_area(t.map(|i| uv[i as usize])))
        .sum();
    if !(area2.is_finite() && area2.abs() > 0.0) {
        return None;
    }
    let s = (area3 / area2.abs()).sqrt();
    Some(uv.into_iter().map(|p| p * s).collect())
}

/// The conformal layout of `chart` with the nodes marked `fixed` held where `start` puts them,
/// the others moved to minimize the energy, from `start`: a local relaxation (no pins chosen,
/// no rescaling — the fixed nodes set position and scale). `None` when nothing is free, no
/// triangle has area or the solver does not converge. O(iterations × chart size).
pub fn relax(
    chart: &ChartMesh,
    start: &[DVec2],
    fixed: &[bool],
    iterations: &mut u64,
) -> Option<Vec<DVec2>> {
    let n = chart.positions.len();
    if start.len() != n || fixed.len() != n || fixed.iter().all(|&f| f) || fixed.iter().all(|&f| !f)
    {
        return None;
    }
    let (q, area3) = assemble(chart);
    if area3 <= 0.0 {
        return None;
    }
    let mut x: Vec<f64> = start.iter().flat_map(|p| [p.x, p.y]).collect();
    let pinned: Vec<bool> = fixed.iter().flat_map(|&f| [f, f]).collect();
    if !conjugate_gradients(&q, &mut x, &pinned, iterations) {
        return None;
    }
    let uv: Vec<DVec2> = (0..n).map(|i| DVec2::new(x[2 * i], x[2 * i + 1])).collect();
    // Held nodes that do not pin position, turn and scale (fewer than two apart) leave the
    // energy's trivial minimum open: everything shrunk onto them. A layout whose area drifted
    // far from its start's is that, or close to it.
    let area = |uv: &[DVec2]| -> f64 {
        chart
            .triangles
            .iter()
            .map(|t| signed_area(t.map(|i| uv[i as usize])))
            .sum()
    };
    let (before, after) = (area(start), area(&uv));
    let kept = before > 0.0 && after > 0.5 * before && after < 2.0 * before;
    (kept && uv.iter().all(|p| p.is_finite())).then_some(uv)
}

/// Solves `Q x = 0` for the free entries of `x`, the pinned ones held, by Jacobi-preconditioned
/// conjugate gradients. Returns whether it converged.
fn conjugate_gradients(q: &Csr, x: &mut [f64], pinned: &[bool], iterations: &mut u64) -> bool {
    let m = x.len();
    let diag = q.diagonal();
    let inv: Vec<f64> = diag
        .iter()
        .zip(pinned)
        .map(|(&d, &p)| if p || d <= 0.0 { 0.0 } else { 1.0 / d })
        .collect();
    let mut qx = vec![0.0; m];
    q.mul(x, &mut qx);
    let mut r: Vec<f64> = (0..m)
        .map(|i| if pinned[i] { 0.0 } else { -qx[i] })
        .collect();
    let mut z: Vec<f64> = r.iter().zip(&inv).map(|(a, b)| a * b).collect();
    let mut p = z.clone();
    let mut rz: f64 = dot_n(&r, &z);
    // The scale of the system: the right-hand side, i.e. the residual with the free entries
    // at zero and only the pins set. Measuring against the warm start's own residual instead
    // would make a good start's target needlessly strict.
    let pins_only: Vec<f64> = (0..m).map(|i| if pinned[i] { x[i] } else { 0.0 }).collect();
    let mut rhs = vec![0.0; m];
    q.mul(&pins_only, &mut rhs);
    let reference = (0..m)
        .filter(|&i| !pinned[i])
        .map(|i| rhs[i] * rhs[i])
        .sum::<f64>()
        .sqrt()
        .max(1e-300);
    // Texture coordinates need a few significant digits, not ten: a residual a millionth of
    // the right-hand side is far below a texel. A warm start close to the answer ends in a
    // handful of steps; the cap bounds the cost of the rest.
    let limit = (2 * m).clamp(500, 4000);
    let mut qp = vec![0.0; m];
    for _ in 0..limit {
        *iterations += 1;
        let rr = dot_n(&r, &r).sqrt();
        if rr <= 1e-6 * reference || rr <= 1e-280 {
            return true;
        }
        q.mul(&p, &mut qp);
        for i in 0..m {
            if pinned[i] {
                qp[i] = 0.0;
            }
        }
        let pqp = dot_n(&p, &qp);
        if pqp.abs() <= 1e-300 || !pqp.is_finite() {
            return rr <= 1e-4 * reference;
        }
        let alpha = rz / pqp;
        for i in 0..m {
            x[i] += alpha * p[i];
            r[i] -= alpha * qp[i];
        }
        for i in 0..m {
            z[i] = r[i] * inv[i];
        }
        let rz_next = dot_n(&r, &z);
        let beta = rz_next / rz;
        rz = rz_next;
        for i in 0..m {
            p[i] = z[i] + beta * p[i];
        }
    }
    // Not converged to the target but well on the way: the caller's checks decide.
    dot_n(&r, &r).sqrt() <= 1e-3 * reference
}

fn dot_n(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A half cylinder of radius 2 and height 3, as rows of quads split in two.
    fn half_cylinder(segments: usize) -> (Vec<DVec3>, Vec<[u32; 3]>) {
        let mut p = Vec::new();
        for i in 0..=segments {
            let a = std::f64::consts::PI * i as f64 / segments as f64;
            p.push(DVec3::new(2.0 * a.cos(), 2.0 * a.sin(), 0.0));
            p.push(DVec3::new(2.0 * a.cos(), 2.0 * a.sin(), 3.0));
        }
        let mut t = Vec::new();
        for i in 0..segments as u32 {
            let (a, b, c, d) = (2 * i, 2 * i + 1, 2 * i + 2, 2 * i + 3);
            // Outward normals: counter-clockwise seen from outside.
            t.push([a, c, b]);
            t.push([b, c, d]);
        }
        (p, t)
    }

    #[test]
    fn a_cylinder_unrolls_without_stretch() {
        let (p, t) = half_cylinder(24);
        let uv = lscm(
            &ChartMesh {
                positions: &p,
                triangles: &t,
            },
            None,
            &mut 0,
        )
        .unwrap();
        for tri in &t {
            let a3 = tri.map(|i| p[i as usize]);
            let a2 = tri.map(|i| uv[i as usize]);
            assert!(signed_area(a2) > 0.0, "not mirrored");
            // Every edge keeps its length.
            for k in 0..3 {
                let l3 = a3[(k + 1) % 3].distance(a3[k]);
                let l2 = a2[(k + 1) % 3].distance(a2[k]);
                assert!((l2 / l3 - 1.0).abs() < 1e-6, "{l2} vs {l3}");
            }
        }
    }
}
