//! `cadmesh check`: the mesh measured against the exact surfaces, per part.

use crate::args::CheckArgs;
use crate::client::Client;
use crate::failure::Failure;
use crate::ui::Ui;
use cadmesh_engine::engine::MeshCheck;
use cadmesh_engine::progress::Progress;
use cadmesh_engine::select::Selector;
use serde_json::json;

/// Imports, meshes the chosen parts afresh and prints what was measured.
pub fn run(c: &mut dyn Client, args: &CheckArgs, ui: &Ui, root: &Progress) -> Result<(), Failure> {
    let options = args.import.options()?;
    let params = args.mesh.any().then(|| args.mesh.params()).transpose()?;
    let (spinner, progress) = ui.import(&args.input.display().to_string(), root);
    let imported = c.import(&args.input, &options, &progress);
    spinner.finish_and_clear();
    let scene = imported?.scene;
    let selector = if args.parts.is_empty() {
        Selector::All
    } else {
        Selector::Parts(args.parts.clone())
    };
    let (spinner, progress) = ui.import("measuring the mesh", root);
    let checked = c.check(&scene, &selector, params.as_ref(), &progress);
    spinner.finish_and_clear();
    let checked = checked?;
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&to_json(&checked)).unwrap_or_default()
        );
    } else {
        print_table(&checked);
    }
    Ok(())
}

fn to_json(c: &MeshCheck) -> serde_json::Value {
    json!({
        "faces_within_fraction": c.faces_within_fraction(),
        "parts": c.parts.iter().map(|p| json!({
            "id": p.id,
            "name": p.name,
            "faces": p.faces,
            "faces_within": p.faces_within,
            "failed_faces": p.failed_faces,
            "filled_faces": p.filled_faces,
            "collapsed_faces": p.collapsed_faces,
            "unfolded_faces": p.unfolded_faces,
            "max_chord_error": p.max_chord_error,
            "chord_tolerance": p.chord_tolerance,
            "max_normal_deviation_deg": p.max_normal_deviation_deg,
            "angle_tolerance_deg": p.angle_tolerance_deg,
            "worst_face": p.worst_face,
            "triangles": p.triangles,
            "faces_within_unrefined": p.faces_within_unrefined,
            "triangles_unrefined": p.triangles_unrefined,
            "refinements": p.refinements,
        })).collect::<Vec<_>>(),
    })
}

fn print_table(c: &MeshCheck) {
    println!(
        "{:<40} {:>13} {:>11} {:>11} {:>7} {:>9} {:>6}",
        "part", "faces within", "max chord", "tolerance", "ratio", "normal °", "holes"
    );
    for p in &c.parts {
        let name: String = p.name.chars().take(40).collect();
        let ratio = if p.chord_tolerance > 0.0 {
            p.max_chord_error / p.chord_tolerance
        } else {
            0.0
        };
        println!(
            "{name:<40} {:>13} {:>11.4} {:>11.4} {ratio:>7.2} {:>9.1} {:>6}",
            format!("{}/{}", p.faces_within, p.faces),
            p.max_chord_error,
            p.chord_tolerance,
            p.max_normal_deviation_deg,
            p.failed_faces
        );
    }
    println!(
        "faces within tolerance: {:.1} %",
        100.0 * c.faces_within_fraction()
    );
}
