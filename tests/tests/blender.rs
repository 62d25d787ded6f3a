//! The Blender add-on in Debian's headless Blender against a real cadmeshd: installed from the
//! built zip, importing generated and real assemblies, re-tessellating in place, reporting
//! errors (`client-blender/tests/in_blender.py` does the Blender side).

use cadmesh_proto::v1 as pb;
use cadmesh_tests::daemon::Daemon;
use cadmesh_tests::{fixture, shared, workspace};
use std::path::Path;
use std::process::Command;

fn build_zip() -> String {
    let out = Command::new("bash")
        .arg(workspace().join("scripts/blender-addon.sh"))
        .output()
        .expect("run scripts/blender-addon.sh");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    stdout.lines().last().expect("the zip's path").to_owned()
}

/// Runs `program` with `args` and `home` as its HOME (Blender installs the add-on into that
/// run's configuration only), off the async threads; its output, after asserting it succeeded.
async fn run_with_home(
    program: &'static str,
    args: Vec<String>,
    home: std::path::PathBuf,
) -> String {
    let run = tokio::task::spawn_blocking(move || {
        Command::new(program)
            .args(&args)
            .env("HOME", &home)
            .output()
            .unwrap()
    })
    .await
    .unwrap();
    let log = format!(
        "{}\n{}",
        String::from_utf8_lossy(&run.stdout),
        String::from_utf8_lossy(&run.stderr)
    );
    assert!(run.status.success(), "blender failed:\n{log}");
    log
}

/// Runs `client-blender/tests/in_blender.py` in headless Blender on `files`; its report.
async fn run_blender(
    url: &str,
    zip: &str,
    dir: &Path,
    name: &str,
    files: &[std::path::PathBuf],
) -> serde_json::Value {
    let work = dir.join(name);
    std::fs::create_dir_all(&work).unwrap();
    let out = work.join("report.json");
    let mut args: Vec<String> = vec![
        "-b".into(),
        "--factory-startup".into(),
        "--python-exit-code".into(),
        "1".into(),
        "-P".into(),
        workspace()
            .join("client-blender/tests/in_blender.py")
            .display()
            .to_string(),
        "--".into(),
        zip.to_owned(),
        url.to_owned(),
        out.display().to_string(),
    ];
    args.extend(files.iter().map(|f| f.display().to_string()));
    run_with_home("blender", args, work.join("home")).await;
    serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_addon_imports_retessellates_and_reports_errors() {
    let test = "the_addon_imports_retessellates_and_reports_errors";
    if !Path::new("/usr/bin/blender").exists() {
        assert!(std::env::var_os("CI").is_none(), "Blender is missing on CI");
        println!("SKIPPED {test}: no /usr/bin/blender");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let daemon = Daemon::start(&dir.path().join("data"), &[]);
    let zip = build_zip();
    let mut files = vec![fixture("bracket_assembly.step")];
    files.extend(shared(test, "assemblies/as1-oc-214.stp"));
    // Cyrillic names, raw UTF-8 from SolidWorks and cp1251 in a generated file: UTF-8 in
    // Blender.
    let valve = shared(test, "parts/bug33398_sw2012_valve.step");
    files.extend(valve.clone());
    files.push(fixture("cp1251_named_part.step"));
    let report = run_blender(&daemon.url, &zip, dir.path(), "first", &files).await;
    // A second Blender importing the same file: the daemon reads no STEP, same scene.
    let again = run_blender(&daemon.url, &zip, dir.path(), "second", &files[..1]).await;
    assert_eq!(
        again["imports"]["bracket_assembly.step"]["scene_id"],
        report["imports"]["bracket_assembly.step"]["scene_id"]
    );
    assert_eq!(
        report["imports"]["bracket_assembly.step"]["import_cached"],
        false
    );
    assert_eq!(
        again["imports"]["bracket_assembly.step"]["import_cached"],
        true
    );
    let mut c = daemon.client().await;
    for f in &files {
        let name = f.file_name().unwrap().to_string_lossy().into_owned();
        let got = &report["imports"][&name];
        let scene_id = got["scene_id"].as_str().unwrap();
        let scene = c
            .get_scene(pb::SceneRef {
                scene_id: scene_id.to_owned(),
            })
            .await
            .unwrap()
            .into_inner();
        let leaves = scene.nodes.iter().filter(|n| !n.part_id.is_empty()).count();
        assert_eq!(
            got["mesh_objects"], leaves,
            "{name}: one object per occurrence"
        );
        assert_eq!(
            got["meshes"],
            scene.parts.len(),
            "{name}: one mesh per prototype"
        );
        assert_eq!(
            got["empties"],
            scene.nodes.len() - leaves,
            "{name}: an empty per assembly"
        );
        assert_eq!(got["uv_layers"], serde_json::json!(["UVMap"]), "{name}");
        // Blender shades with the exact normals: custom split normals where its own smooth
        // ones would differ by more than the add-on's SAME_NORMAL_DEGREES (0.5°), its own
        // elsewhere; the margin is the custom normals' 16-bit encoding.
        let shading = got["shading_error_degrees"].as_f64().unwrap_or(f64::NAN);
        assert!(
            shading <= 0.55,
            "{name}: Blender shades {shading}° from the exact normals ({} meshes with custom normals)",
            got["custom_normals"]
        );
        // The CAD metadata as custom properties: every product id the daemon reports, on the
        // objects of its parts and assemblies.
        let mut product_ids: Vec<&str> = scene
            .parts
            .iter()
            .flat_map(|p| &p.metadata)
            .chain(scene.nodes.iter().flat_map(|n| &n.metadata))
            .filter(|m| m.key == "product id")
            .map(|m| m.value.as_str())
            .collect();
        product_ids.sort_unstable();
        product_ids.dedup();
        assert!(
            !product_ids.is_empty(),
            "{name}: the file names its products"
        );
        assert_eq!(got["product_ids"], serde_json::json!(product_ids), "{name}");
        if name == "as1-oc-214.stp" {
            assert_eq!(got["layers"], serde_json::json!(["256"]), "{name}");
        }
        for p in &scene.parts {
            let mine = &got["parts"][&p.part_id];
            assert_eq!(
                mine["users"], p.instances,
                "{name}/{}: linked duplicates",
                p.name
            );
            // True size in metres: the mesh's box lies in the B-rep's box (OCCT's, which may
            // be loose around curves) scaled to metres, and fills most of it.
            let bbox: Vec<f64> = mine["bbox"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap())
                .collect();
            let brep: Vec<f64> = p.bbox.iter().map(|x| x * scene.unit_to_meter).collect();
            let diag = |b: &[f64]| {
                ((b[3] - b[0]).powi(2) + (b[4] - b[1]).powi(2) + (b[5] - b[2]).powi(2)).sqrt()
            };
            let slack = 0.01 * diag(&brep) + 1e-6;
            for k in 0..3 {
                assert!(
                    bbox[k] >= brep[k] - slack && bbox[k + 3] <= brep[k + 3] + slack,
                    "{name}/{}: mesh box {bbox:?} outside the B-rep's {brep:?} (metres)",
                    p.name
                );
            }
            let fill = diag(&bbox) / diag(&brep);
            assert!(
                (0.5..=1.02).contains(&fill),
                "{name}/{}: mesh box {bbox:?} vs B-rep box {brep:?} (metres)",
                p.name
            );
        }
        let names: Vec<&str> = got["mesh_names"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_str().unwrap())
            .collect();
        for p in &scene.parts {
            assert!(
                names
                    .iter()
                    .any(|n| n.starts_with(&p.name[..p.name.len().min(60)])),
                "{name}: {} in {names:?}",
                p.name
            );
        }
    }
    let bracket = &report["imports"]["bracket_assembly.step"];
    assert!(!bracket["materials"].as_array().unwrap().is_empty());
    // Face colours: a part whose B-rep has coloured faces gets a slot per colour, and the
    // polygons of those faces use it (fixtures/README.md: the bearing block's red face).
    let scene = c
        .get_scene(pb::SceneRef {
            scene_id: bracket["scene_id"].as_str().unwrap().to_owned(),
        })
        .await
        .unwrap()
        .into_inner();
    let coloured: Vec<_> = scene
        .parts
        .iter()
        .filter(|p| p.material >= 0)
        .filter(|p| p.face_materials.iter().any(|&m| m >= 0 && m != p.material))
        .collect();
    assert!(
        !coloured.is_empty(),
        "the bracket has a part with face colours"
    );
    for p in coloured {
        let mine = &bracket["parts"][&p.part_id];
        let per_slot = mine["polygons_per_slot"].as_array().unwrap();
        assert!(per_slot.len() >= 2, "{}: {mine}", p.name);
        assert!(
            per_slot[0].as_u64().unwrap() > 0 && per_slot[1].as_u64().unwrap() > 0,
            "{}: {mine}",
            p.name
        );
        let base = &scene.materials[p.material as usize].name;
        assert!(
            mine["slots"][0]
                .as_str()
                .unwrap()
                .starts_with(base.as_str()),
            "{}: {mine}",
            p.name
        );
    }
    // Cyrillic names arrive as the daemon decoded them.
    let mut cyrillic = vec!["cp1251_named_part.step"];
    if valve.is_some() {
        cyrillic.push("bug33398_sw2012_valve.step");
    }
    for file in cyrillic {
        let cyr = &report["imports"][file];
        assert!(
            cyr["names"].as_array().unwrap().iter().any(|n| n
                .as_str()
                .unwrap()
                .chars()
                .any(|c| ('а'..='я').contains(&c.to_lowercase().next().unwrap()))),
            "{file}: {cyr}"
        );
    }

    let r = &report["retessellate"];
    assert_eq!(
        r["changed"],
        serde_json::json!([r["part"]]),
        "only its mesh changed: {r}"
    );
    assert_eq!(r["finer"], true, "{r}");
    assert_eq!(r["moved"], serde_json::json!([]), "no object moved: {r}");
    assert_eq!(r["same_mesh_for_every_occurrence"], true);
    // The largest edge, from the sidebar's field through Tessellate, in Blender's own mesh.
    let m = &report["max_edge"];
    assert!(
        m["longest_mm"].as_f64().unwrap() <= m["bound_mm"].as_f64().unwrap() + 1e-3,
        "{m}"
    );
    // Same type: exactly what the daemon's selector picks (those whose meshes changed).
    let picked = c
        .get_stats(pb::StatsRequest {
            scene_id: bracket["scene_id"].as_str().unwrap().to_owned(),
            selector: Some(pb::Selector {
                kind: Some(pb::selector::Kind::SameTypeAs(
                    r["part"].as_str().unwrap().to_owned(),
                )),
            }),
        })
        .await
        .unwrap()
        .into_inner();
    let mut expected: Vec<String> = picked.per_part.iter().map(|p| p.part_id.clone()).collect();
    expected.sort();
    assert_eq!(report["same_type_changed"], serde_json::json!(expected));

    // Charts: one fewer after the merge (as GetCharts says), the UVs changed; merging every
    // chart of a closed solid is refused with the daemon's reason and the UVs stay.
    let charts = &report["charts"];
    assert!(
        !charts["merged"].is_null(),
        "some adjacent pair merges: {charts}"
    );
    assert_eq!(
        charts["after"].as_u64().unwrap() + 1,
        charts["before"].as_u64().unwrap(),
        "{charts}"
    );
    assert_eq!(charts["uvs_changed"], true, "{charts}");
    let now = c
        .get_charts(pb::PartRef {
            scene_id: bracket["scene_id"].as_str().unwrap().to_owned(),
            part_id: charts["part"].as_str().unwrap().to_owned(),
        })
        .await
        .unwrap()
        .into_inner();
    // The second Blender merged once more on the same part: the daemon has its result.
    assert_eq!(
        now.charts.len() as u64,
        again["charts"]["after"].as_u64().unwrap()
    );
    assert!(
        charts["merge_all"].as_str().unwrap().contains("flatten"),
        "{charts}"
    );
    assert_eq!(charts["refused_kept_uvs"], true, "{charts}");
    // Sync after another client's change pulls that part's mesh and no other.
    let sync = &report["sync"];
    assert_eq!(sync["changed"], serde_json::json!([sync["part"]]), "{sync}");
    // With "Exact normals" off the meshes keep Blender's own smooth normals.
    let own = &report["own_normals"];
    assert!(own["meshes"].as_u64().unwrap() > 0, "{own}");
    assert_eq!(own["with_custom_normals"], 0, "{own}");
    let errors = &report["errors"];
    assert!(
        errors["not_step"].as_str().unwrap().contains("notes.step"),
        "{errors}"
    );
    assert!(
        errors["daemon_down"]
            .as_str()
            .unwrap()
            .contains("cannot reach cadmeshd"),
        "{errors}"
    );
    assert_eq!(report["objects_unchanged_by_errors"], true);
    // A part meshed to a count: its Blender mesh has the daemon's count, within 5 % of it.
    let counted = &report["part_triangles"];
    let polygons = counted["polygons"].as_f64().unwrap();
    assert!((polygons / 900.0 - 1.0).abs() <= 0.05, "{counted}");
    // The add-on's game-ready export is the file the daemon's Export gives any client for
    // the same options (the second Blender's, the last to change the scene).
    let exported = std::path::PathBuf::from(again["export"]["path"].as_str().unwrap());
    let json = cadmesh_tests::readers::glb_json(&exported);
    assert_eq!(
        json["extensionsUsed"],
        serde_json::json!(["MSFT_lod"]),
        "{json}"
    );
    let mut c = daemon.client().await;
    let mut chunks = c
        .export(pb::ExportRequest {
            scene_id: again["export"]["scene_id"].as_str().unwrap().to_owned(),
            format: pb::Format::Glb as i32,
            lods: 2,
            structure: Some(pb::StructureOptions {
                merge: pb::MergeMode::ByMaterial as i32,
                ..Default::default()
            }),
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner();
    let mut bytes = Vec::new();
    while let Some(chunk) = chunks.message().await.unwrap() {
        if let Some(pb::file_chunk::Body::Data(d)) = chunk.body {
            bytes.extend(d);
        }
    }
    assert!(
        std::fs::read(&exported).unwrap() == bytes,
        "Blender's export is the daemon's Export for the same options"
    );
    daemon.stop();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_daemon_killed_mid_import_leaves_a_report_and_nothing_half_built() {
    let test = "a_daemon_killed_mid_import_leaves_a_report_and_nothing_half_built";
    if !Path::new("/usr/bin/blender").exists() {
        assert!(std::env::var_os("CI").is_none(), "Blender is missing on CI");
        println!("SKIPPED {test}: no /usr/bin/blender");
        return;
    }
    // A file whose import and meshing take seconds, so the kill lands in the middle.
    let Some(big) = shared(test, "large/plant-215.step.gz") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let daemon = Daemon::start(&dir.path().join("data"), &[]);
    let zip = build_zip();
    let out = dir.path().join("interrupted.json");
    let args = vec![
        "-b".to_owned(),
        "--factory-startup".into(),
        "--python-exit-code".into(),
        "1".into(),
        "-P".into(),
        workspace()
            .join("client-blender/tests/in_blender_interrupted.py")
            .display()
            .to_string(),
        "--".into(),
        zip,
        daemon.url.clone(),
        out.display().to_string(),
        big.display().to_string(),
    ];
    let home = dir.path().join("home");
    let blender = Command::new("blender")
        .args(&args)
        .env("HOME", &home)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Once the add-on has started the import, the daemon dies.
    let started = out.with_extension("json.started");
    let t0 = std::time::Instant::now();
    while !started.exists() {
        assert!(
            t0.elapsed() < std::time::Duration::from_secs(60),
            "Blender never started"
        );
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    std::thread::sleep(std::time::Duration::from_millis(700));
    daemon.kill();
    let status = tokio::task::spawn_blocking(move || {
        let mut b = blender;
        b.wait().unwrap()
    })
    .await
    .unwrap();
    assert!(status.success(), "blender exited with {status}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let error = report["error"]
        .as_str()
        .expect("the import reported an error");
    assert!(error.contains("cadmesh"), "{error}");
    assert_eq!(report["unchanged"], true, "nothing half-built: {report}");
}

/// Where the window's screenshots go: `$CADMESH_SCREENSHOTS`, else the target directory's
/// `blender-screenshots` (kept after the run, to look at).
fn screenshot_dir() -> std::path::PathBuf {
    let dir = std::env::var_os("CADMESH_SCREENSHOTS")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| {
            std::env::var_os("CARGO_TARGET_DIR")
                .map(std::path::PathBuf::from)
                .unwrap_or_else(|| workspace().join("target"))
                .join("blender-screenshots")
        });
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn in_blenders_window_the_import_is_modal_esc_cancels_it_and_the_sidebar_shows_the_part() {
    let test =
        "in_blenders_window_the_import_is_modal_esc_cancels_it_and_the_sidebar_shows_the_part";
    let have = |p: &str| Path::new(p).exists();
    if !have("/usr/bin/blender") || !have("/usr/bin/xvfb-run") {
        assert!(
            std::env::var_os("CI").is_none(),
            "Blender or xvfb-run is missing on CI"
        );
        println!("SKIPPED {test}: no /usr/bin/blender or /usr/bin/xvfb-run");
        return;
    }
    // An import that takes seconds, to press Esc in the middle of.
    let Some(big) = shared(test, "large/plant-215.step.gz") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let daemon = Daemon::start(&dir.path().join("data"), &[]);
    let zip = build_zip();
    let shots = screenshot_dir();
    let small = fixture("bracket_assembly.step");
    let args: Vec<String> = [
        "-a",
        "-s",
        "-screen 0 1600x900x24",
        "blender",
        "--factory-startup",
        "--enable-event-simulate",
        "--python-exit-code",
        "1",
        "-P",
        &workspace()
            .join("client-blender/tests/in_blender_ui.py")
            .display()
            .to_string(),
        "--",
        &zip,
        &daemon.url,
        &shots.display().to_string(),
        &small.display().to_string(),
        &big.display().to_string(),
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let log = run_with_home("xvfb-run", args, dir.path().join("home")).await;
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(shots.join("report.json")).unwrap()).unwrap();
    assert!(report.get("error").is_none(), "{report}\n{log}");
    assert_eq!(report["finished"], true, "{report}");
    // The import ran modally, and Esc left nothing in the file...
    assert_eq!(
        report["steps"][0]["big_import_started"],
        serde_json::json!(["RUNNING_MODAL"])
    );
    assert_eq!(report["after_cancel"]["collections"], 0, "{report}");
    assert_eq!(report["after_cancel"]["objects"], 0, "{report}");
    // ...and stopped the daemon's work: the import was cancelled, nothing stored.
    assert!(
        daemon
            .wait_for_log(&["code=Cancelled"], std::time::Duration::from_secs(10))
            .is_some(),
        "the daemon's import was not cancelled: {}",
        std::fs::read_to_string(&daemon.log).unwrap_or_default()
    );
    let mut c = daemon.client().await;
    let scenes = c
        .list_scenes(pb::ListScenesRequest {})
        .await
        .unwrap()
        .into_inner()
        .scenes;
    assert!(
        scenes.iter().all(|s| !s.source_name.contains("plant-215")),
        "{scenes:?}"
    );
    // The small file, imported from the window to the end: every node an object.
    assert_eq!(report["small_import"]["collections"], 1, "{report}");
    let scene_id = &scenes
        .iter()
        .find(|s| s.source_name.contains("bracket_assembly"))
        .expect("the bracket's scene")
        .scene_id;
    let scene = c
        .get_scene(pb::SceneRef {
            scene_id: scene_id.clone(),
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(report["small_import"]["objects"], scene.nodes.len());
    // The sidebar's fields re-tessellated the selected part finer.
    let r = &report["retessellated"];
    assert!(r["after"].as_u64() > r["before"].as_u64(), "{report}");
    for name in [
        "importing.png",
        "sidebar.png",
        "sidebar-fields.png",
        "sidebar-finer.png",
    ] {
        let png = std::fs::read(shots.join(name)).unwrap();
        assert!(png.starts_with(b"\x89PNG") && png.len() > 20_000, "{name}");
    }
}
