//! Export profiles over the cache ([`crate::profile`] says what they are).

use super::{Engine, ExportOptions};
use crate::error::{Error, Result};
use crate::profile::{self, ExportProfile};
use crate::scene::SceneId;
use tracing::info;

impl ExportOptions {
    /// Refuses options no export could run with, naming the option.
    pub fn validate(&self) -> std::result::Result<(), String> {
        self.hidden.validate()?;
        self.structure.validate()?;
        if let Some(t) = self.target_triangles {
            crate::budget::validate(t)?;
        }
        Ok(())
    }
}

impl Engine {
    /// Saves `profile` for scene `scene` (replacing one of the same name), after checking its
    /// name and options.
    pub fn save_profile(&self, scene: &SceneId, profile: &ExportProfile) -> Result<()> {
        profile::validate_name(&profile.name).map_err(Error::InvalidOption)?;
        profile.options.validate().map_err(Error::InvalidOption)?;
        let existing = self.profiles(scene)?;
        if existing.len() >= profile::MAX_PER_SCENE
            && !existing.iter().any(|p| p.name == profile.name)
        {
            return Err(Error::InvalidOption(format!(
                "scene {scene} has {} export profiles already, the most it keeps; delete one first",
                existing.len()
            )));
        }
        if !self.store.put_profile(scene, profile)? {
            return Err(Error::UnknownScene(scene.0.clone()));
        }
        info!(scene = %scene, profile = %profile.name, "export profile saved");
        Ok(())
    }

    /// Scene `scene`'s export profiles, by name.
    pub fn profiles(&self, scene: &SceneId) -> Result<Vec<ExportProfile>> {
        if !self.store.has_scene(scene)? {
            return Err(Error::UnknownScene(scene.0.clone()));
        }
        Ok(self.store.profiles(scene)?)
    }

    /// Scene `scene`'s export profile `name`.
    pub fn profile(&self, scene: &SceneId, name: &str) -> Result<ExportProfile> {
        match self.store.profile(scene, name)? {
            Some(p) => Ok(p),
            None => Err(self.missing_profile(scene, name)?),
        }
    }

    /// Removes scene `scene`'s export profile `name`.
    pub fn delete_profile(&self, scene: &SceneId, name: &str) -> Result<()> {
        if !self.store.delete_profile(scene, name)? {
            return Err(self.missing_profile(scene, name)?);
        }
        info!(scene = %scene, profile = %name, "export profile deleted");
        Ok(())
    }

    /// The error for a profile that is not there: the scene's, when the scene is missing too.
    fn missing_profile(&self, scene: &SceneId, name: &str) -> Result<Error> {
        let names: Vec<String> = self.profiles(scene)?.into_iter().map(|p| p.name).collect();
        Ok(Error::UnknownProfile {
            scene: scene.0.clone(),
            name: name.to_owned(),
            known: names,
        })
    }
}
