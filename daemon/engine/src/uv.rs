//! A part's UV settings as the scene keeps them: on or off, the options the geometry's
//! unwrapper takes, and the user's chart edits. The unwrapping itself is
//! [`cadmesh_geometry::uv`]; this module only says what is asked of it and how that choice is
//! named in mesh cache keys.

use cadmesh_geometry::uv::{UvEdits, UvOptions};

/// A part's UV settings, kept with the part like its tessellation parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct UvSettings {
    /// Make UVs at all.
    pub enabled: bool,
    /// How.
    pub options: UvOptions,
    /// The user's merges and splits.
    pub edits: UvEdits,
}

impl Default for UvSettings {
    fn default() -> UvSettings {
        UvSettings {
            enabled: true,
            options: UvOptions::default(),
            edits: UvEdits::default(),
        }
    }
}

impl UvSettings {
    /// Bytes that identify these settings in mesh cache keys: every field that changes the
    /// unwrapped mesh, in a fixed order.
    pub fn cache_key(&self) -> Vec<u8> {
        if !self.enabled {
            return vec![b'n'];
        }
        let mut k = vec![b'u'];
        let o = &self.options;
        k.extend(o.max_stretch.to_le_bytes());
        k.extend(o.smooth_angle_deg.to_le_bytes());
        k.extend(o.resolution.to_le_bytes());
        k.extend(o.padding.to_le_bytes());
        k.extend(o.texels_per_unit.unwrap_or(0.0).to_le_bytes());
        let (r, p) = o.lightmap.unwrap_or((0, 0));
        k.extend(r.to_le_bytes());
        k.extend(p.to_le_bytes());
        for g in &self.edits.merges {
            k.extend((g.len() as u32).to_le_bytes());
            for f in g {
                k.extend(f.to_le_bytes());
            }
        }
        k.extend(u32::MAX.to_le_bytes());
        for f in &self.edits.isolated {
            k.extend(f.to_le_bytes());
        }
        k
    }
}

/// A change to parts' UV settings as a request states it (CLI flags, `TessellateRequest.uv`,
/// `EditChartsRequest.options`): each `None` keeps what the part has.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct UvChange {
    /// Turn UVs on or off.
    pub enabled: Option<bool>,
    /// See [`UvOptions::max_stretch`].
    pub max_stretch: Option<f64>,
    /// See [`UvOptions::resolution`].
    pub resolution: Option<u32>,
    /// See [`UvOptions::padding`].
    pub padding: Option<u32>,
    /// See [`UvOptions::texels_per_unit`].
    pub texels_per_unit: Option<f64>,
    /// A lightmap set for an atlas this size (its padding follows from the size).
    pub lightmap: Option<u32>,
}

impl UvChange {
    /// Applies the change to `s`.
    pub fn apply(&self, s: &mut UvSettings) {
        if let Some(on) = self.enabled {
            s.enabled = on;
        }
        let o = &mut s.options;
        if let Some(x) = self.max_stretch {
            o.max_stretch = x;
        }
        if let Some(r) = self.resolution {
            o.resolution = r;
        }
        if let Some(p) = self.padding {
            o.padding = p;
        }
        if self.texels_per_unit.is_some() {
            o.texels_per_unit = self.texels_per_unit;
        }
        if let Some(r) = self.lightmap {
            o.lightmap = Some((r, cadmesh_geometry::uv::lightmap_padding(r)));
        }
    }

    /// Whether applying it to `s` would change anything.
    pub fn changes(&self, s: &UvSettings) -> bool {
        let mut after = s.clone();
        self.apply(&mut after);
        after != *s
    }
}

/// One part's charts as reported to users: what `cadmesh uv` prints and `GetCharts` answers.
#[derive(Debug, Clone, PartialEq)]
pub struct PartCharts {
    /// Prototype index.
    pub part: usize,
    /// The atlas the UVs were packed for, texels.
    pub resolution: u32,
    /// Each chart's faces, size and stretch.
    pub charts: Vec<cadmesh_geometry::uv::metrics::ChartSummary>,
    /// The part's quality measures.
    pub metrics: cadmesh_geometry::uv::UvMetrics,
    /// Per triangle of the part's mesh, its chart.
    pub triangle_charts: Vec<u32>,
    /// The part's chart edits.
    pub edits: UvEdits,
}

impl PartCharts {
    /// The charts of prototype `part`'s `mesh`, made with `settings`. Measures the mesh (a
    /// texel raster of its atlas): O(triangles + resolution²).
    pub fn of(part: usize, mesh: &cadmesh_geometry::mesh::Mesh, settings: &UvSettings) -> Self {
        use cadmesh_geometry::uv::metrics;
        PartCharts {
            part,
            resolution: mesh.uv_resolution,
            charts: metrics::charts(mesh),
            metrics: metrics::measure(mesh, mesh.uv_resolution),
            triangle_charts: mesh.triangle_charts.clone().unwrap_or_default(),
            edits: settings.edits.clone(),
        }
    }
}
