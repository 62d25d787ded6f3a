//! Small vector helpers and the per-triangle measures of a parameterization.

pub fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

pub fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

pub fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

pub fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

/// Area of a 3D triangle.
pub fn area3(p: [[f64; 3]; 3]) -> f64 {
    norm(cross(sub(p[1], p[0]), sub(p[2], p[0]))) / 2.0
}

/// Signed area of a 2D triangle: positive when counter-clockwise.
pub fn signed_area(p: [[f64; 2]; 3]) -> f64 {
    ((p[1][0] - p[0][0]) * (p[2][1] - p[0][1]) - (p[2][0] - p[0][0]) * (p[1][1] - p[0][1])) / 2.0
}

/// Sander et al.'s L2 stretch of one triangle's map (3D `q` → 2D `uv`): the root mean square
/// of the singular values of the Jacobian from texture space to the surface; 1 is isometric,
/// and under an area-preserving normalization it is ≥ 1. `None` for a degenerate or flipped
/// texture triangle.
pub fn l2_stretch(q: [[f64; 3]; 3], uv: [[f64; 2]; 3]) -> Option<f64> {
    let a = signed_area(uv);
    if a <= 0.0 {
        return None;
    }
    let [(s1, t1), (s2, t2), (s3, t3)] = uv.map(|p| (p[0], p[1]));
    let ss: [f64; 3] = std::array::from_fn(|k| {
        (q[0][k] * (t2 - t3) + q[1][k] * (t3 - t1) + q[2][k] * (t1 - t2)) / (2.0 * a)
    });
    let st: [f64; 3] = std::array::from_fn(|k| {
        (q[0][k] * (s3 - s2) + q[1][k] * (s1 - s3) + q[2][k] * (s2 - s1)) / (2.0 * a)
    });
    Some(((dot(ss, ss) + dot(st, st)) / 2.0).sqrt())
}

/// The three corner angles of a 3D triangle, radians.
pub fn angles3(p: [[f64; 3]; 3]) -> [f64; 3] {
    std::array::from_fn(|k| {
        let a = sub(p[(k + 1) % 3], p[k]);
        let b = sub(p[(k + 2) % 3], p[k]);
        let d = norm(a) * norm(b);
        if d <= 0.0 {
            0.0
        } else {
            (dot(a, b) / d).clamp(-1.0, 1.0).acos()
        }
    })
}

/// The three corner angles of a 2D triangle, radians.
pub fn angles2(p: [[f64; 2]; 3]) -> [f64; 3] {
    angles3(p.map(|q| [q[0], q[1], 0.0]))
}

/// Whether segments ab and cd cross (touching at shared endpoints does not count).
pub fn segments_cross(a: [f64; 2], b: [f64; 2], c: [f64; 2], d: [f64; 2]) -> bool {
    let orient = |p: [f64; 2], q: [f64; 2], r: [f64; 2]| {
        (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])
    };
    let d1 = orient(a, b, c);
    let d2 = orient(a, b, d);
    let d3 = orient(c, d, a);
    let d4 = orient(c, d, b);
    ((d1 > 0.0 && d2 < 0.0) || (d1 < 0.0 && d2 > 0.0))
        && ((d3 > 0.0 && d4 < 0.0) || (d3 < 0.0 && d4 > 0.0))
}

/// The convex hull of `points`, counter-clockwise (Andrew's monotone chain).
pub fn convex_hull(points: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let mut p: Vec<[f64; 2]> = points.to_vec();
    p.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    p.dedup();
    if p.len() < 3 {
        return p;
    }
    let turn = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    let mut hull: Vec<[f64; 2]> = Vec::with_capacity(2 * p.len());
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &[f64; 2]>> = if pass == 0 {
            Box::new(p.iter())
        } else {
            Box::new(p.iter().rev())
        };
        for &q in iter {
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

    #[test]
    fn stretch_is_one_for_an_isometry_and_more_otherwise() {
        let q = [[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        let same = [[5.0, 5.0], [7.0, 5.0], [5.0, 6.0]];
        assert!((l2_stretch(q, same).unwrap() - 1.0).abs() < 1e-12);
        // Same area, squashed: stretch above one.
        let squashed = [[0.0, 0.0], [4.0, 0.0], [0.0, 0.5]];
        assert!(l2_stretch(q, squashed).unwrap() > 1.2);
        let mirrored = [[0.0, 0.0], [-2.0, 0.0], [0.0, 1.0]];
        assert_eq!(l2_stretch(q, mirrored), None);
    }

    #[test]
    fn hulls_and_crossings() {
        let h = convex_hull(&[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.5, 0.5]]);
        assert_eq!(h.len(), 4);
        assert!(segments_cross(
            [0.0, 0.0],
            [1.0, 1.0],
            [0.0, 1.0],
            [1.0, 0.0]
        ));
        assert!(!segments_cross(
            [0.0, 0.0],
            [1.0, 1.0],
            [1.0, 1.0],
            [2.0, 0.0]
        ));
    }
}
