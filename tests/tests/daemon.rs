//! End-to-end tests of `cadmeshd`: the real daemon on a loopback port, driven by a real gRPC
//! client.

use cadmesh_proto::v1 as pb;
use cadmesh_proto::v1::cadmesh_client::CadmeshClient;
use cadmesh_tests::daemon::{upload, Daemon};
use cadmesh_tests::fixture;
use std::path::Path;
use std::time::Duration;
use tonic::transport::Channel;

async fn import(c: &mut CadmeshClient<Channel>, file: &str) -> pb::ImportResult {
    let request = pb::ImportPathRequest {
        path: fixture(file).display().to_string(),
        codepage: String::new(),
        allow_missing_refs: false,
    };
    let mut events = c.import_path(request).await.expect("import").into_inner();
    let mut result = None;
    while let Some(e) = events.message().await.expect("import stream") {
        if let Some(pb::import_event::Body::Result(r)) = e.body {
            result = Some(r);
        }
    }
    result.expect("an import result")
}

async fn tessellate(
    c: &mut CadmeshClient<Channel>,
    scene: &str,
    kind: pb::selector::Kind,
    relative: f64,
    angle: f64,
) -> Result<pb::TessellateResult, tonic::Status> {
    let request = pb::TessellateRequest {
        scene_id: scene.to_owned(),
        selector: Some(pb::Selector { kind: Some(kind) }),
        params: Some(pb::TessellationParams {
            chord: Some(pb::tessellation_params::Chord::Relative(relative)),
            angular_tolerance: angle,
            min_edge_length: 0.0,
            ..Default::default()
        }),
        uv: None,
        part_triangles: 0,
    };
    let mut events = c.tessellate(request).await?.into_inner();
    let mut result = None;
    while let Some(e) = events.message().await? {
        if let Some(pb::tessellate_event::Body::Result(r)) = e.body {
            result = Some(r);
        }
    }
    Ok(result.expect("a tessellation result"))
}

async fn per_part(
    c: &mut CadmeshClient<Channel>,
    scene: &str,
) -> std::collections::BTreeMap<String, u64> {
    let stats = c
        .get_stats(pb::StatsRequest {
            scene_id: scene.to_owned(),
            selector: None,
        })
        .await
        .unwrap()
        .into_inner();
    stats
        .per_part
        .into_iter()
        .map(|p| (p.name, p.triangles))
        .collect()
}

fn part_id(scene: &pb::Scene, name: &str) -> String {
    scene
        .parts
        .iter()
        .find(|p| p.name == name)
        .unwrap()
        .part_id
        .clone()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_designer_tunes_one_part_and_exports() {
    let data = tempfile::tempdir().unwrap();
    let daemon = Daemon::start(data.path(), &[]);
    let mut c = daemon.client().await;

    let channel = Channel::from_shared(daemon.url.clone())
        .unwrap()
        .connect()
        .await
        .unwrap();
    let mut health = tonic_health::pb::health_client::HealthClient::new(channel);
    let h = health
        .check(tonic_health::pb::HealthCheckRequest {
            service: String::new(),
        })
        .await
        .unwrap();
    assert_eq!(
        h.into_inner().status,
        tonic_health::pb::health_check_response::ServingStatus::Serving as i32
    );

    let imported = import(&mut c, "bracket_assembly.step").await;
    let scene = imported.scene.unwrap();
    assert!(!imported.cached);
    assert_eq!(scene.parts.len(), 4);
    let id = scene.scene_id.clone();
    let plate = part_id(&scene, "Base plate");

    tessellate(&mut c, &id, pb::selector::Kind::All(true), 0.002, 20.0)
        .await
        .unwrap();
    let before = per_part(&mut c, &id).await;
    // The plate's holes are bound by the angle at 20°: a finer chord alone changes nothing.
    let finer = tessellate(
        &mut c,
        &id,
        pb::selector::Kind::Parts(pb::PartIds {
            ids: vec![plate.clone()],
        }),
        0.0002,
        5.0,
    )
    .await
    .unwrap();
    assert_eq!(finer.parts.len(), 1, "{finer:?}");
    let after = per_part(&mut c, &id).await;
    assert!(
        after["Base plate"] > before["Base plate"],
        "{before:?} -> {after:?}"
    );
    for name in ["Bearing block", "Screw M8x20", "Stift Ø30 – Halter"] {
        assert_eq!(after[name], before[name], "{name} untouched");
    }
    tessellate(
        &mut c,
        &id,
        pb::selector::Kind::Parts(pb::PartIds {
            ids: vec![plate.clone()],
        }),
        0.02,
        45.0,
    )
    .await
    .unwrap();
    let coarser = per_part(&mut c, &id).await;
    assert!(
        coarser["Base plate"] < before["Base plate"],
        "{before:?} -> {coarser:?}"
    );

    // Selection by type and by material, checked against the scene.
    let screw = part_id(&scene, "Screw M8x20");
    let same_type = tessellate(
        &mut c,
        &id,
        pb::selector::Kind::SameTypeAs(screw.clone()),
        0.002,
        20.0,
    )
    .await
    .unwrap();
    assert_eq!(
        same_type
            .parts
            .iter()
            .map(|p| p.name.as_str())
            .collect::<Vec<_>>(),
        ["Screw M8x20"]
    );
    assert_eq!(same_type.parts[0].instances, 4);
    let same_colour = tessellate(
        &mut c,
        &id,
        pb::selector::Kind::SameMaterialAs(plate.clone()),
        0.02,
        45.0,
    )
    .await
    .unwrap();
    let plate_material = scene
        .parts
        .iter()
        .find(|p| p.part_id == plate)
        .unwrap()
        .material;
    let expected: Vec<&str> = scene
        .parts
        .iter()
        .filter(|p| p.material == plate_material)
        .map(|p| p.name.as_str())
        .collect();
    assert_eq!(
        same_colour
            .parts
            .iter()
            .map(|p| p.name.as_str())
            .collect::<Vec<_>>(),
        expected
    );

    // Export uses each part's own parameters: the coarse plate is in the file.
    let mut chunks = c
        .export(pb::ExportRequest {
            scene_id: id.clone(),
            format: pb::Format::Glb as i32,
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner();
    let mut header = None;
    let mut bytes = Vec::new();
    while let Some(chunk) = chunks.message().await.unwrap() {
        match chunk.body.unwrap() {
            pb::file_chunk::Body::Header(h) => header = Some(h),
            pb::file_chunk::Body::Data(d) => {
                assert!(d.len() <= 64 * 1024);
                bytes.extend(d)
            }
            pb::file_chunk::Body::Progress(p) => {
                assert!(header.is_none(), "progress comes before the file");
                assert!(p.done <= p.total);
            }
        }
    }
    let header = header.expect("header first");
    assert_eq!(header.size as usize, bytes.len());
    assert_eq!(header.file_name, "bracket_assembly.glb");
    let gltf = gltf::Gltf::from_slice(&bytes).expect("a glTF the gltf crate reads");
    assert_eq!(gltf.nodes().count(), 9);

    let part = c
        .get_part(pb::PartRef {
            scene_id: id.clone(),
            part_id: screw.clone(),
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(
        (part.name.as_str(), part.instances, part.faces),
        ("Screw M8x20", 4, 10)
    );
    assert!(part.triangles > 0);
    // Which reader ran, and why: a file this small is not split.
    let scene = c
        .get_scene(pb::SceneRef {
            scene_id: id.clone(),
        })
        .await
        .unwrap()
        .into_inner();
    assert!(
        scene.reader.starts_with("whole file: "),
        "{:?}",
        scene.reader
    );

    // Precise status codes.
    let err = c
        .get_scene(pb::SceneRef {
            scene_id: "nope".into(),
        })
        .await
        .unwrap_err();
    assert_eq!(err.code(), tonic::Code::NotFound);
    let err = tessellate(&mut c, &id, pb::selector::Kind::All(true), 7.0, 20.0)
        .await
        .unwrap_err();
    assert_eq!(err.code(), tonic::Code::InvalidArgument);
    assert!(err.message().contains("relative"), "{}", err.message());
    let err = tessellate(
        &mut c,
        &id,
        pb::selector::Kind::Parts(pb::PartIds {
            ids: vec!["0000".into()],
        }),
        0.01,
        20.0,
    )
    .await
    .unwrap_err();
    assert_eq!(err.code(), tonic::Code::NotFound);
    let err = c
        .import_path(pb::ImportPathRequest {
            path: "/etc/hostname".into(),
            codepage: String::new(),
            allow_missing_refs: false,
        })
        .await
        .unwrap_err();
    assert_eq!(err.code(), tonic::Code::PermissionDenied);
    daemon.stop();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn concurrent_imports_run_once_and_scenes_survive_a_restart() {
    let data = tempfile::tempdir().unwrap();
    let daemon = Daemon::start(data.path(), &[]);
    let (mut a, mut b) = (daemon.client().await, daemon.client().await);
    let (ra, rb) = tokio::join!(
        import(&mut a, "filleted_block.step"),
        import(&mut b, "filleted_block.step")
    );
    let (sa, sb) = (ra.scene.unwrap(), rb.scene.unwrap());
    assert_eq!(sa.scene_id, sb.scene_id);
    assert_eq!(
        [ra.cached, rb.cached].iter().filter(|&&c| !c).count(),
        1,
        "imported once"
    );
    daemon.stop();

    let daemon = Daemon::start(data.path(), &[]);
    let mut c = daemon.client().await;
    let scenes = c
        .list_scenes(pb::ListScenesRequest {})
        .await
        .unwrap()
        .into_inner()
        .scenes;
    assert!(
        scenes.iter().any(|s| s.scene_id == sa.scene_id),
        "{scenes:?}"
    );
    assert!(import(&mut c, "filleted_block.step").await.cached);
    daemon.stop();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_request_over_its_budget_fails_and_the_daemon_goes_on() {
    let data = tempfile::tempdir().unwrap();
    let daemon = Daemon::start(data.path(), &["--part-time-budget", "0.5"]);
    let mut c = daemon.client().await;
    let scene = import(&mut c, "filleted_block.step").await.scene.unwrap();
    let block = scene.parts[0].part_id.clone();
    let request = pb::TessellateRequest {
        scene_id: scene.scene_id.clone(),
        selector: Some(pb::Selector {
            kind: Some(pb::selector::Kind::Parts(pb::PartIds { ids: vec![block] })),
        }),
        params: Some(pb::TessellationParams {
            chord: Some(pb::tessellation_params::Chord::Absolute(0.00005)),
            angular_tolerance: 1.0,
            min_edge_length: 0.0,
            ..Default::default()
        }),
        uv: None,
        part_triangles: 0,
    };
    let started = std::time::Instant::now();
    let mut events = c.tessellate(request).await.unwrap().into_inner();
    let err = loop {
        match events.message().await {
            Ok(Some(_)) => continue,
            Ok(None) => panic!("the over-budget request succeeded"),
            Err(e) => break e,
        }
    };
    assert!(started.elapsed() < Duration::from_secs(30));
    assert_eq!(err.code(), tonic::Code::DeadlineExceeded, "{err:?}");
    assert!(
        err.message().contains("Filleted block") && err.message().contains("budget"),
        "{}",
        err.message()
    );
    // The next request on the same daemon succeeds.
    let plate = import(&mut c, "plate_with_holes.step").await.scene.unwrap();
    assert_eq!(plate.parts.len(), 1);
    daemon.stop();
}

fn cli_json(args: &[&str]) -> serde_json::Value {
    let o = cadmesh_tests::run(args);
    assert!(
        o.status.success(),
        "{args:?}: {}",
        cadmesh_tests::stderr(&o)
    );
    serde_json::from_slice(&o.stdout)
        .unwrap_or_else(|e| panic!("{args:?}: {e}: {}", String::from_utf8_lossy(&o.stdout)))
}

/// The scripted commands, against a daemon and embedded, print the same.
#[test]
fn the_cli_drives_a_daemon_as_it_works_embedded() {
    let data = tempfile::tempdir().unwrap();
    let daemon = Daemon::start(data.path(), &[]);
    let local = tempfile::tempdir().unwrap();
    let file = fixture("bracket_assembly.step");
    let file = file.to_str().unwrap();
    let local_dir = local.path().to_str().unwrap();
    let mut inspected = Vec::new();
    let mut uvs = Vec::new();
    for mode in [
        vec!["--server", daemon.url.as_str()],
        vec!["--data-dir", local_dir],
    ] {
        let with = |rest: &[&str]| -> Vec<String> {
            mode.iter().chain(rest).map(|s| s.to_string()).collect()
        };
        let args = with(&["import", file, "--json"]);
        let imported = cli_json(&args.iter().map(String::as_str).collect::<Vec<_>>());
        let scene = imported["scene_id"].as_str().unwrap().to_owned();
        let parts = imported["parts"].as_array().unwrap();
        assert_eq!(parts.len(), 4);
        let plate = cadmesh_tests::find(&imported["parts"], "name", "Base plate");
        let plate_id = plate["id"].as_str().unwrap().to_owned();
        let args = with(&[
            "retessellate",
            &scene,
            "--part",
            &plate_id,
            "--relative",
            "0.0002",
            "--angular-tolerance",
            "5",
            "--json",
        ]);
        let r = cli_json(&args.iter().map(String::as_str).collect::<Vec<_>>());
        let refined = r["parts"][0]["triangles"].as_u64().unwrap();
        assert!(
            refined > plate["triangles"].as_u64().unwrap(),
            "{mode:?}: {r}"
        );
        let args = with(&["stats", &scene, "--json"]);
        let stats = cli_json(&args.iter().map(String::as_str).collect::<Vec<_>>());
        assert_eq!(stats["parts"], 4);
        assert_eq!(stats["instances"], 7);
        assert_eq!(
            cadmesh_tests::find(&stats["per_part"], "name", "Base plate")["triangles"],
            refined
        );
        let args = with(&["scenes", "--json"]);
        let scenes = cli_json(&args.iter().map(String::as_str).collect::<Vec<_>>());
        assert!(scenes["scenes"]
            .as_array()
            .unwrap()
            .iter()
            .any(|s| s["scene_id"] == scene.as_str()));
        // convert keeps the refined plate: the FBX geometry has the refined count.
        let fbx = local.path().join("out.fbx");
        let args = with(&["convert", file, "-o", fbx.to_str().unwrap()]);
        let o = cadmesh_tests::run(&args.iter().map(String::as_str).collect::<Vec<_>>());
        assert!(o.status.success(), "{}", cadmesh_tests::stderr(&o));
        let read = cadmesh_tests::readers::fbx(&fbx);
        let model = read.models.iter().find(|m| m.name == "Base plate").unwrap();
        assert_eq!(
            read.geometries[&model.geometry.unwrap()] as u64,
            refined,
            "{mode:?}"
        );
        let args = with(&["inspect", file, "--json", "--relative", "0.001"]);
        let mut report = cli_json(&args.iter().map(String::as_str).collect::<Vec<_>>());
        report.as_object_mut().unwrap().remove("mesh_warnings");
        inspected.push(report);
        // UV charts, with a merge of the plate's side and top: the same either way.
        let args = with(&["uv", file, "--json", "--part", &plate_id]);
        let charts = cli_json(&args.iter().map(String::as_str).collect::<Vec<_>>());
        let part = &charts["parts"][0];
        let chart_of = |f: usize| part["face_charts"][f][0].as_u64().unwrap().to_string();
        let merge = format!("{},{}", chart_of(0), chart_of(2));
        let args = with(&["uv", file, "--json", "--part", &plate_id, "--merge", &merge]);
        uvs.push(cli_json(
            &args.iter().map(String::as_str).collect::<Vec<_>>(),
        ));
    }
    assert_eq!(uvs[0], uvs[1]);
    assert_eq!(
        uvs[0]["parts"][0]["uv_edits"]["merges"],
        serde_json::json!([[0, 2]])
    );
    // Tree, names, colours, surface types, sizes and triangle counts: the same either way.
    assert_eq!(inspected[0], inspected[1]);
    assert_eq!(inspected[0]["counts"]["prototypes"], 4);
    daemon.stop();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_uploads_get_precise_codes_and_good_ones_import() {
    let data = tempfile::tempdir().unwrap();
    let daemon = Daemon::start(data.path(), &["--max-upload-bytes", "100000"]);
    let mut c = daemon.client().await;
    let err = upload(&mut c, "model.obj", b"v 0 0 0\n").await.unwrap_err();
    assert_eq!(err.code(), tonic::Code::FailedPrecondition);
    assert!(
        err.message().contains("model.obj is not a STEP file"),
        "{}",
        err.message()
    );
    let big = std::fs::read(fixture("bracket_assembly.step")).unwrap();
    let err = upload(&mut c, "bracket_assembly.step", &big)
        .await
        .unwrap_err();
    assert_eq!(err.code(), tonic::Code::ResourceExhausted, "{err:?}");
    let plate = std::fs::read(fixture("plate_with_holes.step")).unwrap();
    let ok = upload(&mut c, "plate_with_holes.step", &plate)
        .await
        .unwrap();
    assert_eq!(ok.scene.unwrap().parts[0].name, "Plate 120x80 with holes");
    daemon.stop();
}

#[test]
fn tls_and_a_token_guard_the_daemon() {
    let dir = tempfile::tempdir().unwrap();
    let (cert_pem, key_pem) = cadmesh_tests::daemon::self_signed_tls(dir.path());
    let token = dir.path().join("token");
    std::fs::write(&token, "s3cret\n").unwrap();
    let private = <std::fs::Permissions as std::os::unix::fs::PermissionsExt>::from_mode(0o600);
    std::fs::set_permissions(&token, private).unwrap();
    let data = dir.path().join("data");
    let (c, k, t) = (
        cert_pem.to_str().unwrap(),
        key_pem.to_str().unwrap(),
        token.to_str().unwrap(),
    );
    let daemon = Daemon::start(&data, &["--tls-cert", c, "--tls-key", k, "--token-file", t]);
    let url = format!("https://localhost:{}", daemon.port());
    let scenes = cli_json(&[
        "--server",
        &url,
        "--ca-cert",
        c,
        "--token",
        "s3cret",
        "scenes",
        "--json",
    ]);
    assert!(scenes.is_array() || scenes.is_object(), "{scenes}");

    let fails = |args: &[&str], expect: &str| {
        let o = cadmesh_tests::run(args);
        let err = cadmesh_tests::stderr(&o);
        assert_eq!(o.status.code(), Some(7), "{args:?}: {err}");
        assert!(err.contains(expect), "{args:?}: {err}");
    };
    fails(
        &[
            "--server",
            &url,
            "--ca-cert",
            c,
            "--token",
            "wrong",
            "scenes",
        ],
        "bearer token",
    );
    fails(
        &["--server", &url, "--ca-cert", c, "scenes"],
        "bearer token",
    );
    // A certificate nobody vouches for, and plaintext to a TLS port, do not connect.
    fails(
        &["--server", &url, "--token", "s3cret", "scenes"],
        "cannot reach cadmeshd",
    );
    let plain = format!("http://127.0.0.1:{}", daemon.port());
    fails(
        &["--server", &plain, "--token", "s3cret", "scenes"],
        "use https://",
    );
    daemon.stop();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn charts_are_listed_merged_and_repacked_through_the_api() {
    let data = tempfile::tempdir().unwrap();
    let daemon = Daemon::start(data.path(), &[]);
    let mut c = daemon.client().await;
    let scene = import(&mut c, "bracket_assembly.step").await.scene.unwrap();
    let plate = part_id(&scene, "Base plate");
    let part = pb::PartRef {
        scene_id: scene.scene_id.clone(),
        part_id: plate.clone(),
    };
    let charts = c.get_charts(part.clone()).await.unwrap().into_inner();
    let m = charts.metrics.unwrap();
    assert_eq!((m.flipped, m.overlapping_pairs, m.mirrored), (0, 0, 0));
    assert_eq!(charts.charts.len() as u32, m.charts);
    assert!(charts.triangle_charts.iter().all(|&t| t < m.charts));
    let with_face =
        |cs: &pb::Charts, f: u32| cs.charts.iter().find(|c| c.faces.contains(&f)).unwrap().id;
    let edit = |e: pb::edit_charts_request::Edit| pb::EditChartsRequest {
        scene_id: scene.scene_id.clone(),
        part_id: plate.clone(),
        edit: Some(e),
        options: None,
    };
    use pb::edit_charts_request::Edit;
    // A side and the top share an edge: one chart.
    let ids = vec![with_face(&charts, 0), with_face(&charts, 2)];
    let merged = c
        .edit_charts(edit(Edit::Merge(pb::ChartIds { ids })))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(merged.charts.len(), charts.charts.len() - 1);
    assert_eq!(with_face(&merged, 0), with_face(&merged, 2));
    // A hole's wall cannot fold into the top: refused, nothing changed.
    let hole = charts.charts.iter().find(|c| c.triangles == 72).unwrap();
    let hole_face = hole.faces[0];
    let ids = vec![with_face(&merged, 0), with_face(&merged, hole_face)];
    let refused = c
        .edit_charts(edit(Edit::Merge(pb::ChartIds { ids })))
        .await
        .unwrap_err();
    assert_eq!(
        refused.code(),
        tonic::Code::FailedPrecondition,
        "{refused:?}"
    );
    let unknown = c
        .edit_charts(edit(Edit::Split(pb::ChartIds { ids: vec![999] })))
        .await
        .unwrap_err();
    assert_eq!(unknown.code(), tonic::Code::NotFound, "{unknown:?}");
    assert!(unknown.message().contains("999"), "{unknown:?}");
    // Repack: the merge stays.
    let repacked = c
        .edit_charts(pb::EditChartsRequest {
            scene_id: scene.scene_id.clone(),
            part_id: plate.clone(),
            edit: None,
            options: Some(pb::UvOptions {
                resolution: 256,
                padding: Some(6),
                ..Default::default()
            }),
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(repacked.resolution, 256);
    assert_eq!(repacked.charts.len(), merged.charts.len());
    let m = repacked.metrics.unwrap();
    assert_eq!((m.flipped, m.overlapping_pairs, m.mirrored), (0, 0, 0));
    let bad = c
        .edit_charts(pb::EditChartsRequest {
            scene_id: scene.scene_id.clone(),
            part_id: plate.clone(),
            edit: None,
            options: Some(pb::UvOptions {
                max_stretch: 0.5,
                ..Default::default()
            }),
        })
        .await
        .unwrap_err();
    assert_eq!(bad.code(), tonic::Code::InvalidArgument, "{bad:?}");
    assert!(bad.message().contains("max_stretch"), "{bad:?}");
    daemon.stop();
}

#[test]
fn convert_through_the_daemon_honours_no_uv() {
    let data = tempfile::tempdir().unwrap();
    let daemon = Daemon::start(data.path(), &[]);
    let out = tempfile::tempdir().unwrap();
    let file = fixture("bracket_assembly.step");
    let texcoords = |glb: &Path| {
        let (doc, _, _) = gltf::import(glb).unwrap();
        doc.meshes()
            .flat_map(|m| m.primitives().collect::<Vec<_>>())
            .filter(|p| p.get(&gltf::Semantic::TexCoords(0)).is_some())
            .count()
    };
    for (flag, expect_uv) in [(Some("--no-uv"), false), (None, true)] {
        let glb = out.path().join("out.glb");
        let mut args = vec![
            "--server",
            daemon.url.as_str(),
            "convert",
            file.to_str().unwrap(),
            "-o",
            glb.to_str().unwrap(),
        ];
        args.extend(flag);
        let o = cadmesh_tests::run(&args);
        assert!(o.status.success(), "{}", cadmesh_tests::stderr(&o));
        assert_eq!(texcoords(&glb) > 0, expect_uv, "{flag:?}");
    }
    daemon.stop();
}
