//! The RPCs the browser editor (and any client without client streaming) builds on, against the
//! real daemon: resumable uploads, browsing the allowed directories, watching a scene change,
//! and the page served on the gRPC port.

use cadmesh_proto::v1 as pb;
use cadmesh_proto::v1::cadmesh_client::CadmeshClient;
use cadmesh_tests::daemon::Daemon;
use cadmesh_tests::fixture;
use sha2::{Digest, Sha256};
use std::io::{Read, Write};
use std::time::Duration;
use tonic::transport::Channel;
use tonic::Code;

const CHUNK: usize = 32 << 10;

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

async fn begin(
    c: &mut CadmeshClient<Channel>,
    name: &str,
    size: usize,
    resume: &str,
) -> Result<pb::UploadState, tonic::Status> {
    c.begin_upload(pb::BeginUploadRequest {
        file_name: name.to_owned(),
        size: size as u64,
        codepage: String::new(),
        resume_id: resume.to_owned(),
    })
    .await
    .map(|r| r.into_inner())
}

async fn put(
    c: &mut CadmeshClient<Channel>,
    id: &str,
    offset: usize,
    data: &[u8],
) -> Result<pb::UploadState, tonic::Status> {
    c.put_chunk(pb::PutChunkRequest {
        upload_id: id.to_owned(),
        offset: offset as u64,
        data: data.to_vec(),
    })
    .await
    .map(|r| r.into_inner())
}

/// Finishes upload `id`; the import's result (or the first error).
async fn finish(
    c: &mut CadmeshClient<Channel>,
    id: &str,
    sha256: &str,
) -> Result<pb::ImportResult, tonic::Status> {
    let mut events = c
        .finish_upload(pb::FinishUploadRequest {
            upload_id: id.to_owned(),
            sha256: sha256.to_owned(),
            allow_missing_refs: false,
        })
        .await?
        .into_inner();
    while let Some(e) = events.message().await? {
        if let Some(pb::import_event::Body::Result(r)) = e.body {
            return Ok(r);
        }
    }
    panic!("the import ended without a result");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_upload_resumes_after_an_interruption_and_a_restart() {
    let dir = tempfile::tempdir().unwrap();
    let bytes = std::fs::read(fixture("bracket_assembly.step")).unwrap();
    let digest = hex(&Sha256::digest(&bytes));
    let name = "bracket_assembly.step";

    let daemon = Daemon::start(dir.path(), &[]);
    let mut c = daemon.client().await;
    let state = begin(&mut c, name, bytes.len(), "").await.unwrap();
    assert_eq!((state.received, state.size), (0, bytes.len() as u64));
    let id = state.upload_id.clone();
    let s = put(&mut c, &id, 0, &bytes[..CHUNK]).await.unwrap();
    assert_eq!(s.received, CHUNK as u64);
    // A chunk at the wrong offset (a client that lost track) is refused, naming the offset.
    let wrong = put(&mut c, &id, 2 * CHUNK, &bytes[2 * CHUNK..3 * CHUNK])
        .await
        .unwrap_err();
    assert_eq!(wrong.code(), Code::FailedPrecondition, "{wrong:?}");
    assert!(wrong.message().contains(&CHUNK.to_string()), "{wrong:?}");
    // The connection goes; the daemon restarts.
    drop(c);
    daemon.stop();

    let daemon = Daemon::start(dir.path(), &[]);
    let mut c = daemon.client().await;
    let resumed = begin(&mut c, name, bytes.len(), &id).await.unwrap();
    assert_eq!(resumed.upload_id, id, "the same upload goes on");
    assert_eq!(
        resumed.received, CHUNK as u64,
        "what arrived before is kept"
    );
    let mut at = resumed.received as usize;
    while at < bytes.len() {
        let end = (at + CHUNK).min(bytes.len());
        at = put(&mut c, &id, at, &bytes[at..end])
            .await
            .unwrap()
            .received as usize;
    }
    let imported = finish(&mut c, &id, &digest).await.unwrap();
    let scene = imported.scene.expect("a scene");
    assert_eq!(scene.parts.len(), 4, "fixtures/README.md: 4 prototypes");
    assert_eq!(scene.source_name, name);
    // The finished upload is gone: resuming it starts afresh.
    let again = begin(&mut c, name, bytes.len(), &id).await.unwrap();
    assert_ne!(again.upload_id, id);
    assert_eq!(again.received, 0);
    daemon.stop();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_corrupted_or_oversized_upload_is_refused_and_the_cache_keeps_its_scenes() {
    let dir = tempfile::tempdir().unwrap();
    let bytes = std::fs::read(fixture("bracket_assembly.step")).unwrap();
    let daemon = Daemon::start(dir.path(), &["--max-upload-bytes", "1M"]);
    let mut c = daemon.client().await;

    // One byte flipped on the way: the hash says so, DATA_LOSS, nothing imported.
    let id = begin(&mut c, "bracket.step", bytes.len(), "")
        .await
        .unwrap()
        .upload_id;
    let mut damaged = bytes.clone();
    damaged[1000] ^= 0x20;
    put(&mut c, &id, 0, &damaged).await.unwrap();
    let e = finish(&mut c, &id, &hex(&Sha256::digest(&bytes)))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::DataLoss, "{e:?}");
    assert!(
        e.message().contains("bracket.step"),
        "names the file: {e:?}"
    );
    let listed = c
        .list_scenes(pb::ListScenesRequest {})
        .await
        .unwrap()
        .into_inner();
    assert!(listed.scenes.is_empty(), "nothing was imported");
    // The discarded upload cannot be finished again.
    let gone = finish(&mut c, &id, "00").await.unwrap_err();
    assert_eq!(gone.code(), Code::NotFound, "{gone:?}");

    // Over the daemon's limit: refused before a byte is sent.
    let big = begin(&mut c, "huge.step", 2 << 20, "").await.unwrap_err();
    assert_eq!(big.code(), Code::ResourceExhausted, "{big:?}");
    assert!(big.message().contains("huge.step"), "{big:?}");
    // More bytes than announced.
    let id = begin(&mut c, "short.step", 10, "").await.unwrap().upload_id;
    let over = put(&mut c, &id, 0, &bytes[..11]).await.unwrap_err();
    assert_eq!(over.code(), Code::InvalidArgument, "{over:?}");
    // A file that is not STEP: the import's error names it.
    let junk = b"not a STEP file at all\n";
    let id = begin(&mut c, "notes.step", junk.len(), "")
        .await
        .unwrap()
        .upload_id;
    put(&mut c, &id, 0, junk).await.unwrap();
    let e = finish(&mut c, &id, &hex(&Sha256::digest(junk)))
        .await
        .unwrap_err();
    // As for ImportPath: the file is readable, its content cannot be imported.
    assert_eq!(e.code(), Code::FailedPrecondition, "{e:?}");
    assert!(e.message().contains("notes.step"), "{e:?}");
    daemon.stop();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn browsing_shows_only_what_the_allowed_directories_hold() {
    let dir = tempfile::tempdir().unwrap();
    let allowed = dir.path().join("allowed");
    let secret = dir.path().join("secret");
    std::fs::create_dir_all(allowed.join("sub")).unwrap();
    std::fs::create_dir_all(&secret).unwrap();
    std::fs::copy(
        fixture("bracket_assembly.step"),
        allowed.join("bracket.step"),
    )
    .unwrap();
    std::fs::write(allowed.join("readme.txt"), "not CAD").unwrap();
    std::fs::write(secret.join("private.step"), "ISO-10303-21;").unwrap();
    std::os::unix::fs::symlink(&secret, allowed.join("escape")).unwrap();
    std::os::unix::fs::symlink(secret.join("private.step"), allowed.join("linked.step")).unwrap();
    let allowed_arg = allowed.display().to_string();
    let daemon = Daemon::start(&dir.path().join("data"), &["--allow-dir", &allowed_arg]);
    let mut c = daemon.client().await;
    let browser = c.clone();
    let browse = move |path: String| {
        let mut c = browser.clone();
        async move {
            c.browse_files(pb::BrowseFilesRequest { path })
                .await
                .map(|r| r.into_inner())
        }
    };

    let roots = browse(String::new()).await.unwrap();
    let canonical = allowed.canonicalize().unwrap().display().to_string();
    assert!(
        roots
            .entries
            .iter()
            .any(|e| e.path == canonical && e.is_dir),
        "{roots:?}"
    );
    let listing = browse(canonical.clone()).await.unwrap();
    let names: Vec<&str> = listing.entries.iter().map(|e| e.name.as_str()).collect();
    assert!(
        names.contains(&"bracket.step") && names.contains(&"sub"),
        "{names:?}"
    );
    assert!(
        !names.contains(&"readme.txt"),
        "only CAD files and folders: {names:?}"
    );
    assert!(
        !names.contains(&"escape") && !names.contains(&"linked.step"),
        "links out of the allowed directory are not shown: {names:?}"
    );
    let file = listing
        .entries
        .iter()
        .find(|e| e.name == "bracket.step")
        .unwrap();
    assert_eq!(
        file.size,
        std::fs::metadata(allowed.join("bracket.step"))
            .unwrap()
            .len()
    );
    assert!(file.modified > 0);

    // Outside, through `..`, through a link, or a path that does not exist outside: denied
    // alike (the answer does not tell what exists out there).
    for path in [
        secret.display().to_string(),
        format!("{canonical}/../secret"),
        format!("{canonical}/escape"),
        "/etc".to_owned(),
        "/no/such/dir".to_owned(),
    ] {
        let e = browse(path.clone()).await.unwrap_err();
        assert_eq!(e.code(), Code::PermissionDenied, "{path}: {e:?}");
    }
    let e = c
        .import_path(pb::ImportPathRequest {
            path: format!("{canonical}/linked.step"),
            codepage: String::new(),
            allow_missing_refs: false,
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::PermissionDenied, "{e:?}");
    // Inside but missing: NOT_FOUND, naming it.
    let e = browse(format!("{canonical}/nothing-here"))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound, "{e:?}");
    assert!(e.message().contains("nothing-here"), "{e:?}");
    daemon.stop();
}

async fn import(c: &mut CadmeshClient<Channel>, file: &str) -> pb::Scene {
    let mut events = c
        .import_path(pb::ImportPathRequest {
            path: fixture(file).display().to_string(),
            codepage: String::new(),
            allow_missing_refs: false,
        })
        .await
        .unwrap()
        .into_inner();
    while let Some(e) = events.message().await.unwrap() {
        if let Some(pb::import_event::Body::Result(r)) = e.body {
            return r.scene.expect("a scene");
        }
    }
    panic!("no import result");
}

/// Re-tessellates one part as client `who`.
async fn tessellate_part(c: &mut CadmeshClient<Channel>, who: &str, scene: &str, part: &str) {
    let mut request = tonic::Request::new(pb::TessellateRequest {
        scene_id: scene.to_owned(),
        selector: Some(pb::Selector {
            kind: Some(pb::selector::Kind::Parts(pb::PartIds {
                ids: vec![part.to_owned()],
            })),
        }),
        params: Some(pb::TessellationParams {
            chord: Some(pb::tessellation_params::Chord::Relative(0.0007)),
            angular_tolerance: 15.0,
            min_edge_length: 0.0,
            ..Default::default()
        }),
        uv: None,
        part_triangles: 0,
    });
    request
        .metadata_mut()
        .insert("x-cadmesh-client", who.parse().unwrap());
    let mut events = c.tessellate(request).await.unwrap().into_inner();
    while events.message().await.unwrap().is_some() {}
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_watcher_hears_of_another_clients_change_and_of_the_scene_going() {
    let dir = tempfile::tempdir().unwrap();
    let daemon = Daemon::start(dir.path(), &[]);
    let mut c = daemon.client().await;
    let scene = import(&mut c, "bracket_assembly.step").await;
    let part = &scene.parts[0];

    let missing = c
        .watch_scene(pb::SceneRef {
            scene_id: "no-such-scene".into(),
        })
        .await
        .unwrap_err();
    assert_eq!(missing.code(), Code::NotFound, "{missing:?}");

    let mut watch = c
        .watch_scene(pb::SceneRef {
            scene_id: scene.scene_id.clone(),
        })
        .await
        .unwrap()
        .into_inner();
    let mut other = daemon.client().await;
    tessellate_part(&mut other, "artist-2", &scene.scene_id, &part.part_id).await;
    let event = tokio::time::timeout(Duration::from_secs(30), watch.message())
        .await
        .expect("an event within 30 s")
        .unwrap()
        .expect("the stream is open");
    assert_eq!(event.by_client, "artist-2");
    let Some(pb::scene_event::Body::PartsChanged(changed)) = event.body else {
        panic!("parts changed: {event:?}");
    };
    assert_eq!(changed.parts.len(), 1, "only the part that changed");
    assert_eq!(changed.parts[0].part_id, part.part_id);
    assert_ne!(changed.parts[0].revision, part.revision, "a new revision");
    assert!(changed.parts[0].triangles > 0);

    other
        .delete_scene(pb::SceneRef {
            scene_id: scene.scene_id.clone(),
        })
        .await
        .unwrap();
    let event = tokio::time::timeout(Duration::from_secs(30), watch.message())
        .await
        .expect("an event within 30 s")
        .unwrap()
        .expect("the stream is open");
    assert!(
        matches!(event.body, Some(pb::scene_event::Body::Deleted(true))),
        "{event:?}"
    );
    let end = tokio::time::timeout(Duration::from_secs(10), watch.message())
        .await
        .expect("the stream ends");
    assert!(matches!(end, Ok(None)), "{end:?}");
    daemon.stop();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_cli_prints_a_watched_scenes_changes_as_json_lines() {
    use std::io::BufRead;
    let dir = tempfile::tempdir().unwrap();
    let daemon = Daemon::start(dir.path(), &[]);
    let mut c = daemon.client().await;
    let scene = import(&mut c, "bracket_assembly.step").await;
    let part = &scene.parts[1];
    let mut watcher = std::process::Command::new(cadmesh_tests::cadmesh_bin())
        .args(["--server", &daemon.url, "watch", &scene.scene_id, "--json"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut said = String::new();
    std::io::BufReader::new(watcher.stderr.take().unwrap())
        .read_line(&mut said)
        .unwrap();
    assert!(said.contains("watching scene"), "{said}");
    tessellate_part(&mut c, "artist-3", &scene.scene_id, &part.part_id).await;
    c.delete_scene(pb::SceneRef {
        scene_id: scene.scene_id.clone(),
    })
    .await
    .unwrap();
    let output = tokio::task::spawn_blocking(move || watcher.wait_with_output())
        .await
        .unwrap()
        .unwrap();
    assert!(output.status.success(), "{output:?}");
    let lines: Vec<serde_json::Value> = output
        .stdout
        .lines()
        .map(|l| serde_json::from_str(&l.unwrap()).unwrap())
        .collect();
    assert_eq!(lines.len(), 2, "{lines:?}");
    assert_eq!(lines[0]["event"], "parts_changed");
    assert_eq!(lines[0]["by_client"], "artist-3");
    assert_eq!(lines[0]["parts"][0]["id"], part.part_id.as_str());
    assert!(lines[0]["parts"][0]["triangles"].as_u64().unwrap() > 0);
    assert_eq!(lines[1]["event"], "deleted");
    daemon.stop();
}

/// One HTTP/1.1 GET on the daemon's port: status line and body.
fn http_get(port: u16, path: &str) -> (String, Vec<u8>) {
    let mut s = std::net::TcpStream::connect(("127.0.0.1", port)).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    write!(
        s,
        "GET {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n"
    )
    .unwrap();
    let mut response = Vec::new();
    s.read_to_end(&mut response).unwrap();
    let split = response
        .windows(4)
        .position(|w| w == b"\r\n\r\n")
        .expect("a header");
    let head = String::from_utf8_lossy(&response[..split]).into_owned();
    (head, response[split + 4..].to_vec())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_daemon_serves_the_editor_beside_grpc_on_one_port() {
    let dir = tempfile::tempdir().unwrap();
    let daemon = Daemon::start(dir.path(), &[]);
    let (head, body) = http_get(daemon.port(), "/");
    assert!(head.starts_with("HTTP/1.1 200"), "{head}");
    assert!(
        head.to_ascii_lowercase()
            .contains("content-type: text/html"),
        "{head}"
    );
    assert!(String::from_utf8_lossy(&body).contains("<title>cadmesh</title>"));
    let (head, body) = http_get(daemon.port(), "/app.js");
    assert!(head.starts_with("HTTP/1.1 200"), "{head}");
    assert!(head.to_ascii_lowercase().contains("javascript"), "{head}");
    assert!(
        body.len() > 100_000,
        "the bundled editor: {} bytes",
        body.len()
    );
    let (head, _) = http_get(daemon.port(), "/../../etc/passwd");
    assert!(
        head.starts_with("HTTP/1.1 404") || head.starts_with("HTTP/1.1 400"),
        "{head}"
    );
    // gRPC on the same port still answers.
    let mut c = daemon.client().await;
    c.list_scenes(pb::ListScenesRequest {}).await.unwrap();
    daemon.stop();
}
