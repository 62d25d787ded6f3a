//! The charts of a combined mesh laid out together in one atlas, at one texel density.
//!
//! Merging parts into one mesh ([`crate::combine`]) puts several atlases, each filling the
//! unit square, on top of each other. Repacking takes every chart as it is (its shape, not its
//! position), brings it back to model units — the ratio of its surface area to its UV area,
//! which the unwrap made the same for every chart of a part up to its stretch — and packs all
//! of them with the part packer ([`super::pack`]), so every chart of the merged mesh gets the
//! same texels per model unit, as the parts' own atlases had. The map from old to new UVs is
//! affine per chart, so the same [`Repacking`] moves another tessellation of the same charts
//! (a level of detail, whose UVs came from this one) to the same place.

use super::geom::{area3, signed_area};
use super::pack::{self, ChartShape, Placement};
use crate::mesh::Mesh;
use glam::DVec2;
use std::collections::HashMap;

/// Where each chart of a mesh went.
#[derive(Debug, Clone, PartialEq)]
pub struct Repacking {
    /// Per chart id: model units per old UV unit, and where the chart now goes.
    maps: Vec<Option<(f64, Placement)>>,
    /// Atlas width and height, texels.
    pub resolution: u32,
    /// Texels per model unit, the same for every chart.
    pub texels_per_unit: f64,
}

/// Packs the charts of `mesh` (`triangle_charts`), laid out as `uvs` says, into one
/// `resolution`² atlas with `padding` texels around each. `None` when the mesh has no charts
/// or nothing fits.
pub fn repack(mesh: &Mesh, uvs: &[[f32; 2]], resolution: u32, padding: u32) -> Option<Repacking> {
    let charts = mesh.triangle_charts.as_deref()?;
    let count = charts.iter().max().map_or(0, |m| *m as usize + 1);
    let mut triangles_of: Vec<Vec<usize>> = vec![Vec::new(); count];
    for (t, &c) in charts.iter().enumerate() {
        triangles_of[c as usize].push(t);
    }
    // Each chart with its own vertex numbering, in model units.
    let mut layouts: Vec<ChartLayout> = Vec::new();
    for (c, triangles) in triangles_of.iter().enumerate() {
        if triangles.is_empty() {
            continue;
        }
        let mut local: HashMap<u32, u32> = HashMap::new();
        let mut points: Vec<DVec2> = Vec::new();
        let (mut surface, mut flat) = (0.0, 0.0);
        let corners: Vec<[u32; 3]> = triangles
            .iter()
            .map(|&t| {
                surface += area3(mesh.corner_positions(t));
                let uv = mesh.triangles[t].map(|v| DVec2::from(uvs[v as usize].map(f64::from)));
                flat += signed_area(uv).abs();
                mesh.triangles[t].map(|v| {
                    *local.entry(v).or_insert_with(|| {
                        points.push(DVec2::from(uvs[v as usize].map(f64::from)));
                        points.len() as u32 - 1
                    })
                })
            })
            .collect();
        let to_layout = if flat > 0.0 && surface > 0.0 {
            (surface / flat).sqrt()
        } else {
            1.0
        };
        for p in &mut points {
            *p *= to_layout;
        }
        layouts.push(ChartLayout {
            chart: c,
            to_layout,
            points,
            corners,
        });
    }
    if layouts.is_empty() {
        return None;
    }
    let shapes: Vec<ChartShape> = layouts
        .iter()
        .map(|l| ChartShape {
            points: &l.points,
            triangles: &l.corners,
        })
        .collect();
    let packing = pack::pack(&shapes, resolution, padding, None)
        .or_else(|| pack::pack(&shapes, resolution, 0, None))?;
    let mut maps = vec![None; count];
    for (l, placement) in layouts.iter().zip(&packing.placements) {
        maps[l.chart] = Some((l.to_layout, *placement));
    }
    Some(Repacking {
        maps,
        resolution: packing.resolution,
        texels_per_unit: packing.texels_per_unit,
    })
}

/// One chart of the mesh as the packer takes it.
struct ChartLayout {
    chart: usize,
    /// Model units per old UV unit.
    to_layout: f64,
    /// The chart's vertices, model units.
    points: Vec<DVec2>,
    /// Its triangles over `points`.
    corners: Vec<[u32; 3]>,
}

impl Repacking {
    /// `uvs` of `mesh` (whose `triangle_charts` number the same charts) moved to the new
    /// atlas; vertices of no chart keep theirs.
    pub fn apply(&self, mesh: &Mesh, uvs: &[[f32; 2]]) -> Vec<[f32; 2]> {
        let mut out = uvs.to_vec();
        let mut moved = vec![false; uvs.len()];
        let Some(charts) = mesh.triangle_charts.as_deref() else {
            return out;
        };
        for (tri, &c) in mesh.triangles.iter().zip(charts) {
            let Some(Some((to_layout, placement))) = self.maps.get(c as usize) else {
                continue;
            };
            for &v in tri {
                let v = v as usize;
                if !moved[v] {
                    moved[v] = true;
                    let p = DVec2::from(uvs[v].map(f64::from)) * *to_layout;
                    out[v] = placement.apply(p).as_vec2().to_array();
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::combine::{combine, Piece};
    use crate::uv::raster::touched_texels;
    use glam::{DAffine3, DVec3};

    /// A flat square of side `side` in z = 0 as one chart filling the unit square of UV.
    fn square(side: f32) -> Mesh {
        Mesh {
            points: vec![
                [0.0, 0.0, 0.0],
                [side, 0.0, 0.0],
                [side, side, 0.0],
                [0.0, side, 0.0],
            ],
            vertex_points: vec![0, 1, 2, 3],
            normals: vec![[0.0, 0.0, 1.0]; 4],
            uvs: Some(vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]),
            triangle_charts: Some(vec![0, 0]),
            uv_resolution: 256,
            triangles: vec![[0, 1, 2], [0, 2, 3]],
            triangle_faces: vec![0, 0],
            face_count: 1,
            ..Mesh::default()
        }
    }

    #[test]
    fn merged_atlases_stop_overlapping_and_share_one_density() {
        let (big, small) = (square(4.0), square(1.0));
        let offset = DAffine3::from_translation(DVec3::new(10.0, 0.0, 0.0));
        let merged = combine(&[
            Piece::new(&big, DAffine3::IDENTITY),
            Piece::new(&small, offset),
            Piece::new(&small, offset),
        ]);
        let uvs = merged.uvs.clone().unwrap();
        let packed = repack(&merged, &uvs, 256, 2).unwrap();
        let new = packed.apply(&merged, &uvs);
        // No texel is touched by two charts.
        let mut owner = vec![u32::MAX; 256 * 256];
        for (t, &c) in merged.triangle_charts.as_ref().unwrap().iter().enumerate() {
            let uv = merged.triangles[t].map(|v| new[v as usize]);
            assert!(uv.iter().flatten().all(|x| (0.0..=1.0).contains(x)));
            touched_texels(uv, 256, |x, y| {
                let o = &mut owner[(y * 256 + x) as usize];
                assert!(
                    *o == u32::MAX || *o == c,
                    "charts {} and {c} share a texel",
                    *o
                );
                *o = c;
            });
        }
        // Texels per model unit: the same on the big square and on the small ones.
        let density = |t: usize| {
            let uv = merged.triangles[t].map(|v| DVec2::from(new[v as usize].map(f64::from)));
            (signed_area(uv).abs() / area3(merged.corner_positions(t))).sqrt()
        };
        let (d_big, d_small) = (density(0), density(2));
        assert!((d_big / d_small - 1.0).abs() < 1e-3, "{d_big} vs {d_small}");
        assert!((packed.texels_per_unit / 256.0 - d_big).abs() / d_big < 1e-3);
    }
}
