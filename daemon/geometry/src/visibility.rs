//! Which occurrences of an assembly, and which of their B-rep faces, can be seen from outside
//! it: the measure behind hidden-geometry removal.
//!
//! Rays come from outside the assembly's bounding sphere, in parallel sheets, per view
//! direction (directions spread evenly over the sphere, a Fibonacci lattice): one square grid
//! covering the assembly's disc, and one small grid aimed at each occurrence's own bounding
//! disc, so a part far smaller than the assembly's grid spacing (a bolt on a long skid) is
//! still looked at from every direction at its own scale. The first triangle a ray meets is
//! seen, whichever occurrence the sheet was aimed at. A B-rep face too small for its
//! occurrence's rays to be sure of (under two ray spacings across) counts as seen. Openings
//! count as they should: a ray through a hole or a pipe's end meets what lies inside. Triangles
//! are hit from their front only, so an open sheet seen from behind hides nothing — which can
//! only keep more, never remove something visible. What no ray meets may still be visible
//! through a gap narrower than the grid's spacing or at a direction between the samples: the
//! spacing and the direction count are the caller's (the defaults find a gap of 1 % of the
//! assembly's size). [`RayScene::confirm_face`] looks once more at a face the sheets missed,
//! with rays aimed at points spread over it, so what is seen through a slit between two of the
//! sheets' rays is found where it is.
//!
//! The search structure is the `bvh` crate's; [`RayScene::look`] takes a slice of the
//! directions, so a caller may spread them over threads and [`Seen::merge`] the results.

use crate::combine::placement_from_rows;
use crate::mesh::Mesh;
use bvh::aabb::{Aabb, Bounded};
use bvh::bounding_hierarchy::BHShape;
use bvh::bvh::Bvh;
use bvh::ray::Ray;
use glam::DVec3;
use nalgebra::{Point3, Vector3};

/// How far each sheet's grid is turned in its own plane, radians (irrational in degrees).
const SHEET_TURN: f64 = 0.377;

/// One occurrence: a part's mesh (part frame) and where it is.
#[derive(Debug, Clone, Copy)]
pub struct Occurrence<'a> {
    /// The part's mesh, in its own frame.
    pub mesh: &'a Mesh,
    /// Part frame to world, row-major 3 × 4.
    pub transform: [f64; 12],
}

/// What the rays met.
#[derive(Debug, Clone, PartialEq)]
pub struct Seen {
    /// Per occurrence, whether any ray met it.
    pub occurrences: Vec<bool>,
    /// Per occurrence, per B-rep face of its part, whether any ray met it.
    pub faces: Vec<Vec<bool>>,
    /// Rays cast.
    pub rays: u64,
}

impl Seen {
    /// Adds what `other` (the same scene, other directions) saw.
    pub fn merge(&mut self, other: &Seen) {
        for (a, b) in self.occurrences.iter_mut().zip(&other.occurrences) {
            *a |= *b;
        }
        for (fa, fb) in self.faces.iter_mut().zip(&other.faces) {
            for (a, b) in fa.iter_mut().zip(fb) {
                *a |= *b;
            }
        }
        self.rays += other.rays;
    }
}

/// One triangle of the assembly, in world space.
struct Triangle {
    corners: [Point3<f64>; 3],
    occurrence: u32,
    face: u32,
    node: usize,
}

impl Bounded<f64, 3> for Triangle {
    fn aabb(&self) -> Aabb<f64, 3> {
        let [a, b, c] = self.corners;
        Aabb::with_bounds(a.inf(&b).inf(&c), a.sup(&b).sup(&c))
    }
}

impl BHShape<f64, 3> for Triangle {
    fn set_bh_node_index(&mut self, node: usize) {
        self.node = node;
    }

    fn bh_node_index(&self) -> usize {
        self.node
    }
}

/// The assembly's triangles in world space, ready for rays.
pub struct RayScene {
    triangles: Vec<Triangle>,
    tree: Bvh<f64, 3>,
    centre: DVec3,
    radius: f64,
    /// Per occurrence, its bounding sphere in the world.
    spheres: Vec<(DVec3, f64)>,
    /// Per occurrence, per B-rep face of its part, the face's bounding diameter in the world
    /// (0 for a face without triangles).
    face_sizes: Vec<Vec<f64>>,
    /// Per occurrence, its triangles' indices in `triangles` (what a look aimed at one of its
    /// faces walks instead of the whole assembly).
    by_occurrence: Vec<Vec<u32>>,
}

impl RayScene {
    /// The triangles of `occurrences`, placed, with their search structure.
    pub fn new(occurrences: &[Occurrence<'_>]) -> RayScene {
        let mut triangles = Vec::new();
        let (mut lo, mut hi) = (DVec3::INFINITY, DVec3::NEG_INFINITY);
        let mut spheres = Vec::with_capacity(occurrences.len());
        let mut face_sizes = Vec::with_capacity(occurrences.len());
        for (o, occ) in occurrences.iter().enumerate() {
            let placement = placement_from_rows(&occ.transform);
            let world: Vec<DVec3> = occ
                .mesh
                .points
                .iter()
                .map(|p| placement.transform_point3(DVec3::from(p.map(f64::from))))
                .collect();
            let (mut olo, mut ohi) = (DVec3::INFINITY, DVec3::NEG_INFINITY);
            for p in &world {
                olo = olo.min(*p);
                ohi = ohi.max(*p);
            }
            lo = lo.min(olo);
            hi = hi.max(ohi);
            spheres.push(if olo.x.is_finite() {
                ((olo + ohi) / 2.0, (ohi - olo).length() / 2.0)
            } else {
                (DVec3::ZERO, 0.0)
            });
            let faces = occ.mesh.face_count as usize;
            let mut bounds = vec![(DVec3::INFINITY, DVec3::NEG_INFINITY); faces];
            for (t, &f) in occ.mesh.triangles.iter().zip(&occ.mesh.triangle_faces) {
                if let Some(b) = bounds.get_mut(f as usize) {
                    for &v in t {
                        let p = world[occ.mesh.vertex_points[v as usize] as usize];
                        *b = (b.0.min(p), b.1.max(p));
                    }
                }
            }
            face_sizes.push(
                bounds
                    .iter()
                    .map(|(l, h)| {
                        if l.x.is_finite() {
                            (*h - *l).length()
                        } else {
                            0.0
                        }
                    })
                    .collect(),
            );
            // A mirroring placement turns the winding over; renderers (glTF says so) turn it
            // back, so the front is the front in the world too.
            let det = placement.matrix3.determinant();
            for (t, &face) in occ.mesh.triangles.iter().zip(&occ.mesh.triangle_faces) {
                let corner = |v: u32| {
                    let p = world[occ.mesh.vertex_points[v as usize] as usize];
                    Point3::new(p.x, p.y, p.z)
                };
                let t = if det < 0.0 { [t[0], t[2], t[1]] } else { *t };
                triangles.push(Triangle {
                    corners: [corner(t[0]), corner(t[1]), corner(t[2])],
                    occurrence: o as u32,
                    face,
                    node: 0,
                });
            }
        }
        let tree = Bvh::build(&mut triangles);
        let mut by_occurrence = vec![Vec::new(); occurrences.len()];
        for (i, t) in triangles.iter().enumerate() {
            by_occurrence[t.occurrence as usize].push(i as u32);
        }
        let (centre, radius) = if lo.x.is_finite() {
            (
                (lo + hi) / 2.0,
                ((hi - lo).length() / 2.0).max(f64::MIN_POSITIVE),
            )
        } else {
            (DVec3::ZERO, 1.0)
        };
        RayScene {
            triangles,
            tree,
            centre,
            radius,
            spheres,
            face_sizes,
            by_occurrence,
        }
    }

    /// `count` directions spread evenly over the sphere (a Fibonacci lattice).
    pub fn lattice(count: usize) -> Vec<DVec3> {
        let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
        (0..count)
            .map(|i| {
                let z = 1.0 - 2.0 * (i as f64 + 0.5) / count as f64;
                let r = (1.0 - z * z).max(0.0).sqrt();
                let a = golden * i as f64;
                DVec3::new(r * a.cos(), r * a.sin(), z)
            })
            .collect()
    }

    /// The 26 directions of a cube's faces, edges and corners, then `count` spread evenly over
    /// the sphere ([`RayScene::lattice`]). CAD is drawn along its axes: a blind hole or a
    /// slot is often seen only along one, in a cone narrower than the lattice's spacing.
    pub fn directions(count: usize) -> Vec<DVec3> {
        let mut out: Vec<DVec3> = Vec::with_capacity(26 + count);
        for x in -1..=1 {
            for y in -1..=1 {
                for z in -1..=1 {
                    if (x, y, z) != (0, 0, 0) {
                        out.push(DVec3::new(x as f64, y as f64, z as f64).normalize());
                    }
                }
            }
        }
        out.extend(RayScene::lattice(count));
        out
    }

    /// The grid spacing, in model units, of `rays_across` rays across the assembly.
    pub fn spacing(&self, rays_across: u32) -> f64 {
        2.0 * self.radius / rays_across.max(1) as f64
    }

    /// What rays from each of `directions` (the way the rays travel) meet first: a sheet of
    /// `rays_across` × `rays_across` over the assembly, and one of `rays_per_part` ×
    /// `rays_per_part` over each occurrence. Faces under two ray spacings across (the finer of
    /// the two sheets') count as seen: the rays cannot be sure of them.
    pub fn look(&self, directions: &[DVec3], rays_across: u32, rays_per_part: u32) -> Seen {
        let mut seen = Seen {
            occurrences: vec![false; self.spheres.len()],
            faces: self
                .face_sizes
                .iter()
                .map(|f| vec![false; f.len()])
                .collect(),
            rays: 0,
        };
        let global = self.spacing(rays_across);
        for (o, sizes) in self.face_sizes.iter().enumerate() {
            let own = 2.0 * self.spheres[o].1 / rays_per_part.max(1) as f64;
            let spacing = global.min(own);
            for (f, &size) in sizes.iter().enumerate() {
                if size < 2.0 * spacing {
                    seen.faces[o][f] = true;
                }
            }
        }
        for &d in directions {
            let d = d.normalize();
            self.sheet(d, self.centre, self.radius, rays_across, &mut seen);
            if rays_per_part > 0 {
                for &(centre, radius) in &self.spheres {
                    if radius > 0.0 {
                        self.sheet(d, centre, radius, rays_per_part, &mut seen);
                    }
                }
            }
        }
        seen
    }

    /// Whether B-rep face `face` of occurrence `occurrence` — one no sheet met — is met by a ray
    /// aimed at it: `samples` points spread over its triangles by area, each looked at along
    /// every one of `directions` from outside the assembly. The sheets' rays can pass either
    /// side of a slit narrower than their spacing; these go through the face's own points. The
    /// rays cast are counted into `rays`.
    pub fn confirm_face(
        &self,
        occurrence: u32,
        face: u32,
        directions: &[DVec3],
        samples: usize,
        rays: &mut u64,
    ) -> bool {
        let triangles: Vec<&Triangle> = self
            .by_occurrence
            .get(occurrence as usize)
            .into_iter()
            .flatten()
            .map(|&i| &self.triangles[i as usize])
            .filter(|t| t.face == face)
            .collect();
        let area = |t: &Triangle| {
            let [a, b, c] = t.corners;
            (b - a).cross(&(c - a)).norm() / 2.0
        };
        let total: f64 = triangles.iter().map(|t| area(t)).sum();
        if triangles.is_empty() || total <= 0.0 {
            return false;
        }
        // Points stratified by area over the triangles, placed in each by a low-discrepancy
        // (R2) sequence, strictly inside.
        let mut points = Vec::with_capacity(samples);
        let (mut t, mut below) = (0, area(triangles[0]));
        for k in 0..samples.max(1) {
            let at = (k as f64 + 0.5) / samples.max(1) as f64 * total;
            while at > below && t + 1 < triangles.len() {
                t += 1;
                below += area(triangles[t]);
            }
            let (mut a, mut b) = (
                (0.5 + k as f64 * 0.754_877_666_2).fract(),
                (0.5 + k as f64 * 0.569_840_290_9).fract(),
            );
            if a + b > 1.0 {
                (a, b) = (1.0 - a, 1.0 - b);
            }
            let [p0, p1, p2] = triangles[t].corners;
            let p = p0 + (p1 - p0) * a + (p2 - p0) * b;
            points.push(DVec3::new(p.x, p.y, p.z));
        }
        for &d in directions {
            let d = d.normalize();
            for &p in &points {
                *rays += 1;
                let back = (p - self.centre).length() + 2.0 * self.radius;
                if self.hits(p - d * back, d).contains(&(occurrence, face)) {
                    return true;
                }
            }
        }
        false
    }

    /// One sheet of `n` × `n` parallel rays along `d` over the disc of the sphere (`centre`,
    /// `radius`), from outside the whole assembly, into `seen`.
    fn sheet(&self, d: DVec3, centre: DVec3, radius: f64, n: u32, seen: &mut Seen) {
        let n = n.max(1);
        // The grid turned in its plane by an angle no CAD edge has: along an axis direction,
        // an axis-aligned grid puts rays exactly on the diagonals of axis-aligned quads, where
        // they can slip between the two triangles (which would only keep more, but keeps
        // what is hidden).
        let (u0, v0) = d.any_orthonormal_pair();
        let (sin, cos) = SHEET_TURN.sin_cos();
        let (u, v) = (u0 * cos + v0 * sin, v0 * cos - u0 * sin);
        // Far enough back that the ray starts outside the assembly's sphere.
        let back = (centre - self.centre).length() + 2.0 * self.radius;
        let start = centre - d * back;
        let step = 2.0 * radius / n as f64;
        for i in 0..n {
            for j in 0..n {
                let a = -radius + (i as f64 + 0.5) * step;
                let b = -radius + (j as f64 + 0.5) * step;
                if a * a + b * b > radius * radius {
                    continue;
                }
                seen.rays += 1;
                for (occurrence, face) in self.hits(start + u * a + v * b, d) {
                    seen.occurrences[occurrence as usize] = true;
                    if let Some(f) = seen.faces[occurrence as usize].get_mut(face as usize) {
                        *f = true;
                    }
                }
            }
        }
    }

    /// What a ray from `origin` along `direction` shows: the first triangle it meets from the
    /// front, and every triangle it meets from behind before that. A back face stops nothing
    /// (an open sheet seen from behind hides nothing) but is itself shown by a renderer that
    /// draws both sides, and a flipped face is one: both ways only more is kept.
    fn hits(&self, origin: DVec3, direction: DVec3) -> Vec<(u32, u32)> {
        let ray = Ray::new(
            Point3::new(origin.x, origin.y, origin.z),
            Vector3::new(direction.x, direction.y, direction.z),
        );
        // Leaves come nearest box first (a best-first walk: a box's entry distance is never
        // more than its children's), so once a box starts beyond the nearest hit so far,
        // nothing after it can be nearer.
        let mut best: Option<(f64, &Triangle)> = None;
        let mut behind: Vec<(f64, &Triangle)> = Vec::new();
        for t in self.tree.nearest_traverse_iterator(&ray, &self.triangles) {
            if let Some((d, _)) = best {
                let entry = ray
                    .intersection_slice_for_aabb(&t.aabb())
                    .map_or(f64::INFINITY, |(entry, _)| entry);
                if entry > d {
                    break;
                }
            }
            let [a, b, c] = &t.corners;
            let hit = ray.intersects_triangle(a, b, c);
            if hit.distance.is_finite() {
                if best.is_none_or(|(d, _)| hit.distance < d) {
                    best = Some((hit.distance, t));
                }
            } else {
                // The same triangle wound the other way: met from behind.
                let back = ray.intersects_triangle(a, c, b);
                if back.distance.is_finite() {
                    behind.push((back.distance, t));
                }
            }
        }
        let front = best.map_or(f64::INFINITY, |(d, _)| d);
        best.into_iter()
            .chain(behind.into_iter().filter(|(d, _)| *d < front))
            .map(|(_, t)| (t.occurrence, t.face))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A mesh from corner positions and counter-clockwise (from outside) triangles, one B-rep
    /// face per triangle pair.
    fn mesh(points: Vec<[f32; 3]>, triangles: Vec<[u32; 3]>) -> Mesh {
        let n = points.len() as u32;
        Mesh {
            vertex_points: (0..n).collect(),
            normals: vec![[0.0, 0.0, 1.0]; n as usize],
            triangle_faces: (0..triangles.len() as u32).map(|t| t / 2).collect(),
            face_count: triangles.len().div_ceil(2) as u32,
            points,
            triangles,
            ..Mesh::default()
        }
    }

    /// An axis-aligned box from `lo` to `hi`, outward, six faces.
    fn cuboid(lo: [f32; 3], hi: [f32; 3]) -> Mesh {
        let c = |i: usize| -> [f32; 3] {
            [
                if i & 1 == 0 { lo[0] } else { hi[0] },
                if i & 2 == 0 { lo[1] } else { hi[1] },
                if i & 4 == 0 { lo[2] } else { hi[2] },
            ]
        };
        let points = (0..8).map(c).collect();
        let quads = [
            [0, 2, 3, 1], // z = lo
            [4, 5, 7, 6], // z = hi
            [0, 1, 5, 4], // y = lo
            [2, 6, 7, 3], // y = hi
            [0, 4, 6, 2], // x = lo
            [1, 3, 7, 5], // x = hi
        ];
        let triangles = quads
            .iter()
            .flat_map(|q: &[u32; 4]| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]])
            .collect();
        mesh(points, triangles)
    }

    /// A closed hollow box: the outer walls facing out and, 0.1 inside, the inner walls
    /// facing in (towards the cavity). With `hole`, a square opening of that half-width
    /// through the +x wall, centred.
    fn shell(half: f32, hole: Option<f32>) -> Mesh {
        let outer = cuboid([-half; 3], [half; 3]);
        let inner = cuboid([-half + 0.1; 3], [half - 0.1; 3]);
        let mut points = outer.points.clone();
        let mut triangles = Vec::new();
        let skip_x_hi = |q: usize| hole.is_some() && q == 5;
        for (q, t) in outer.triangles.chunks(2).enumerate() {
            if !skip_x_hi(q) {
                triangles.extend_from_slice(t);
            }
        }
        for (q, t) in inner.triangles.chunks(2).enumerate() {
            if !skip_x_hi(q) {
                // Reversed: the cavity's walls face into it.
                triangles.extend(t.iter().map(|t| [t[0] + 8, t[2] + 8, t[1] + 8]));
            }
        }
        points.extend(inner.points);
        if let Some(h) = hole {
            // The +x wall as a frame around the hole, on the outside (facing +x) only: the
            // ring the rays meet; the hole itself is open.
            let x = half;
            let ring = [
                [-half, half, h, half],
                [-half, half, -half, -h],
                [-half, -h, -h, h],
                [h, half, -h, h],
            ];
            for [y0, y1, z0, z1] in ring {
                let base = points.len() as u32;
                points.extend([[x, y0, z0], [x, y1, z0], [x, y1, z1], [x, y0, z1]]);
                triangles.push([base, base + 1, base + 2]);
                triangles.push([base, base + 2, base + 3]);
            }
        }
        mesh(points, triangles)
    }

    const IDENTITY: [f64; 12] = [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0];

    fn seen(occurrences: &[Occurrence<'_>], directions: usize, rays: u32) -> Seen {
        let scene = RayScene::new(occurrences);
        scene.look(&RayScene::directions(directions), rays, 8)
    }

    #[test]
    fn a_part_inside_a_closed_box_is_not_seen() {
        let (box_, part) = (shell(1.0, None), cuboid([-0.3; 3], [0.3; 3]));
        let s = seen(
            &[
                Occurrence {
                    mesh: &box_,
                    transform: IDENTITY,
                },
                Occurrence {
                    mesh: &part,
                    transform: IDENTITY,
                },
            ],
            32,
            48,
        );
        assert_eq!(s.occurrences, vec![true, false]);
        // The box's outer faces are all seen; the cavity's walls are not.
        assert!(s.faces[0][..6].iter().all(|&f| f), "{:?}", s.faces[0]);
        assert!(s.faces[0][6..].iter().all(|&f| !f), "{:?}", s.faces[0]);
    }

    #[test]
    fn a_hole_in_the_box_shows_the_part_inside() {
        let (box_, part) = (shell(1.0, Some(0.4)), cuboid([-0.3; 3], [0.3; 3]));
        let s = seen(
            &[
                Occurrence {
                    mesh: &box_,
                    transform: IDENTITY,
                },
                Occurrence {
                    mesh: &part,
                    transform: IDENTITY,
                },
            ],
            32,
            48,
        );
        assert_eq!(s.occurrences, vec![true, true]);
        // Through the hole in +x only the part's +x face shows.
        assert!(s.faces[1][5], "{:?}", s.faces[1]);
        assert!(!s.faces[1][4], "{:?}", s.faces[1]);
    }

    #[test]
    fn a_part_seen_only_askew_through_a_small_hole_is_seen() {
        // A hole 0.1 wide (3 % of the assembly's size) in the +x wall, and a part high up
        // inside: no ray along x reaches it through the hole, only rays coming up at an angle.
        let box_ = shell(1.0, Some(0.05));
        let part = cuboid([-0.2, 0.5, -0.2], [0.2, 0.85, 0.2]);
        let occurrences = [
            Occurrence {
                mesh: &box_,
                transform: IDENTITY,
            },
            Occurrence {
                mesh: &part,
                transform: IDENTITY,
            },
        ];
        let scene = RayScene::new(&occurrences);
        let along_x = scene.look(&[DVec3::NEG_X], 96, 8);
        assert_eq!(along_x.occurrences, vec![true, false]);
        assert_eq!(seen(&occurrences, 96, 96).occurrences, vec![true, true]);
    }

    #[test]
    fn the_hits_are_the_nearest_front_and_the_backs_before_it() {
        // A soup of random triangles and random rays: the walk that stops early finds what
        // testing every triangle finds.
        let mut seed = 0x2545_f491_4f6c_dd1du64;
        let mut next = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut points = Vec::new();
        let mut triangles = Vec::new();
        for t in 0..400u32 {
            let c = [next() * 4.0 - 2.0, next() * 4.0 - 2.0, next() * 4.0 - 2.0];
            for _ in 0..3 {
                points.push(c.map(|x| (x + next() * 0.6 - 0.3) as f32));
            }
            triangles.push([3 * t, 3 * t + 1, 3 * t + 2]);
        }
        let soup = mesh(points, triangles);
        let occurrences = [Occurrence {
            mesh: &soup,
            transform: IDENTITY,
        }];
        let scene = RayScene::new(&occurrences);
        let mut hits = 0;
        for _ in 0..2000 {
            let origin = DVec3::new(next() - 0.5, next() - 0.5, next() - 0.5) * 8.0;
            let towards = (DVec3::new(next(), next(), next()) - 0.5) * 4.0;
            let d = (towards - origin).normalize();
            let ray = Ray::new(
                Point3::new(origin.x, origin.y, origin.z),
                Vector3::new(d.x, d.y, d.z),
            );
            let distance = |t: &Triangle, flip: bool| {
                let [a, b, c] = &t.corners;
                let hit = if flip {
                    ray.intersects_triangle(a, c, b)
                } else {
                    ray.intersects_triangle(a, b, c)
                };
                hit.distance
            };
            let front = scene
                .triangles
                .iter()
                .map(|t| (distance(t, false), t.face))
                .filter(|(d, _)| d.is_finite())
                .min_by(|a, b| a.0.total_cmp(&b.0));
            let limit = front.map_or(f64::INFINITY, |(d, _)| d);
            let mut brute: Vec<(u32, u32)> = front.iter().map(|&(_, f)| (0, f)).collect();
            brute.extend(
                scene
                    .triangles
                    .iter()
                    .filter(|t| distance(t, true) < limit)
                    .map(|t| (0, t.face)),
            );
            let mut got = scene.hits(origin, d);
            got.sort_unstable();
            brute.sort_unstable();
            assert_eq!(got, brute);
            hits += usize::from(front.is_some());
        }
        assert!(hits > 300, "only {hits} rays hit anything");
    }

    #[test]
    fn a_mirrored_part_is_seen_from_its_front() {
        let part = cuboid([-0.3; 3], [0.3; 3]);
        let mut mirror = IDENTITY;
        mirror[0] = -1.0;
        let occurrences = [Occurrence {
            mesh: &part,
            transform: mirror,
        }];
        // Rays going −x meet the face at world x = +0.3 first: the part's x = −0.3 face (4).
        let s = RayScene::new(&occurrences).look(&[DVec3::NEG_X], 32, 8);
        assert_eq!(
            s.faces[0],
            [false, false, false, false, true, false],
            "{:?}",
            s.faces[0]
        );
    }

    #[test]
    fn a_placement_moves_a_part_out_of_the_box() {
        let (box_, part) = (shell(1.0, None), cuboid([-0.3; 3], [0.3; 3]));
        let mut moved = IDENTITY;
        moved[3] = 3.0;
        let s = seen(
            &[
                Occurrence {
                    mesh: &box_,
                    transform: IDENTITY,
                },
                Occurrence {
                    mesh: &part,
                    transform: moved,
                },
            ],
            16,
            48,
        );
        assert_eq!(s.occurrences, vec![true, true]);
    }

    #[test]
    fn a_part_far_smaller_than_the_assembly_s_ray_spacing_is_still_seen() {
        // A box and, 50 units away, a 1 cm cube: the assembly's 16 rays across are 3 units
        // apart and pass it by; its own sheet does not.
        let (box_, bolt) = (cuboid([-0.5; 3], [0.5; 3]), cuboid([0.0; 3], [0.01; 3]));
        let mut far = IDENTITY;
        far[3] = 50.0;
        let occurrences = [
            Occurrence {
                mesh: &box_,
                transform: IDENTITY,
            },
            Occurrence {
                mesh: &bolt,
                transform: far,
            },
        ];
        let scene = RayScene::new(&occurrences);
        let directions = RayScene::directions(16);
        let global_only = scene.look(&directions, 16, 0);
        assert_eq!(
            global_only.occurrences,
            vec![true, false],
            "the test's premise"
        );
        let s = scene.look(&directions, 16, 8);
        assert_eq!(s.occurrences, vec![true, true]);
        assert!(s.faces[1].iter().all(|&f| f), "{:?}", s.faces[1]);
    }

    #[test]
    fn faces_too_small_for_the_rays_count_as_seen() {
        // Inside a closed box, a part with one face far smaller than any ray spacing: hidden
        // as a part, but that face is not claimed hidden (the rays could not have told).
        let box_ = shell(1.0, None);
        let mut part = cuboid([-0.3; 3], [0.3; 3]);
        let tiny = part.face_count;
        let p = part.points.len() as u32;
        part.points
            .extend([[0.0, 0.0, 0.31], [0.001, 0.0, 0.31], [0.0, 0.001, 0.31]]);
        part.vertex_points.extend([p, p + 1, p + 2]);
        part.normals.extend([[0.0, 0.0, 1.0]; 3]);
        part.triangles.push([p, p + 1, p + 2]);
        part.triangle_faces.push(tiny);
        part.face_count += 1;
        let s = seen(
            &[
                Occurrence {
                    mesh: &box_,
                    transform: IDENTITY,
                },
                Occurrence {
                    mesh: &part,
                    transform: IDENTITY,
                },
            ],
            16,
            48,
        );
        assert_eq!(s.occurrences, vec![true, false]);
        assert!(s.faces[1][tiny as usize]);
        assert!(
            s.faces[1][..tiny as usize].iter().all(|&f| !f),
            "{:?}",
            s.faces[1]
        );
    }

    #[test]
    fn a_face_seen_only_through_a_small_hole_is_confirmed_by_rays_aimed_at_it() {
        // A closed box with a hole a twentieth of its side in the +x wall, a cube inside: rays
        // aimed at the cube's faces find the one turned to the hole, and only faces seen.
        let boxed = shell(1.0, Some(0.05));
        let inner = cuboid([-0.3, -0.3, -0.3], [0.3, 0.3, 0.3]);
        let occurrences = [
            Occurrence {
                mesh: &boxed,
                transform: IDENTITY,
            },
            Occurrence {
                mesh: &inner,
                transform: IDENTITY,
            },
        ];
        let scene = RayScene::new(&occurrences);
        let directions = RayScene::directions(0);
        let mut rays = 0;
        let seen: Vec<bool> = (0..inner.face_count)
            .map(|f| scene.confirm_face(1, f, &directions, 256, &mut rays))
            .collect();
        assert_eq!(seen.iter().filter(|&&s| s).count(), 1, "{seen:?}");
        assert!(rays > 0);
        // Without the hole, nothing is.
        let closed = shell(1.0, None);
        let scene = RayScene::new(&[
            Occurrence {
                mesh: &closed,
                transform: IDENTITY,
            },
            occurrences[1],
        ]);
        assert!((0..inner.face_count).all(|f| !scene.confirm_face(
            1,
            f,
            &directions,
            64,
            &mut rays
        )));
    }

    #[test]
    fn halves_of_the_directions_merge_to_the_whole() {
        let (box_, part) = (shell(1.0, Some(0.4)), cuboid([-0.3; 3], [0.3; 3]));
        let occurrences = [
            Occurrence {
                mesh: &box_,
                transform: IDENTITY,
            },
            Occurrence {
                mesh: &part,
                transform: IDENTITY,
            },
        ];
        let scene = RayScene::new(&occurrences);
        let all = RayScene::directions(20);
        let whole = scene.look(&all, 32, 8);
        let mut halves = scene.look(&all[..10], 32, 8);
        halves.merge(&scene.look(&all[10..], 32, 8));
        assert_eq!(halves, whole);
    }

    #[test]
    fn directions_cover_the_sphere() {
        assert_eq!(RayScene::directions(100).len(), 126);
        assert!(RayScene::directions(0).contains(&DVec3::NEG_Z));
        let d = RayScene::lattice(100);
        assert!(d.iter().all(|v| (v.length() - 1.0).abs() < 1e-12));
        let mean: DVec3 = d.iter().copied().sum::<DVec3>() / 100.0;
        assert!(mean.length() < 0.02, "{mean}");
        // Every axis direction has a sample within 15°.
        for axis in [
            DVec3::X,
            DVec3::NEG_X,
            DVec3::Y,
            DVec3::NEG_Y,
            DVec3::Z,
            DVec3::NEG_Z,
        ] {
            assert!(d.iter().any(|v| v.dot(axis) > 15f64.to_radians().cos()));
        }
    }
}
