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
