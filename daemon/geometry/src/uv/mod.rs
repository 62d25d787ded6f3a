//! Texture coordinates from the B-rep: charts along the CAD's own edges, flattened, packed.
//!
//! 1. **Charts start as B-rep faces** ([`charts`]): each face's own triangulation, with seams
//!    where the kernel cut the surface (a cylinder's seam edge stays open), so a chart is a
//!    planar region, holes and all.
//! 2. **Flattening** ([`flatten`]): a least-squares conformal map per chart, warm-started from
//!    the surface's own (u, v); isometric on developable faces. A chart that comes out with a
//!    flipped triangle or a self-crossing boundary falls back to the surface's (u, v) (which
//!    the kernel triangulated, so it has neither), and is split in two if that fails too or its
//!    stretch is above the bound.
//! 3. **Merging**: neighbouring charts whose shared edge is smooth (normals within
//!    `smooth_angle_deg` along it) merge, longest shared edge first, while the merged chart
//!    flattens without flips or crossings and within `max_stretch`. The user's merges ("paint
//!    to merge") go first; faces the user split off stay alone.
//! 4. **Packing** ([`pack`]): one texel density for the part, padding in texels; a second,
//!    lightmap set on request.
//!
//! [`metrics`] measures the result the way the literature and xatlas do.

mod charts;
mod flatten;
mod geom;
pub mod metrics;
mod pack;
pub mod raster;

use crate::mesh::Mesh;
use crate::raw::RawPartMesh;
use crate::weld::WeldMap;
pub use metrics::UvMetrics;

/// How UVs are made.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UvOptions {
    /// Largest area-weighted L2 stretch a merged chart may have (1 is distortion-free).
    pub max_stretch: f64,
    /// Faces meet smoothly when their normals along the shared edge are within this angle.
    pub smooth_angle_deg: f64,
    /// Atlas width and height, texels.
    pub resolution: u32,
    /// Empty texels around every chart.
    pub padding: u32,
    /// Texels per model unit; when set, the atlas grows to the smallest power of two that
    /// holds the part at this density (and `resolution` is ignored).
    pub texels_per_unit: Option<f64>,
    /// Also pack a lightmap set (TEXCOORD_1): atlas size and padding.
    pub lightmap: Option<(u32, u32)>,
}

impl Default for UvOptions {
    fn default() -> UvOptions {
        UvOptions {
            max_stretch: 1.10,
            smooth_angle_deg: 5.0,
            resolution: 1024,
            padding: 4,
            texels_per_unit: None,
            lightmap: None,
        }
    }
}

/// The padding of a lightmap set packed for a `resolution`² atlas: lightmaps are filtered
/// bilinearly at low resolution, so they bleed further than colour textures.
pub fn lightmap_padding(resolution: u32) -> u32 {
    (resolution / 128).max(2)
}

/// An option out of range, naming the field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field} {problem}")]
pub struct UvOptionError {
    /// The option.
    pub field: &'static str,
    /// What is wrong with it.
    pub problem: String,
}

impl UvOptions {
    /// Checks ranges.
    pub fn validate(&self) -> Result<(), UvOptionError> {
        let bad = |field, problem: String| Err(UvOptionError { field, problem });
        if !(self.max_stretch >= 1.0 && self.max_stretch.is_finite()) {
            return bad(
                "max_stretch",
                format!("must be at least 1, got {}", self.max_stretch),
            );
        }
        if !(0.0..90.0).contains(&self.smooth_angle_deg) {
            return bad(
                "smooth_angle",
                format!("must be in [0, 90) degrees, got {}", self.smooth_angle_deg),
            );
        }
        if !(16..=16384).contains(&self.resolution) {
            return bad(
                "resolution",
                format!("must be 16 to 16384 texels, got {}", self.resolution),
            );
        }
        if self.padding > self.resolution / 8 {
            return bad(
                "padding",
                format!(
                    "{} texels is too much for a {} atlas",
                    self.padding, self.resolution
                ),
            );
        }
        if let Some(d) = self.texels_per_unit {
            if !(d > 0.0 && d.is_finite()) {
                return bad("texel_density", format!("must be positive, got {d}"));
            }
        }
        if let Some((r, p)) = self.lightmap {
            if !(16..=16384).contains(&r) || p > r / 8 {
                return bad(
                    "lightmap",
                    format!("resolution {r} / padding {p} out of range"),
                );
            }
        }
        Ok(())
    }
}

/// What the user changed by hand, in B-rep face indices (stable across re-tessellation).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct UvEdits {
    /// Face groups that form one chart each (where they flatten without folding).
    pub merges: Vec<Vec<u32>>,
    /// Faces that stay charts of their own: never merged automatically.
    pub isolated: Vec<u32>,
}

impl UvEdits {
    /// Merges the charts covering `faces` into one group (and takes them out of isolation).
    pub fn merge(&mut self, faces: &[u32]) {
        let mut group: Vec<u32> = faces.to_vec();
        self.merges.retain(|g| {
            if g.iter().any(|f| faces.contains(f)) {
                group.extend(g);
                false
            } else {
                true
            }
        });
        group.sort_unstable();
        group.dedup();
        self.isolated.retain(|f| !group.contains(f));
        self.merges.push(group);
    }

    /// Splits `faces` back into one chart each.
    pub fn split(&mut self, faces: &[u32]) {
        for g in &mut self.merges {
            g.retain(|f| !faces.contains(f));
        }
        self.merges.retain(|g| g.len() > 1);
        self.isolated.extend(faces);
        self.isolated.sort_unstable();
        self.isolated.dedup();
    }
}

/// A mesh with texture coordinates. Its charts and quality are derived from the mesh when asked
/// for ([`metrics::charts`], [`metrics::measure`]), not on every tessellation.
#[derive(Debug, Clone, PartialEq)]
pub struct Unwrapped {
    /// The mesh, vertices split along chart seams, `uvs` (and `lightmap_uvs`) set.
    pub mesh: Mesh,
    /// User merges that could not be honoured, and why.
    pub warnings: Vec<String>,
}

/// Makes UVs for `mesh`, welded from `raw` as `map` says.
pub fn unwrap(
    raw: &RawPartMesh,
    mesh: &Mesh,
    map: &WeldMap,
    options: &UvOptions,
    edits: &UvEdits,
) -> Unwrapped {
    let built = charts::build(raw, mesh, map, options, edits);
    let layouts: Vec<Vec<glam::DVec2>> = built.charts.iter().map(|c| c.uv.clone()).collect();
    let packing = pack::pack(
        &layouts,
        options.resolution,
        options.padding,
        options.texels_per_unit,
    )
    .or_else(|| pack::pack(&layouts, options.resolution, 0, None));
    let lightmap = options
        .lightmap
        .and_then(|(r, p)| pack::pack(&layouts, r, p, None));

    // Vertices: one per (welded vertex, chart node), so seams split and nothing else does.
    let mut out = mesh.clone();
    out.vertex_points.clear();
    out.normals.clear();
    let mut uvs = Vec::new();
    let mut uvs1 = Vec::new();
    let mut index = std::collections::HashMap::new();
    let mut triangle_charts = vec![0u32; mesh.triangles.len()];
    for (c, chart) in built.charts.iter().enumerate() {
        for (k, &t) in chart.triangles.iter().enumerate() {
            triangle_charts[t as usize] = c as u32;
            let corners = chart.corners[k];
            for (j, &node) in corners.iter().enumerate() {
                let old = mesh.triangles[t as usize][j];
                let v = *index.entry((old, c as u32, node)).or_insert_with(|| {
                    let v = out.vertex_points.len() as u32;
                    out.vertex_points.push(mesh.vertex_points[old as usize]);
                    out.normals.push(mesh.normals[old as usize]);
                    let p = chart.uv[node as usize];
                    let place = |pk: &Option<pack::Packing>| {
                        pk.as_ref().map_or([0.0, 0.0], |pk| {
                            pk.placements[c].apply(p).as_vec2().to_array()
                        })
                    };
                    uvs.push(place(&packing));
                    uvs1.push(place(&lightmap));
                    v
                });
                out.triangles[t as usize][j] = v;
            }
        }
    }
    out.uvs = Some(uvs);
    out.lightmap_uvs = lightmap.is_some().then_some(uvs1);
    out.triangle_charts = Some(triangle_charts);
    let resolution = packing
        .as_ref()
        .map_or(options.resolution, |p| p.resolution);
    out.uv_resolution = resolution;
    Unwrapped {
        mesh: out,
        warnings: built.warnings,
    }
}
