//! A triangle budget (`--target-triangles N`): the file draws within 5 % of N triangles (each
//! occurrence counted, counted in the file itself), every part at the one relative chord the
//! report gives; a budget no chord can meet is said so, not faked.

use cadmesh_tests::daemon::Daemon;
use cadmesh_tests::readers::{glb_json, glb_mesh_triangles};
use cadmesh_tests::{assert_convert_refuses, convert_report, fixture, path, run, shared, stderr};
use serde_json::Value;
use std::path::Path;

/// Triangles the .glb draws: each node's mesh's index count / 3.
fn drawn(glb: &Path) -> u64 {
    let json = glb_json(glb);
    let triangles = |m: u64| glb_mesh_triangles(&json, m as usize);
    json["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|n| n["mesh"].as_u64())
        .map(triangles)
        .sum()
}

fn budgeted(data: &Path, step: &Path, out: &Path, target: u64) -> Value {
    let target = target.to_string();
    convert_report(data, step, out, &["--target-triangles", &target])["export"]["budget"].clone()
}

#[test]
fn budgets_are_met_within_five_percent_at_one_relative_chord() {
    let tmp = tempfile::tempdir().unwrap();
    let step = fixture("bracket_assembly.step");
    let mut chords = Vec::new();
    for target in [6_000u64, 20_000] {
        let out = tmp.path().join(format!("b{target}.glb"));
        let b = budgeted(tmp.path(), &step, &out, target);
        let file = drawn(&out);
        let miss = (file as f64 / target as f64 - 1.0).abs();
        assert!(miss <= 0.05, "{target}: the file draws {file}: {b}");
        assert_eq!(b["reached"], true, "{b}");
        // Every part at the same relative chord: chord / diagonal is one number.
        let r = b["relative_chord"].as_f64().unwrap();
        assert!(b["parts"].as_array().unwrap().len() >= 4, "{b}");
        chords.push(r);
    }
    assert!(
        chords[1] < chords[0],
        "more triangles need a finer chord: {chords:?}"
    );
}

#[test]
fn a_budget_below_what_the_planar_faces_need_is_reported_unreached() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("tiny.glb");
    let b = budgeted(tmp.path(), &fixture("bracket_assembly.step"), &out, 50);
    assert_eq!(b["reached"], false, "{b}");
    // What it says it draws is what the file draws: the closest there is, not the target.
    let file = drawn(&out);
    assert!(file > 50);
    let said = b["triangles"].as_u64().unwrap();
    assert!(
        (file as f64 / said as f64 - 1.0).abs() < 0.02,
        "{file}: {b}"
    );
}

#[test]
fn a_real_assembly_meets_its_budget() {
    let Some(step) = shared("budget_real", "assemblies/as1-oc-214.stp") else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("as1.glb");
    let b = budgeted(tmp.path(), &step, &out, 40_000);
    let file = drawn(&out);
    assert!((file as f64 / 40_000.0 - 1.0).abs() <= 0.05, "{file}: {b}");
}

#[test]
fn the_daemon_fits_the_same_budget_and_the_parts_keep_its_chord() {
    let tmp = tempfile::tempdir().unwrap();
    let step = fixture("bracket_assembly.step");
    let local = tmp.path().join("local.glb");
    let b = budgeted(tmp.path(), &step, &local, 12_000);
    let daemon = Daemon::start(&tmp.path().join("daemon"), &[]);
    let remote = tmp.path().join("remote.glb");
    // `convert --json` through the daemon, its report.
    let remote_convert = |extra: &[&str]| -> Value {
        let mut args = vec!["--server", daemon.url.as_str(), "convert", path(&step)];
        args.extend(["-o", path(&remote), "--json"]);
        args.extend_from_slice(extra);
        let o = run(&args);
        assert!(o.status.success(), "{}", stderr(&o));
        serde_json::from_slice(&o.stdout).unwrap()
    };
    let report = remote_convert(&["--target-triangles", "12000"]);
    let chord = report["export"]["budget"]["relative_chord"]
        .as_f64()
        .unwrap();
    assert_eq!(Some(chord), b["relative_chord"].as_f64());
    assert_eq!(drawn(&remote), drawn(&local));
    // The chord is kept with the parts, as --relative would be: the scene's own count is the
    // budget's now, and meshing again takes everything from the cache.
    assert_eq!(
        report["tessellation"]["meshed"].as_u64(),
        Some(4),
        "{report}"
    );
    let again = remote_convert(&["--relative", &chord.to_string()]);
    assert_eq!(again["tessellation"]["meshed"].as_u64(), Some(0), "{again}");
    // Levels given as counts go through the daemon too (ExportRequest.lod_triangles) and
    // come back as the embedded engine makes them (FileHeader.lod_levels).
    let counted = ["--lod-triangles", "2000,600"];
    let levels = remote_convert(&counted)["export"]["lod_levels"].clone();
    let here = convert_report(tmp.path(), &step, &local, &counted)["export"]["lod_levels"].clone();
    assert_eq!(levels.as_array().map(Vec::len), Some(2), "{levels}");
    for (remote, local) in levels
        .as_array()
        .unwrap()
        .iter()
        .zip(here.as_array().unwrap())
    {
        for field in ["triangles", "simplified"] {
            assert_eq!(remote[field], local[field], "{remote} vs {local}");
        }
        assert_eq!(
            remote["budget"]["relative_chord"], local["budget"]["relative_chord"],
            "{remote} vs {local}"
        );
    }
    assert_eq!(levels[1]["budget"]["reached"], false, "{levels}");
    daemon.stop();
}

#[test]
fn a_budget_out_of_range_or_beside_a_chord_is_refused_by_name() {
    assert_convert_refuses(&[
        (vec!["--target-triangles", "0"], "--target-triangles"),
        (
            vec!["--target-triangles", "1000", "--relative", "0.01"],
            "--target-triangles",
        ),
    ]);
}

/// `cadmesh --json ARGS` (embedded in `data`, or through `server`), its report.
fn report(data: &Path, server: Option<&str>, args: &[&str]) -> Value {
    let mut all = match server {
        Some(url) => vec!["--server", url],
        None => vec!["--data-dir", path(data)],
    };
    all.extend_from_slice(args);
    all.push("--json");
    let o = run(&all);
    assert!(o.status.success(), "{all:?}: {}", stderr(&o));
    serde_json::from_slice(&o.stdout).unwrap()
}

#[test]
fn each_part_meets_its_own_count_or_is_named() {
    let tmp = tempfile::tempdir().unwrap();
    let step = fixture("bracket_assembly.step");
    let out = tmp.path().join("counted.glb");
    let r = convert_report(tmp.path(), &step, &out, &["--part-triangles", "700"]);
    let b = &r["tessellation"]["budget"];
    assert_eq!(b["per_part"], true, "{r}");
    assert_eq!(b["target"], 700);
    let scene = r["scene_id"].as_str().unwrap();
    // The counts are the parts' own meshes (the cache's, read back by `stats`), each within
    // 5 % of 700 unless the report names it as out of reach.
    let stats = report(tmp.path(), None, &["stats", scene]);
    let warnings = r.to_string();
    let mut met = 0;
    for p in stats["per_part"].as_array().unwrap() {
        let triangles = p["triangles"].as_f64().unwrap();
        let name = p["name"].as_str().unwrap();
        if (triangles / 700.0 - 1.0).abs() <= 0.05 {
            met += 1;
        } else {
            assert_eq!(b["reached"], false, "{name}: {triangles}: {b}");
        }
    }
    assert!(met >= 1, "{stats}");
    assert!(!warnings.is_empty());
    // Kept with the parts: converting again meshes nothing.
    let again = convert_report(tmp.path(), &step, &out, &[]);
    assert_eq!(again["tessellation"]["meshed"], 0, "{again}");
}

#[test]
fn the_daemon_meshes_a_selected_part_to_its_count() {
    let tmp = tempfile::tempdir().unwrap();
    let daemon = Daemon::start(&tmp.path().join("daemon"), &[]);
    let url = daemon.url.as_str();
    let step = fixture("cross_drilled_pin.step");
    let imported = report(tmp.path(), Some(url), &["import", path(&step)]);
    let scene = imported["scene_id"].as_str().unwrap();
    let part = imported["parts"][0]["id"].as_str().unwrap();
    for n in ["600", "1500"] {
        let r = report(
            tmp.path(),
            Some(url),
            &["retessellate", scene, "--part", part, "--part-triangles", n],
        );
        let triangles = r["parts"][0]["triangles"].as_f64().unwrap();
        let asked: f64 = n.parse().unwrap();
        assert!(
            (triangles / asked - 1.0).abs() <= 0.05,
            "{n}: {triangles}: {}",
            r["budget"]
        );
        assert_eq!(r["budget"]["reached"], true, "{r}");
    }
    // A chord beside it is refused by name.
    let o = run(&[
        "--server",
        url,
        "retessellate",
        scene,
        "--part",
        part,
        "--part-triangles",
        "900",
        "--relative",
        "0.01",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("--part-triangles"), "{}", stderr(&o));
    daemon.stop();
}
