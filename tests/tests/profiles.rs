//! Export profiles: a scene's export options saved by name in the cache and reused by the CLI
//! (`convert --profile`, embedded and through the daemon) and by any client of the daemon
//! (`ExportRequest.profile`); a profile goes with its scene, and conflicts are refused by name.

use cadmesh_proto::v1 as pb;
use cadmesh_proto::v1::cadmesh_client::CadmeshClient;
use cadmesh_tests::daemon::Daemon;
use cadmesh_tests::{convert_report, fixture, path, run, stderr};
use serde_json::Value;
use std::path::Path;
use tonic::transport::Channel;
use tonic::Code;

/// `cadmesh [--server URL] --data-dir DATA ARGS`, its JSON report.
fn json(server: Option<&str>, data: &Path, args: &[&str]) -> Value {
    let mut all = Vec::new();
    if let Some(url) = server {
        all.extend(["--server", url]);
    } else {
        all.extend(["--data-dir", path(data)]);
    }
    all.extend_from_slice(args);
    let o = run(&all);
    assert!(o.status.success(), "{all:?}: {}", stderr(&o));
    serde_json::from_slice(&o.stdout).unwrap_or(Value::Null)
}

/// What a conversion's report says its export did, without the timings.
fn exported(report: &Value) -> (Value, Value) {
    let e = &report["export"];
    (e["lod_triangles"].clone(), e["structure"].clone())
}

#[test]
fn a_saved_profile_exports_as_its_flags_do_and_goes_with_its_scene() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path();
    let step = fixture("bracket_assembly.step");
    let scene = json(None, data, &["import", path(&step), "--json"])["scene_id"]
        .as_str()
        .unwrap()
        .to_owned();
    let flags = ["--lods", "3", "--merge", "by-material"];
    let mut save = vec!["profile", "save", &scene, "game ready"];
    save.extend(flags);
    json(None, data, &save);
    let listed = json(None, data, &["profile", "list", &scene, "--json"]);
    let profiles = listed["profiles"].as_array().unwrap();
    assert_eq!(profiles.len(), 1, "{listed}");
    assert_eq!(profiles[0]["name"], "game ready");
    assert_eq!(profiles[0]["options"]["merge"], "by-material");
    assert_eq!(
        profiles[0]["options"]["levels"].as_array().unwrap().len(),
        2
    );

    // The profile's file is the flags' file.
    let by_flags = convert_report(data, &step, &tmp.path().join("flags.glb"), &flags);
    let by_name = tmp.path().join("named.glb");
    let named = convert_report(data, &step, &by_name, &["--profile", "game ready"]);
    assert_eq!(exported(&named), exported(&by_flags), "{named}");
    assert!(named["export"]["structure"].is_object(), "{named}");
    let bytes = |p: &Path| std::fs::read(p).unwrap();
    assert_eq!(bytes(&by_name), bytes(&tmp.path().join("flags.glb")));

    // Another file can use it as SCENE/NAME.
    let other = fixture("enclosures.step");
    let named_elsewhere = format!("{scene}/game ready");
    let r = convert_report(
        data,
        &other,
        &tmp.path().join("other.glb"),
        &["--profile", &named_elsewhere],
    );
    assert_eq!(r["export"]["lod_triangles"].as_array().unwrap().len(), 3);

    // Refused by name: a flag beside it, an unknown name (the known ones listed), a bad name.
    let refused = |args: &[&str], code: i32, words: &[&str]| {
        let mut all = vec!["--data-dir", path(data)];
        all.extend_from_slice(args);
        let o = run(&all);
        assert_eq!(o.status.code(), Some(code), "{args:?}: {}", stderr(&o));
        let err = stderr(&o);
        for w in words {
            assert!(err.contains(w), "{args:?}: '{w}' not in {err}");
        }
    };
    let out = tmp.path().join("refused.glb");
    let convert = ["convert", path(&step), "-o", path(&out)];
    let mut beside = convert.to_vec();
    beside.extend(["--profile", "game ready", "--lods", "2"]);
    refused(&beside, 2, &["--profile", "--lods"]);
    let mut unknown = convert.to_vec();
    unknown.extend(["--profile", "mobile"]);
    refused(&unknown, 3, &["mobile", "game ready"]);
    refused(
        &["profile", "save", &scene, "a/b", "--lods", "2"],
        2,
        &["a/b"],
    );
    refused(
        &["profile", "save", "0000", "x", "--lods", "2"],
        3,
        &["0000"],
    );
    assert!(!out.exists());

    // Deleted, it is gone; and a deleted scene takes its profiles with it.
    json(
        None,
        data,
        &["profile", "save", &scene, "second", "--flatten"],
    );
    json(None, data, &["profile", "delete", &scene, "second"]);
    let listed = json(None, data, &["profile", "list", &scene, "--json"]);
    assert_eq!(listed["profiles"].as_array().unwrap().len(), 1, "{listed}");
    refused(&["profile", "delete", &scene, "second"], 3, &["second"]);
}

async fn export(
    c: &mut CadmeshClient<Channel>,
    request: pb::ExportRequest,
) -> Result<(pb::FileHeader, Vec<u8>), tonic::Status> {
    let mut chunks = c.export(request).await?.into_inner();
    let (mut header, mut bytes) = (None, Vec::new());
    while let Some(chunk) = chunks.message().await? {
        match chunk.body {
            Some(pb::file_chunk::Body::Header(h)) => header = Some(h),
            Some(pb::file_chunk::Body::Data(d)) => bytes.extend(d),
            _ => {}
        }
    }
    Ok((header.expect("a header"), bytes))
}

#[tokio::test(flavor = "multi_thread")]
async fn the_daemon_exports_by_profile_for_every_client() {
    let tmp = tempfile::tempdir().unwrap();
    let daemon = Daemon::start(&tmp.path().join("daemon"), &[]);
    let mut c = daemon.client().await;
    let step = fixture("bracket_assembly.step");
    let url = daemon.url.clone();
    let scene = json(Some(&url), tmp.path(), &["import", path(&step), "--json"])["scene_id"]
        .as_str()
        .unwrap()
        .to_owned();
    let profile = pb::ExportProfile {
        name: "unreal".into(),
        options: Some(pb::ExportOptions {
            lods: 2,
            structure: Some(pb::StructureOptions {
                merge: pb::MergeMode::All as i32,
                ..Default::default()
            }),
            ..Default::default()
        }),
    };
    let saved = c
        .save_export_profile(pb::SaveExportProfileRequest {
            scene_id: scene.clone(),
            profile: Some(profile.clone()),
        })
        .await
        .unwrap()
        .into_inner();
    // Echoed as stored: two doubling levels come back as their factor.
    let options = saved.options.as_ref().unwrap();
    assert_eq!((saved.name.as_str(), options.lods), ("unreal", 2));
    assert_eq!(options.lod_factors, [2.0]);
    assert_eq!(
        options.structure,
        profile.options.as_ref().unwrap().structure
    );

    // Export by name gives what the options give.
    let request = |profile: &str, lods: u32| pb::ExportRequest {
        scene_id: scene.clone(),
        format: pb::Format::Glb as i32,
        profile: profile.to_owned(),
        lods,
        ..Default::default()
    };
    let (header, bytes) = export(&mut c, request("unreal", 0)).await.unwrap();
    assert_eq!(header.lod_triangles.len(), 2, "{header:?}");
    assert_eq!(
        header.structure.as_ref().unwrap().meshes_after,
        1,
        "{header:?}"
    );
    let mut direct = request("", 2);
    direct.structure = profile.options.as_ref().unwrap().structure;
    let (_, direct_bytes) = export(&mut c, direct).await.unwrap();
    assert_eq!(bytes, direct_bytes);

    // The CLI through the daemon reads the same profile.
    let out = tmp.path().join("remote.glb");
    let r = json(
        Some(&url),
        tmp.path(),
        &[
            "convert",
            path(&step),
            "-o",
            path(&out),
            "--profile",
            "unreal",
            "--json",
        ],
    );
    assert_eq!(r["export"]["structure"]["meshes"][1], 1, "{r}");

    // Refusals with precise codes, each naming what is wrong.
    let code = |e: tonic::Status, c: Code, word: &str| {
        assert_eq!(e.code(), c, "{e:?}");
        assert!(
            e.message().contains(word),
            "'{word}' not in {}",
            e.message()
        );
    };
    code(
        export(&mut c, request("unreal", 3)).await.unwrap_err(),
        Code::InvalidArgument,
        "unreal",
    );
    code(
        export(&mut c, request("mobile", 0)).await.unwrap_err(),
        Code::NotFound,
        "unreal",
    );
    let bad = |name: &str, scene: &str| pb::SaveExportProfileRequest {
        scene_id: scene.to_owned(),
        profile: Some(pb::ExportProfile {
            name: name.to_owned(),
            options: profile.options.clone(),
        }),
    };
    code(
        c.save_export_profile(bad("", &scene)).await.unwrap_err(),
        Code::InvalidArgument,
        "profile name",
    );
    code(
        c.save_export_profile(bad("x", "nope")).await.unwrap_err(),
        Code::NotFound,
        "nope",
    );
    let mut too_many_levels = bad("deep", &scene);
    too_many_levels
        .profile
        .as_mut()
        .unwrap()
        .options
        .as_mut()
        .unwrap()
        .lods = 12;
    code(
        c.save_export_profile(too_many_levels).await.unwrap_err(),
        Code::InvalidArgument,
        "lods",
    );

    // A deleted scene's profiles go with it.
    c.delete_scene(pb::SceneRef {
        scene_id: scene.clone(),
    })
    .await
    .unwrap();
    code(
        c.list_export_profiles(pb::SceneRef {
            scene_id: scene.clone(),
        })
        .await
        .unwrap_err(),
        Code::NotFound,
        &scene,
    );
    daemon.stop();
}
