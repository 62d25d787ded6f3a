//! Hostile clients (issue 9): ways out of the allowed directories that `..` and symbolic links
//! do not cover (hard links, names the API cannot carry), the token file's permissions and the
//! token kept out of the log, TLS below 1.2, oversized messages, a thousand streams on one
//! connection, connections and uploads that go quiet. Each gets a precise answer and the
//! daemon goes on serving everyone else.

use cadmesh_proto::v1 as pb;
use cadmesh_proto::v1::cadmesh_client::CadmeshClient;
use cadmesh_tests::daemon::{import_path, Daemon};
use cadmesh_tests::{fixture, run, stderr};
use std::os::unix::fs::PermissionsExt;
use std::time::{Duration, Instant};
use tokio_stream::StreamExt;
use tonic::transport::Channel;
use tonic::Code;

/// Begins a resumable upload of `size` bytes named `name`; its id.
async fn begin_upload(c: &mut CadmeshClient<Channel>, name: &str, size: u64) -> String {
    c.begin_upload(pb::BeginUploadRequest {
        file_name: name.into(),
        size,
        codepage: String::new(),
        resume_id: String::new(),
    })
    .await
    .unwrap()
    .into_inner()
    .upload_id
}

/// The daemon still answers another client, promptly.
async fn still_serves(daemon: &Daemon, after: &str) {
    let mut other = daemon.client().await;
    let listed = tokio::time::timeout(
        Duration::from_secs(10),
        other.list_scenes(pb::ListScenesRequest {}),
    )
    .await;
    assert!(
        matches!(listed, Ok(Ok(_))),
        "after {after}, another client is not served: {listed:?}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn hard_links_and_names_the_api_cannot_carry_are_no_way_out() {
    let dir = tempfile::tempdir().unwrap();
    let allowed = dir.path().join("allowed");
    let secret = dir.path().join("secret");
    std::fs::create_dir_all(&allowed).unwrap();
    std::fs::create_dir_all(&secret).unwrap();
    std::fs::copy(
        fixture("bracket_assembly.step"),
        secret.join("private.step"),
    )
    .unwrap();
    std::fs::copy(fixture("bracket_assembly.step"), allowed.join("own.step")).unwrap();
    // Someone with a shell on the machine links a private file into the shared directory.
    std::fs::hard_link(secret.join("private.step"), allowed.join("linked.step")).unwrap();
    // A Latin-1 name, as an old Windows share may hold.
    let odd: &std::ffi::OsStr = std::os::unix::ffi::OsStrExt::from_bytes(b"caf\xe9.step");
    std::fs::copy(fixture("bracket_assembly.step"), allowed.join(odd)).unwrap();
    let allowed_arg = allowed.display().to_string();
    let daemon = Daemon::start(&dir.path().join("data"), &["--allow-dir", &allowed_arg]);
    let mut c = daemon.client().await;
    let canonical = allowed.canonicalize().unwrap();

    let e = import_path(&mut c, &canonical.join("linked.step"))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::PermissionDenied, "{e:?}");
    assert!(
        e.message().contains("linked.step") && e.message().contains("hard link"),
        "{e:?}"
    );
    let listing = c
        .browse_files(pb::BrowseFilesRequest {
            path: canonical.display().to_string(),
        })
        .await
        .unwrap()
        .into_inner();
    let names: Vec<&str> = listing.entries.iter().map(|e| e.name.as_str()).collect();
    // The Latin-1 name cannot be asked for in UTF-8, so it is not offered; the link is not
    // offered either; the file that is the directory's own is.
    assert_eq!(names, ["own.step"], "{listing:?}");
    let scene = import_path(&mut c, &canonical.join("own.step"))
        .await
        .unwrap();
    assert!(!scene.parts.is_empty());
    still_serves(&daemon, "a hard link and a Latin-1 name").await;
    daemon.stop();
}

#[test]
fn the_token_file_must_be_private_and_the_token_never_reaches_the_log() {
    let dir = tempfile::tempdir().unwrap();
    let token = dir.path().join("token");
    let secret = "b3a9f0c2d41e4d7a9c55e1f0a8b2c3d4";
    std::fs::write(&token, format!("{secret}\n")).unwrap();
    std::fs::set_permissions(&token, std::fs::Permissions::from_mode(0o644)).unwrap();
    let data = dir.path().join("data");
    let bin = cadmesh_tests::cadmesh_bin().with_file_name("cadmeshd");
    let refused = std::process::Command::new(&bin)
        .args(["--listen", "127.0.0.1:0", "--data-dir"])
        .arg(&data)
        .arg("--token-file")
        .arg(&token)
        .output()
        .unwrap();
    let err = stderr(&refused);
    assert!(!refused.status.success(), "{err}");
    assert!(
        err.contains(&token.display().to_string()) && err.contains("chmod 600"),
        "{err}"
    );

    std::fs::set_permissions(&token, std::fs::Permissions::from_mode(0o600)).unwrap();
    let t = token.to_str().unwrap();
    let daemon = Daemon::start_with_env(&data, &["--token-file", t], &[("CADMESH_LOG", "debug")]);
    let url = daemon.url.clone();
    let ok = run(&["--server", &url, "--token", secret, "scenes", "--json"]);
    assert!(ok.status.success(), "{}", stderr(&ok));
    let wrong = "wrong-token-7f3e";
    let o = run(&["--server", &url, "--token", wrong, "scenes"]);
    assert!(stderr(&o).contains("bearer token"), "{}", stderr(&o));
    let log_path = daemon.log.clone();
    daemon.stop();
    let log = std::fs::read_to_string(log_path).unwrap();
    assert!(log.contains("request"), "the debug log was written: {log}");
    assert!(
        !log.contains(secret) && !log.contains(wrong),
        "a token reached the log"
    );
}

#[test]
fn tls_older_than_1_2_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let (cert_pem, key_pem) = cadmesh_tests::daemon::self_signed_tls(dir.path());
    let (c, k) = (cert_pem.to_str().unwrap(), key_pem.to_str().unwrap());
    let daemon = Daemon::start(&dir.path().join("data"), &["--tls-cert", c, "--tls-key", k]);
    // Python's ssl (OpenSSL) as the client: security level 0 so that it will offer TLS 1.0
    // and 1.1 at all; the refusal must then come from the daemon, as an alert.
    let script = r#"
import socket, ssl, sys
port, ca = int(sys.argv[1]), sys.argv[2]
def hello(highest):
    ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT)
    ctx.load_verify_locations(ca)
    ctx.set_ciphers("DEFAULT:@SECLEVEL=0")
    ctx.minimum_version = ssl.TLSVersion.TLSv1
    ctx.maximum_version = highest
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
            with ctx.wrap_socket(s, server_hostname="localhost") as t:
                return t.version()
    except ssl.SSLError as e:
        return "refused: " + e.reason
for v in (ssl.TLSVersion.TLSv1, ssl.TLSVersion.TLSv1_1, ssl.TLSVersion.TLSv1_2):
    print(v.name, hello(v))
"#;
    let out = std::process::Command::new("python3")
        .args(["-c", script, &daemon.port().to_string(), c])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(out.status.success(), "{text}{}", stderr(&out));
    let line = |v: &str| {
        text.lines()
            .find(|l| l.starts_with(&format!("{v} ")))
            .unwrap_or_default()
            .to_owned()
    };
    for old in ["TLSv1", "TLSv1_1"] {
        let l = line(old);
        assert!(
            // An alert is the server's answer (rustls says handshake_failure); a refusal by
            // the client itself would name no alert.
            l.contains("refused") && l.contains("_ALERT_"),
            "{old}: the daemon itself must refuse: {text}"
        );
    }
    assert_eq!(line("TLSv1_2"), "TLSv1_2 TLSv1.2", "{text}");
    daemon.stop();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn oversized_messages_and_a_thousand_streams_leave_the_daemon_serving() {
    let dir = tempfile::tempdir().unwrap();
    let daemon = Daemon::start(dir.path(), &[]);
    let mut c = daemon.client().await;
    let scene = import_path(&mut c, &fixture("bracket_assembly.step"))
        .await
        .unwrap();

    // A message over the 8 MiB limit is refused unread.
    let id = begin_upload(&mut c, "big.step", 16 << 20).await;
    let e = c
        .put_chunk(pb::PutChunkRequest {
            upload_id: id,
            offset: 0,
            data: vec![b'x'; 9 << 20],
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::OutOfRange, "{e:?}");
    assert!(e.message().contains("too large"), "{e:?}");
    still_serves(&daemon, "an oversized message").await;

    // A thousand watch streams on one connection: the daemon lets 256 at a time in (the rest
    // wait in the client), and another connection is served meanwhile.
    let opened = std::sync::Arc::new(std::sync::atomic::AtomicUsize::new(0));
    let mut watchers = Vec::new();
    for _ in 0..1000 {
        let mut w = c.clone();
        let (opened, scene_id) = (opened.clone(), scene.scene_id.clone());
        watchers.push(tokio::spawn(async move {
            let events = w
                .watch_scene(pb::SceneRef { scene_id })
                .await
                .expect("a watch opens or waits");
            opened.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
            // Held open until the test lets go.
            std::future::pending::<()>().await;
            drop(events);
        }));
    }
    let start = Instant::now();
    while opened.load(std::sync::atomic::Ordering::SeqCst) < 256
        && start.elapsed() < Duration::from_secs(30)
    {
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    tokio::time::sleep(Duration::from_millis(500)).await;
    let held = opened.load(std::sync::atomic::Ordering::SeqCst);
    // (hyper's own default would be 200.)
    assert_eq!(held, 256, "streams open on one connection");
    still_serves(&daemon, "a thousand streams on one connection").await;
    for w in watchers {
        w.abort();
    }
    drop(c);
    still_serves(&daemon, "the streams went").await;
    daemon.stop();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn quiet_connections_and_stalled_uploads_are_let_go() {
    let dir = tempfile::tempdir().unwrap();
    let daemon = Daemon::start(dir.path(), &["--upload-idle-timeout", "2"]);
    let port = daemon.port();
    // A connection that never says a word, and one that stops in the middle of its headers.
    let quiet = |greeting: &'static [u8]| {
        std::thread::spawn(move || {
            use std::io::{Read, Write};
            let mut s = std::net::TcpStream::connect(("127.0.0.1", port)).unwrap();
            s.write_all(greeting).unwrap();
            s.set_read_timeout(Some(Duration::from_secs(90))).unwrap();
            let start = Instant::now();
            let mut buf = [0u8; 4096];
            loop {
                match s.read(&mut buf) {
                    Ok(0) => return Ok(start.elapsed()),
                    Ok(_) => continue,
                    Err(e) => return Err(e.kind()),
                }
            }
        })
    };
    let silent = quiet(b"");
    let half = quiet(b"GET / HTTP/1.1\r\nHost: localhost\r\n");

    let mut c = daemon.client().await;
    // A streamed upload that sends its header and then nothing.
    let header = pb::UploadChunk {
        body: Some(pb::upload_chunk::Body::Header(pb::UploadHeader {
            file_name: "stalled.step".into(),
            size: 1 << 20,
            ..Default::default()
        })),
    };
    let chunks = tokio_stream::iter([header]).chain(tokio_stream::pending());
    let start = Instant::now();
    let e = c.import_upload(chunks).await.unwrap_err();
    assert_eq!(e.code(), Code::DeadlineExceeded, "{e:?}");
    assert!(e.message().contains("abandoned"), "{e:?}");
    assert!(
        start.elapsed() < Duration::from_secs(30),
        "{:?}",
        start.elapsed()
    );

    // A resumable upload left half done is discarded once idle.
    let id = begin_upload(&mut c, "left.step", 100).await;
    c.put_chunk(pb::PutChunkRequest {
        upload_id: id.clone(),
        offset: 0,
        data: vec![b'x'; 10],
    })
    .await
    .unwrap();
    let parts = || {
        std::fs::read_dir(dir.path().join("uploads"))
            .map(|d| d.count())
            .unwrap_or(0)
    };
    assert!(parts() > 0, "the half upload is on disk");
    tokio::time::sleep(Duration::from_secs(5)).await;
    let gone = c
        .put_chunk(pb::PutChunkRequest {
            upload_id: id,
            offset: 10,
            data: vec![b'x'; 10],
        })
        .await
        .unwrap_err();
    assert_eq!(gone.code(), Code::NotFound, "{gone:?}");
    assert_eq!(parts(), 0, "its files went too");

    for (what, quiet) in [("silent", silent), ("half a request", half)] {
        let closed = quiet.join().unwrap();
        assert!(
            matches!(closed, Ok(t) if t < Duration::from_secs(60)),
            "a {what} connection is closed by the daemon: {closed:?}"
        );
    }
    still_serves(&daemon, "quiet connections and stalled uploads").await;
    daemon.stop();
}
