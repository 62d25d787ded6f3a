//! Charts cut where their length, not the part's area, sets the texel density.
//!
//! One density for the whole part means the longest chart must fit across the atlas: a
//! cylinder's side unrolled into a strip as long as the atlas is wide leaves most of the atlas
//! empty, however well the rest packs (trj6's glands and pulleys used a quarter of theirs). Such
//! a strip is cut across its length into pieces that pack side by side. A cut costs seams, so
//! it is made only where the packing then reaches a higher density, and only on elongated
//! charts (strips and arcs), whose cuts are short.

use super::charts::Chart;
use super::geom::{area3, l2_stretch, signed_area};
use super::pack::{self, Packing};
use super::{shapes, PackingPlan};
use crate::mesh::Mesh;
use glam::{DVec2, DVec3};
use petgraph::unionfind::UnionFind;

/// Only charts this elongated are cut: their length (the long side of their tightest
/// rectangle) squared is at least this many times their area. Strips, arcs and thin rings are
/// (a strip of aspect 3 just so); across them a cut is short, across a disc it is not.
const MIN_ASPECT: f64 = 3.0;
/// Cuts are tried only while the longest chart spans at least this fraction of the atlas side.
const SPANS: f64 = 0.5;
/// Charts at least this fraction as long as the longest one bind the density: each round
/// halves them.
const BINDING: f64 = 0.8;
/// Cuts are kept when the packing's density grows by more than this fraction per chart they
/// add (utilization grows with its square).
const PER_CHART: f64 = 0.02;
/// Rounds of cutting and packing.
const ROUNDS: usize = 8;
/// Cuts may at most double the part's charts, and add this many: seams cost too, and past a
/// point a denser atlas is confetti.
const MIN_BUDGET: usize = 4;
/// Bisection steps of the search above the last density probed (a packing that fails costs
/// the most, and half the steps fail).
const SEARCH_STEPS: usize = 4;
/// Rounds in a row without a denser packing after which cutting stops.
const PATIENCE: usize = 2;
/// A piece below this fraction of its chart's area (a sliver left where the cut ran along a
/// jagged row of triangles) means the chart is left whole.
const MIN_PIECE_AREA: f64 = 0.02;

/// Charts as packed, after cutting.
pub(super) struct Cutting {
    pub charts: Vec<Chart>,
    /// `None` when nothing fits.
    pub packing: Option<Packing>,
    /// Charts the cuts added.
    pub added: usize,
    /// Rounds of cutting kept: [`replay`] makes them again.
    pub rounds: u32,
}

/// Packs `charts` (fitted to a `resolution`² atlas), cutting elongated charts while that packs
/// denser; charts for which `keep_whole` holds are never cut.
pub(super) fn pack_cutting(
    mut charts: Vec<Chart>,
    mesh: &Mesh,
    resolution: u32,
    padding: u32,
    keep_whole: &dyn Fn(&Chart) -> bool,
) -> Cutting {
    let Some(mut best) = pack::pack(&shapes(&charts), resolution, padding, None) else {
        return Cutting {
            charts,
            packing: None,
            added: 0,
            rounds: 0,
        };
    };
    let first = charts.len();
    let usable = f64::from(resolution.saturating_sub(2 * padding));
    let budget = 2 * first + MIN_BUDGET;
    let mut current = charts.clone();
    let (mut rounds, mut kept_rounds) = (0, 0);
    let mut fruitless = 0;
    for _ in 0..ROUNDS {
        let sides = long_sides(&current);
        if longest(&sides) * best.texels_per_unit < SPANS * usable {
            // The area binds the density, not a length: cuts would only add seams.
            break;
        }
        let Some(next) = halve_binding(&current, &sides, mesh, keep_whole) else {
            break;
        };
        if next.len() > budget {
            break;
        }
        // One probe, at the density the added charts must buy (a packing that fails costs the
        // most, so there is no search above it). The pieces are kept even when they do not
        // pack there yet: halving the longest charts can leave others binding, which the next
        // round halves.
        let needed = 1.0 + PER_CHART * (next.len() - charts.len()) as f64;
        let packed = pack::pack_shapes_at(
            &shapes(&next),
            resolution,
            padding,
            needed * best.texels_per_unit,
            0,
        );
        current = next;
        rounds += 1;
        match packed {
            Some(p) => {
                best = p;
                charts = current.clone();
                kept_rounds = rounds;
                fruitless = 0;
            }
            None => {
                fruitless += 1;
                if fruitless == PATIENCE {
                    break;
                }
            }
        }
    }
    if charts.len() > first {
        // The density found is the one probed: search above it, for the charts kept.
        if let Some(p) = pack::pack_shapes_at(
            &shapes(&charts),
            resolution,
            padding,
            best.texels_per_unit,
            SEARCH_STEPS,
        ) {
            best = p;
        }
    }
    let added = charts.len() - first;
    Cutting {
        charts,
        packing: Some(best),
        added,
        rounds: kept_rounds,
    }
}

/// What [`pack_cutting`] did for an earlier tessellation of the same faces, done again
/// without its probes: the same rounds of cuts, then the charts packed near the density found
/// then (a denser or coarser mesh of the same faces lays out alike).
pub(super) fn replay(
    charts: Vec<Chart>,
    mesh: &Mesh,
    resolution: u32,
    padding: u32,
    keep_whole: &dyn Fn(&Chart) -> bool,
    plan: PackingPlan,
) -> Cutting {
    let first = charts.len();
    let budget = 2 * first + MIN_BUDGET;
    let mut current = charts;
    let mut rounds = 0;
    while rounds < plan.cut_rounds {
        match halve_binding(&current, &long_sides(&current), mesh, keep_whole) {
            Some(next) if next.len() <= budget => current = next,
            _ => break,
        }
        rounds += 1;
    }
    let layouts = shapes(&current);
    let packing = pack::pack_near(&layouts, resolution, padding, plan.texels_per_unit)
        .or_else(|| pack::pack(&layouts, resolution, padding, None));
    let added = current.len() - first;
    Cutting {
        charts: current,
        packing,
        added,
        rounds,
    }
}

/// Per chart, the direction of its tightest rectangle's long side and the rectangle's long
/// and short sides ([`pack::long_axis`]: a convex hull each, so computed once per round).
fn long_sides(charts: &[Chart]) -> Vec<(DVec2, f64, f64)> {
    charts.iter().map(|c| pack::long_axis(&c.uv)).collect()
}

/// The longest of the long sides.
fn longest(sides: &[(DVec2, f64, f64)]) -> f64 {
    sides.iter().map(|s| s.1).fold(0.0, f64::max)
}

/// One round of cuts: the elongated charts about as long as the longest one (they bind the
/// density) halved across their length; `sides` are the charts' [`long_sides`]. `None` when
/// none could be.
fn halve_binding(
    current: &[Chart],
    sides: &[(DVec2, f64, f64)],
    mesh: &Mesh,
    keep_whole: &dyn Fn(&Chart) -> bool,
) -> Option<Vec<Chart>> {
    let longest = longest(sides);
    let mut cut_any = false;
    let mut next = Vec::with_capacity(current.len() + 4);
    for (chart, &(axis, long, short)) in current.iter().zip(sides) {
        let binding = long >= BINDING * longest;
        let elongated = short > 0.0 && layout_area(chart) * MIN_ASPECT <= long * long;
        if !binding || !elongated || keep_whole(chart) {
            next.push(chart.clone());
            continue;
        }
        match cut(chart, mesh, axis, 2) {
            Some(pieces) => {
                cut_any = true;
                next.extend(pieces);
            }
            None => next.push(chart.clone()),
        }
    }
    cut_any.then_some(next)
}

/// `chart` cut across `axis` into `count` slabs of equal length, each triangle in the slab of
/// its centroid, and each slab's connected pieces made charts; `None` when a piece would be a
/// sliver.
fn cut(chart: &Chart, mesh: &Mesh, axis: DVec2, count: usize) -> Option<Vec<Chart>> {
    let along: Vec<f64> = chart.uv.iter().map(|p| p.dot(axis)).collect();
    let lo = along.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = along.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let slab_length = (hi - lo) / count as f64;
    if slab_length.is_nan() || slab_length <= 0.0 {
        return None;
    }
    let slab = |c: &[u32; 3]| {
        let centre = c.iter().map(|&n| along[n as usize]).sum::<f64>() / 3.0;
        (((centre - lo) / slab_length) as usize).min(count - 1)
    };
    // Nodes of triangles in one slab that share a corner are one piece.
    let mut united = UnionFind::<usize>::new(chart.uv.len() * count);
    for c in &chart.corners {
        let s = slab(c) * chart.uv.len();
        united.union(s + c[0] as usize, s + c[1] as usize);
        united.union(s + c[0] as usize, s + c[2] as usize);
    }
    let mut piece_of_root = rustc_hash::FxHashMap::<usize, usize>::default();
    let mut pieces: Vec<Vec<usize>> = Vec::new();
    for (k, c) in chart.corners.iter().enumerate() {
        let root = united.find(slab(c) * chart.uv.len() + c[0] as usize);
        let piece = *piece_of_root.entry(root).or_insert_with(|| {
            pieces.push(Vec::new());
            pieces.len() - 1
        });
        pieces[piece].push(k);
    }
    if pieces.len() < 2 {
        return None;
    }
    let area = |k: usize| signed_area(chart.corners[k].map(|n| chart.uv[n as usize])).abs();
    let total = layout_area(chart);
    if pieces
        .iter()
        .any(|p| p.iter().map(|&k| area(k)).sum::<f64>() < MIN_PIECE_AREA * total)
    {
        return None;
    }
    Some(pieces.iter().map(|p| piece(chart, mesh, p)).collect())
}

/// The chart made of `chart`'s triangles `picked` (indices into its triangle list).
fn piece(chart: &Chart, mesh: &Mesh, picked: &[usize]) -> Chart {
    let mut node = vec![u32::MAX; chart.uv.len()];
    let mut uv = Vec::new();
    let mut corners = Vec::with_capacity(picked.len());
    let mut triangles = Vec::with_capacity(picked.len());
    for &k in picked {
        corners.push(chart.corners[k].map(|n| {
            if node[n as usize] == u32::MAX {
                node[n as usize] = uv.len() as u32;
                uv.push(chart.uv[n as usize]);
            }
            node[n as usize]
        }));
        triangles.push(chart.triangles[k]);
    }
    let mut faces: Vec<u32> = triangles
        .iter()
        .map(|&t| mesh.triangle_faces[t as usize])
        .collect();
    faces.sort_unstable();
    faces.dedup();
    let positions: Vec<[DVec3; 3]> = triangles
        .iter()
        .map(|&t| {
            mesh.triangles[t as usize].map(|v| {
                DVec3::from(mesh.points[mesh.vertex_points[v as usize] as usize].map(f64::from))
            })
        })
        .collect();
    let stretch = stretch(&positions, &uv, &corners).unwrap_or(chart.stretch);
    Chart {
        faces,
        triangles,
        stretch,
        corners,
        uv,
    }
}

/// The area of a chart's layout.
fn layout_area(chart: &Chart) -> f64 {
    chart
        .corners
        .iter()
        .map(|c| signed_area(c.map(|n| chart.uv[n as usize])).abs())
        .sum()
}

/// Area-weighted L2 stretch of a layout, the layout scaled to the surface's area.
fn stretch(positions: &[[DVec3; 3]], uv: &[DVec2], corners: &[[u32; 3]]) -> Option<f64> {
    let flat = |c: &[u32; 3]| c.map(|n| uv[n as usize]);
    let a3: f64 = positions.iter().map(|&q| area3(q)).sum();
    let a2: f64 = corners.iter().map(|c| signed_area(flat(c)).max(0.0)).sum();
    if !(a2 > 0.0 && a3 > 0.0) {
        return None;
    }
    let k = (a3 / a2).sqrt();
    let mut sum = 0.0;
    for (q, c) in positions.iter().zip(corners) {
        if let Some(s) = l2_stretch(*q, flat(c).map(|p| p * k)) {
            sum += s * s * area3(*q);
        }
    }
    Some((sum / a3).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A planar part: a `length × 1` strip of unit quads (face 0) and `squares` unit-by-`side`
    /// squares beside it (faces 1…), each laid out as it lies, one chart per face.
    fn strip_and_squares(length: u32, side: f64, squares: u32) -> (Mesh, Vec<Chart>) {
        let mut mesh = Mesh::default();
        let mut charts = Vec::new();
        let mut grid = |face: u32, origin: [f64; 2], nx: u32, size: [f64; 2]| {
            let base = mesh.points.len() as u32;
            let mut uv = Vec::new();
            for j in 0..2 {
                for i in 0..=nx {
                    let p = [
                        origin[0] + size[0] * i as f64 / nx as f64,
                        origin[1] + size[1] * j as f64,
                    ];
                    mesh.points.push([p[0] as f32, p[1] as f32, 0.0]);
                    mesh.vertex_points.push(mesh.vertex_points.len() as u32);
                    uv.push(DVec2::from(p));
                }
            }
            let mut chart = Chart {
                faces: vec![face],
                triangles: Vec::new(),
                stretch: 1.0,
                corners: Vec::new(),
                uv,
            };
            for i in 0..nx {
                let (a, b, c, d) = (i, i + 1, nx + 2 + i, nx + 1 + i);
                for t in [[a, b, c], [a, c, d]] {
                    chart.triangles.push(mesh.triangles.len() as u32);
                    mesh.triangles.push(t.map(|n| base + n));
                    mesh.triangle_faces.push(face);
                    chart.corners.push(t);
                }
            }
            charts.push(chart);
        };
        grid(0, [0.0, 0.0], length, [length as f64, 1.0]);
        for k in 0..squares {
            grid(1 + k, [0.0, 2.0 + 2.0 * side * k as f64], 1, [side, side]);
        }
        (mesh, charts)
    }

    #[test]
    fn a_strip_as_long_as_the_atlas_is_cut_and_the_part_packs_denser() {
        let (mesh, charts) = strip_and_squares(64, 4.0, 6);
        let whole = pack_all_whole(&charts, 256, 2);
        let Cutting {
            charts: cut_charts,
            packing,
            added,
            ..
        } = pack_cutting(charts.clone(), &mesh, 256, 2, &|_| false);
        let packing = packing.unwrap();
        assert!(added > 0);
        assert!(
            packing.texels_per_unit > 1.3 * whole,
            "{} vs {whole}",
            packing.texels_per_unit
        );
        // Every triangle is in exactly one chart, laid out where it was.
        let mut seen = vec![0; mesh.triangles.len()];
        for c in &cut_charts {
            for (k, &t) in c.triangles.iter().enumerate() {
                seen[t as usize] += 1;
                let original = charts.iter().find(|o| o.triangles.contains(&t)).unwrap();
                let at = original.triangles.iter().position(|&x| x == t).unwrap();
                let before = original.corners[at].map(|n| original.uv[n as usize]);
                let after = c.corners[k].map(|n| c.uv[n as usize]);
                assert_eq!(before, after);
            }
            assert!((c.stretch - 1.0).abs() < 1e-9);
        }
        assert!(seen.iter().all(|&n| n == 1));
        // Only the strip was cut: the squares are as they were.
        assert_eq!(
            cut_charts.iter().filter(|c| c.faces == [0]).count(),
            1 + added
        );
    }

    #[test]
    fn a_replay_makes_the_same_cuts_and_packs_as_densely() {
        let (mesh, charts) = strip_and_squares(64, 4.0, 6);
        let fresh = pack_cutting(charts.clone(), &mesh, 256, 2, &|_| false);
        let density = fresh.packing.as_ref().unwrap().texels_per_unit;
        assert!(fresh.rounds > 0);
        let plan = PackingPlan {
            cut_rounds: fresh.rounds,
            texels_per_unit: density,
        };
        let again = replay(charts, &mesh, 256, 2, &|_| false, plan);
        assert_eq!(again.charts, fresh.charts);
        assert_eq!(again.rounds, fresh.rounds);
        assert!(again.packing.unwrap().texels_per_unit >= density);
    }

    #[test]
    fn a_chart_kept_whole_is_not_cut() {
        let (mesh, charts) = strip_and_squares(64, 4.0, 6);
        let Cutting {
            charts: cut_charts,
            added,
            ..
        } = pack_cutting(charts.clone(), &mesh, 256, 2, &|c| c.faces == [0]);
        assert_eq!(added, 0);
        assert_eq!(cut_charts, charts);
    }

    #[test]
    fn squares_alone_are_not_cut() {
        let (mesh, mut charts) = strip_and_squares(1, 4.0, 8);
        charts.remove(0);
        let added = pack_cutting(charts, &mesh, 256, 2, &|_| false).added;
        assert_eq!(added, 0);
    }

    fn pack_all_whole(charts: &[Chart], resolution: u32, padding: u32) -> f64 {
        pack::pack(&shapes(charts), resolution, padding, None)
            .unwrap()
            .texels_per_unit
    }
}
