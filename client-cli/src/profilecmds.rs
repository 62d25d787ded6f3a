//! `cadmesh profile save|list|delete`: a scene's export profiles.

use crate::args::{ProfileAction, ProfileArgs};
use crate::client::Client;
use crate::failure::{Failure, EXIT_USAGE};
use crate::ui::Ui;
use cadmesh_engine::engine::ExportOptions;
use cadmesh_engine::export::structure::Merge;
use cadmesh_engine::hidden::HiddenMode;
use cadmesh_engine::lod::Level;
use cadmesh_engine::profile::ExportProfile;
use serde_json::{json, Value};

pub fn run(c: &mut dyn Client, a: &ProfileArgs, ui: &Ui) -> Result<(), Failure> {
    match &a.action {
        ProfileAction::Save {
            scene,
            name,
            export,
        } => {
            if export.profile.is_some() {
                return Err(Failure::new(
                    EXIT_USAGE,
                    "profile save: give the export flags to save, not --profile",
                ));
            }
            let profile = ExportProfile {
                name: name.clone(),
                options: export.options()?,
            };
            c.save_profile(scene, &profile)?;
            ui.note(&format!(
                "saved profile '{name}' of scene {scene}: {}",
                describe(&profile.options)
            ));
            Ok(())
        }
        ProfileAction::List { scene, json } => {
            let profiles = c.profiles(scene)?;
            if *json {
                let listed: Vec<Value> = profiles
                    .iter()
                    .map(|p| json!({"name": p.name, "options": options_json(&p.options)}))
                    .collect();
                println!("{}", json!({ "scene_id": scene, "profiles": listed }));
            } else if profiles.is_empty() {
                println!("scene {scene} has no export profiles");
            } else {
                for p in &profiles {
                    println!("{}\t{}", p.name, describe(&p.options));
                }
            }
            Ok(())
        }
        ProfileAction::Delete { scene, name } => {
            c.delete_profile(scene, name)?;
            ui.note(&format!("deleted profile '{name}' of scene {scene}"));
            Ok(())
        }
    }
}

/// The options as the flags that would give them.
fn describe(o: &ExportOptions) -> String {
    let mut flags = Vec::new();
    if let Some(chain) = o.lods.as_ref().filter(|c| c.is_chain()) {
        let levels = chain.after_lod0();
        let list = |f: fn(&Level) -> Option<String>| -> Vec<String> {
            levels.iter().filter_map(f).collect()
        };
        let factors = list(|l| match l {
            Level::Factor(f) => Some(f.to_string()),
            _ => None,
        });
        let counts = list(|l| match l {
            Level::Triangles(t) => Some(t.to_string()),
            _ => None,
        });
        if !counts.is_empty() {
            flags.push(format!("--lod-triangles {}", counts.join(",")));
        } else {
            flags.push(format!("--lod-factors {}", factors.join(",")));
        }
    }
    match o.hidden.mode {
        HiddenMode::Off => {}
        mode => flags.push(format!(
            "--remove-hidden {}{}",
            if mode == HiddenMode::Parts {
                "parts"
            } else {
                "faces"
            },
            if o.hidden.tag_only {
                " --hidden tag"
            } else {
                ""
            }
        )),
    }
    if o.structure.split_by_face_colour {
        flags.push("--split-by-face-colour".to_owned());
    }
    if o.structure.flatten {
        flags.push("--flatten".to_owned());
    }
    match o.structure.merge {
        Merge::Off => {}
        Merge::ByMaterial => flags.push(format!(
            "--merge by-material --merge-depth {}",
            o.structure.merge_depth
        )),
        Merge::All => flags.push(format!(
            "--merge all --merge-depth {}",
            o.structure.merge_depth
        )),
    }
    if let Some(t) = o.target_triangles {
        flags.push(format!("--target-triangles {t}"));
    }
    if flags.is_empty() {
        "(each part's LOD0 as it is)".to_owned()
    } else {
        flags.join(" ")
    }
}

fn options_json(o: &ExportOptions) -> Value {
    let levels: Vec<Value> = o
        .lods
        .iter()
        .flat_map(|c| c.after_lod0())
        .map(|l| match l {
            Level::Factor(f) => json!({ "factor": f }),
            Level::Triangles(t) => json!({ "triangles": t }),
            Level::Relative(r) => json!({ "relative_chord": r }),
        })
        .collect();
    json!({
        "levels": levels,
        "remove_hidden": match o.hidden.mode {
            HiddenMode::Off => "off",
            HiddenMode::Parts => "parts",
            HiddenMode::Faces => "faces",
        },
        "hidden_tag_only": o.hidden.tag_only,
        "merge": match o.structure.merge {
            Merge::Off => "off",
            Merge::ByMaterial => "by-material",
            Merge::All => "all",
        },
        "merge_depth": o.structure.merge_depth,
        "flatten": o.structure.flatten,
        "split_by_face_colour": o.structure.split_by_face_colour,
        "target_triangles": o.target_triangles,
    })
}
