//! Per-triangle measures of a parameterization and the few 2D predicates the charts need, on
//! `glam`'s double-precision vectors.

use glam::{DVec2, DVec3};

/// Area of a 3D triangle.
pub fn area3(p: [DVec3; 3]) -> f64 {
    (p[1] - p[0]).cross(p[2] - p[0]).length() / 2.0
}

/// Signed area of a 2D triangle: positive when counter-clockwise.
pub fn signed_area(p: [DVec2; 3]) -> f64 {
    (p[1] - p[0]).perp_dot(p[2] - p[0]) / 2.0
}

/// Sander et al.'s L2 stretch of one triangle's map (3D `q` → 2D `uv`): the root mean square
/// of the singular values of the Jacobian from texture space to the surface; 1 is isometric,
/// and under an area-preserving normalization it is ≥ 1. `None` for a degenerate or flipped
/// texture triangle.
///
/// Sander, Snyder, Gortler, Hoppe: "Texture mapping progressive meshes", SIGGRAPH 2001.
pub fn l2_stretch(q: [DVec3; 3], uv: [DVec2; 3]) -> Option<f64> {
    let a = signed_area(uv);
    if a <= 0.0 {
        return None;
    }
    let [(s1, t1), (s2, t2), (s3, t3)] = uv.map(|p| (p.x, p.y));
    let ss = (q[0] * (t2 - t3) + q[1] * (t3 - t1) + q[2] * (t1 - t2)) / (2.0 * a);
    let st = (q[0] * (s3 - s2) + q[1] * (s1 - s3) + q[2] * (s2 - s1)) / (2.0 * a);
    Some(((ss.length_squared() + st.length_squared()) / 2.0).sqrt())
}

/// The three corner angles of a 3D triangle, radians (0 at a corner with a zero-length side).
pub fn angles3(p: [DVec3; 3]) -> [f64; 3] {
    std::array::from_fn(|k| {
        let a = p[(k + 1) % 3] - p[k];
        let b = p[(k + 2) % 3] - p[k];
        let d = a.length() * b.length();
        if d <= 0.0 {
            0.0
        } else {
            (a.dot(b) / d).clamp(-1.0, 1.0).acos()
        }
    })
}

/// The three corner angles of a 2D triangle, radians.
pub fn angles2(p: [DVec2; 3]) -> [f64; 3] {
    angles3(p.map(|q| q.extend(0.0)))
}

/// Whether segments ab and cd cross (touching at shared endpoints does not count).
pub fn segments_cross(a: DVec2, b: DVec2, c: DVec2, d: DVec2) -> bool {
    let orient = |p: DVec2, q: DVec2, r: DVec2| (q - p).perp_dot(r - p);
    let d1 = orient(a, b, c);
    let d2 = orient(a, b, d);
    let d3 = orient(c, d, a);
    let d4 = orient(c, d, b);
    ((d1 > 0.0 && d2 < 0.0) || (d1 < 0.0 && d2 > 0.0))
        && ((d3 > 0.0 && d4 < 0.0) || (d3 < 0.0 && d4 > 0.0))
}

/// The convex hull of `points`, counter-clockwise (Andrew's monotone chain). O(n log n).
pub fn convex_hull(points: &[DVec2]) -> Vec<DVec2> {
    let mut p: Vec<DVec2> = points.to_vec();
    p.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    p.dedup();
    if p.len() < 3 {
        return p;
    }
    let turn = |o: DVec2, a: DVec2, b: DVec2| (a - o).perp_dot(b - o);
    let mut hull: Vec<DVec2> = Vec::with_capacity(2 * p.len());
    for pass in 0..2 {
        let start = hull.len();
        let ordered: Box<dyn Iterator<Item = &DVec2>> = if pass == 0 {
            Box::new(p.iter())
        } else {
            Box::new(p.iter().rev())
        };
        for &q in ordered {
            while hull.len() >= start + 2
                && turn(hull[hull.len() - 2], hull[hull.len() - 1], q) <= 0.0
            {
                hull.pop();
            }
            hull.push(q);
        }
        hull.pop();
    }
    hull
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v2(x: f64, y: f64) -> DVec2 {
        DVec2::new(x, y)
    }

    #[test]
    fn stretch_is_one_for_an_isometry_and_more_otherwise() {
        let q = [
            DVec3::ZERO,
            DVec3::new(2.0, 0.0, 0.0),
            DVec3::new(0.0, 1.0, 0.0),
        ];
        let same = [v2(5.0, 5.0), v2(7.0, 5.0), v2(5.0, 6.0)];
        assert!((l2_stretch(q, same).unwrap() - 1.0).abs() < 1e-12);
        // Same area, squashed: stretch above one.
        let squashed = [v2(0.0, 0.0), v2(4.0, 0.0), v2(0.0, 0.5)];
        assert!(l2_stretch(q, squashed).unwrap() > 1.2);
        let mirrored = [v2(0.0, 0.0), v2(-2.0, 0.0), v2(0.0, 1.0)];
        assert_eq!(l2_stretch(q, mirrored), None);
    }

    #[test]
    fn hulls_and_crossings() {
        let h = convex_hull(&[
            v2(0.0, 0.0),
            v2(1.0, 0.0),
            v2(1.0, 1.0),
            v2(0.0, 1.0),
            v2(0.5, 0.5),
        ]);
        assert_eq!(h.len(), 4);
        assert!(segments_cross(
            v2(0.0, 0.0),
            v2(1.0, 1.0),
            v2(0.0, 1.0),
            v2(1.0, 0.0)
        ));
        assert!(!segments_cross(
            v2(0.0, 0.0),
            v2(1.0, 1.0),
            v2(1.0, 1.0),
            v2(2.0, 0.0)
        ));
    }
}
