//! `import`, `scenes`, `stats`, `retessellate`, `status`, `watch`: scene commands over any
//! [`Client`].

use crate::args::{ImportCmdArgs, JsonArgs, RetessellateArgs, StatsArgs, WatchArgs};
use crate::client::{Client, PartChange, SceneChange, SceneChangeKind};
use crate::failure::Failure;
use crate::ui::Ui;
use cadmesh_engine::progress::Progress;
use cadmesh_engine::scene::Scene;
use cadmesh_engine::select::Selector;
use cadmesh_engine::stats::Stats;
use serde_json::{json, Value};

/// Each selected part's line: id, name, instances, triangles and vertices of one occurrence.
fn parts_json(scene: &Scene, stats: &Stats) -> Vec<Value> {
    stats
        .per_part
        .iter()
        .map(|p| {
            let proto = &scene.prototypes[p.prototype];
            json!({"id": proto.id.0, "name": proto.name, "instances": p.instances, "triangles": p.triangles, "vertices": p.vertices, "holes": p.holes, "faces_over_tolerance": p.faces_over_tolerance})
        })
        .collect()
}

fn print_parts(scene: &Scene, stats: &Stats) {
    for p in &stats.per_part {
        let proto = &scene.prototypes[p.prototype];
        println!(
            "  {}  {}  ×{}  {} triangles, {} vertices",
            proto.id, proto.name, p.instances, p.triangles, p.vertices
        );
    }
}

/// Imports a file and meshes every part at its current parameters.
pub fn import(
    c: &mut dyn Client,
    a: &ImportCmdArgs,
    ui: &Ui,
    root: &Progress,
) -> Result<(), Failure> {
    let options = a.import.options()?;
    let (spinner, progress) = ui.import(&a.input.display().to_string(), root);
    let imported = c.import(&a.input, &options, &progress);
    spinner.finish_and_clear();
    let imported = imported?;
    let scene = &imported.scene;
    let bar = ui.parts(scene.prototypes.len(), "tessellating");
    let meshed = c.tessellate(
        scene,
        &Selector::All,
        &PartChange::default(),
        root,
        &|done, _| bar.set_position(done as u64),
    );
    bar.finish_and_clear();
    let meshed = meshed?;
    if a.json {
        println!(
            "{}",
            json!({"scene_id": scene.id.0, "cached": imported.cached, "parts": parts_json(scene, &meshed.stats)})
        );
    } else {
        println!(
            "scene {}{}",
            scene.id,
            if imported.cached { " (from cache)" } else { "" }
        );
        print_parts(scene, &meshed.stats);
    }
    Ok(())
}

/// Every scene in the cache.
pub fn scenes(c: &mut dyn Client, a: &JsonArgs) -> Result<(), Failure> {
    let scenes = c.scenes()?;
    if a.json {
        let list: Vec<_> = scenes
            .iter()
            .map(|s| {
                let importing = s.importing.map(|i| json!({"parts_read": i.parts_read, "parts_total": i.parts_total}));
                json!({"scene_id": s.id.0, "file": s.source_name, "parts": s.parts, "nodes": s.nodes, "importing": importing})
            })
            .collect();
        println!("{}", json!({ "scenes": list }));
    } else {
        for s in scenes {
            let importing = s.importing.map_or(String::new(), |i| {
                format!(
                    ", importing: {} of {} parts read",
                    i.parts_read, i.parts_total
                )
            });
            println!(
                "{}  {}  ({} parts, {} nodes{importing})",
                s.id, s.source_name, s.parts, s.nodes
            );
        }
    }
    Ok(())
}

/// Counts for a whole scene.
pub fn stats(c: &mut dyn Client, a: &StatsArgs) -> Result<(), Failure> {
    let scene = c.scene(&a.scene)?;
    let s = c.stats(&scene, &Selector::All)?;
    if a.json {
        println!(
            "{}",
            json!({
                "parts": s.parts, "instances": s.instances, "triangles": s.triangles,
                "vertices": s.vertices, "untessellated": s.untessellated,
                "holes": s.holes, "faces_over_tolerance": s.faces_over_tolerance,
                "per_part": parts_json(&scene, &s),
            })
        );
    } else {
        println!(
            "{} parts, {} instances, {} triangles, {} vertices{}{}",
            s.parts,
            s.instances,
            s.triangles,
            s.vertices,
            if s.untessellated > 0 {
                format!(", {} parts not tessellated", s.untessellated)
            } else {
                String::new()
            },
            if s.holes + s.faces_over_tolerance > 0 {
                format!(
                    ", {} faces without triangles, {} over the chord tolerance",
                    s.holes, s.faces_over_tolerance
                )
            } else {
                String::new()
            }
        );
        print_parts(&scene, &s);
    }
    Ok(())
}

/// Gives the selected parts new parameters (or keeps theirs) and meshes them.
pub fn retessellate(
    c: &mut dyn Client,
    a: &RetessellateArgs,
    ui: &Ui,
    root: &Progress,
) -> Result<(), Failure> {
    let part_triangles = a.count.get(&a.mesh)?;
    let change = PartChange {
        part_triangles,
        // With a count per part, the flags give the rest of the parameters.
        params: (a.mesh.any() || part_triangles.is_some())
            .then(|| a.mesh.params())
            .transpose()?,
        uv: None,
    };
    let scene = c.scene(&a.scene)?;
    let bar = ui.parts(scene.prototypes.len(), "tessellating");
    let r = c.tessellate(
        &scene,
        &a.select.selector(),
        &change,
        root,
        &|done, total| {
            bar.set_length(total as u64);
            bar.set_position(done as u64)
        },
    );
    bar.finish_and_clear();
    let r = r?;
    if a.json {
        println!(
            "{}",
            json!({
                "parts": parts_json(&scene, &r.stats), "failures": r.failures,
                "warnings": r.warnings, "seconds": r.seconds,
                "budget": r.budget.as_ref().map(crate::convert::budget_json),
            })
        );
    } else {
        println!("{} part(s) in {:.2} s", r.stats.per_part.len(), r.seconds);
        print_parts(&scene, &r.stats);
        for f in r.failures.iter().chain(&r.warnings) {
            ui.warn(f);
        }
    }
    Ok(())
}

/// What the daemon is doing.
pub fn status(c: &mut dyn Client, a: &JsonArgs) -> Result<(), Failure> {
    let s = c.status()?;
    let q = &s.scheduler;
    if a.json {
        println!(
            "{}",
            json!({
                "version": s.version, "slots": q.slots, "busy": q.busy,
                "queued_interactive": q.queued_interactive, "queued_bulk": q.queued_bulk,
                "bulk_requests": q.bulk_requests, "max_bulk_requests": q.max_bulk_requests,
                "interactive_wait_p50": q.interactive_wait_p50, "interactive_wait_p95": q.interactive_wait_p95,
                "bulk_wait_p50": q.bulk_wait_p50, "bulk_wait_p95": q.bulk_wait_p95,
                "units_run": q.units_run, "superseded": q.superseded, "refused_busy": q.refused_busy,
                "utilization": q.utilization, "cache_bytes": s.cache_bytes, "scenes": s.scenes,
            })
        );
    } else {
        println!(
            "cadmeshd {}: {}/{} slots busy, {} interactive and {} bulk units waiting ({} of {} bulk requests admitted); waits p50/p95: interactive {:.2}/{:.2} s, bulk {:.2}/{:.2} s; {} units run, {} superseded, {} refused; utilization {:.0} %; cache {} scenes, {:.1} MB",
            s.version, q.busy, q.slots, q.queued_interactive, q.queued_bulk, q.bulk_requests, q.max_bulk_requests,
            q.interactive_wait_p50, q.interactive_wait_p95, q.bulk_wait_p50, q.bulk_wait_p95,
            q.units_run, q.superseded, q.refused_busy, q.utilization * 100.0, s.scenes, s.cache_bytes as f64 / 1e6
        );
    }
    Ok(())
}

/// `cadmesh watch`: each change to the scene as it happens.
pub fn watch(c: &mut dyn Client, a: &WatchArgs, root: &Progress) -> Result<(), Failure> {
    let mut on_watching = || eprintln!("watching scene {} (Ctrl-C stops)", a.scene);
    let mut on_change = |change: &SceneChange| {
        let line = match (&change.kind, a.json) {
            (SceneChangeKind::Parts(parts), true) => json!({
                "event": "parts_changed", "by_client": change.by_client,
                "parts": parts.iter().map(|p| json!({
                    "id": p.id, "name": p.name, "revision": p.revision, "triangles": p.triangles,
                })).collect::<Vec<_>>(),
            })
            .to_string(),
            (SceneChangeKind::Deleted, true) => {
                json!({"event": "deleted", "by_client": change.by_client}).to_string()
            }
            (SceneChangeKind::Parts(parts), false) => {
                let names: Vec<String> = parts
                    .iter()
                    .map(|p| format!("{} ({} triangles)", p.name, p.triangles))
                    .collect();
                format!("{} changed {}", change.by_client, names.join(", "))
            }
            (SceneChangeKind::Deleted, false) => {
                format!("{} deleted the scene", change.by_client)
            }
        };
        println!("{line}");
        // A pipe reader (jq, a script) sees each change as it comes.
        let _ = std::io::Write::flush(&mut std::io::stdout());
    };
    c.watch(&a.scene, &mut on_watching, &mut on_change, root)
}
