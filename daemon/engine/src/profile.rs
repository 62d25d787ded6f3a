//! Export profiles: a scene's export options saved under a name, so every client (the CLI,
//! the browser editor, a farm job) exports it the same way by naming the profile.
//!
//! A profile belongs to one scene and lives in the cache beside it ([`crate::store`]): it is
//! written only while its scene is stored, and goes when the scene goes. The options are
//! checked when saved, so a stored profile always exports.

use crate::engine::ExportOptions;

/// Longest profile name, bytes.
pub const MAX_NAME: usize = 64;

/// Most profiles one scene keeps.
pub const MAX_PER_SCENE: usize = 64;

/// Export options under a name.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ExportProfile {
    /// Its name: 1 to [`MAX_NAME`] bytes of letters, digits, space, `_`, `-` or `.`.
    pub name: String,
    /// What an export with it does beyond each part's LOD0.
    pub options: ExportOptions,
}

/// Refuses a name clients could not show or type back: empty, too long, or with characters
/// other than letters, digits, space, `_`, `-` and `.`.
pub fn validate_name(name: &str) -> Result<(), String> {
    let allowed = |c: char| c.is_alphanumeric() || matches!(c, ' ' | '_' | '-' | '.');
    if name.trim().is_empty() || name.len() > MAX_NAME || !name.chars().all(allowed) {
        return Err(format!(
            "profile name '{name}': use 1 to {MAX_NAME} bytes of letters, digits, spaces, '_', '-' or '.'"
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_short_and_plain() {
        assert!(validate_name("unreal lod3").is_ok());
        assert!(validate_name("Mobile_v2.1-low").is_ok());
        assert!(validate_name("").is_err());
        assert!(validate_name("   ").is_err());
        assert!(validate_name("a/b").is_err());
        assert!(validate_name(&"x".repeat(65)).is_err());
    }
}
