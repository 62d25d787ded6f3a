//! The real `cadmeshd` on a loopback port, for end-to-end tests.

use crate::{fixture, shared_root};
use cadmesh_proto::v1::cadmesh_client::CadmeshClient;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use tonic::transport::Channel;

/// A running daemon, killed when dropped.
pub struct Daemon {
    child: Child,
    /// `http://127.0.0.1:PORT`.
    pub url: String,
    /// Where its log goes (warnings and errors, one line each).
    pub log: PathBuf,
}

impl Daemon {
    /// Starts `cadmeshd` on a free loopback port with two workers (unless `extra` says
    /// `--workers`), `data` as its cache, and the generated (and, when present, the shared)
    /// fixtures allowed; `extra` flags last.
    pub fn start(data: &Path, extra: &[&str]) -> Daemon {
        Daemon::start_with_env(data, extra, &[])
    }

    /// [`Daemon::start`] with `env` set for the daemon and its workers.
    pub fn start_with_env(data: &Path, extra: &[&str], env: &[(&str, &str)]) -> Daemon {
        let bin = crate::cadmesh_bin().with_file_name("cadmeshd");
        let log = data.join("cadmeshd.log");
        std::fs::create_dir_all(data).expect("data dir");
        let mut allowed = vec![fixture("")];
        allowed.extend(shared_root());
        let mut command = Command::new(bin);
        command
            .args(["--listen", "127.0.0.1:0", "--data-dir"])
            .arg(data);
        if !extra.contains(&"--workers") {
            command.args(["--workers", "2"]);
        }
        for dir in &allowed {
            command.arg("--allow-dir").arg(dir);
        }
        let mut child = command
            .args(extra)
            .env("CADMESH_LOG", "warn")
            .env("NO_COLOR", "1")
            .envs(env.iter().copied())
            .stdout(Stdio::piped())
            .stderr(std::fs::File::create(&log).expect("daemon log file"))
            .spawn()
            .expect("start cadmeshd");
        let mut line = String::new();
        BufReader::new(child.stdout.take().expect("piped stdout"))
            .read_line(&mut line)
            .expect("cadmeshd's first line");
        let Some(addr) = line.trim().strip_prefix("cadmeshd listening on ") else {
            let log = std::fs::read_to_string(&log).unwrap_or_default();
            panic!("cadmeshd did not start: {line:?}\n{log}");
        };
        Daemon {
            child,
            url: format!("http://{addr}"),
            log,
        }
    }

    /// A gRPC client.
    pub async fn client(&self) -> CadmeshClient<Channel> {
        CadmeshClient::connect(self.url.clone())
            .await
            .expect("connect")
    }

    /// Its process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// The port it listens on.
    pub fn port(&self) -> u16 {
        self.url
            .rsplit(':')
            .next()
            .and_then(|p| p.parse().ok())
            .expect("a port in the URL")
    }

    /// Waits until the log has a line containing every one of `words`; returns that line.
    pub fn wait_for_log(&self, words: &[&str], limit: Duration) -> Option<String> {
        let start = Instant::now();
        while start.elapsed() < limit {
            let log = std::fs::read_to_string(&self.log).unwrap_or_default();
            if let Some(line) = log.lines().find(|l| words.iter().all(|w| l.contains(w))) {
                return Some(line.to_owned());
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        None
    }

    /// SIGTERM, then wait: the daemon finishes and flushes the cache.
    pub fn stop(mut self) {
        let pid = self.child.id().to_string();
        Command::new("kill")
            .args(["-TERM", &pid])
            .status()
            .expect("kill");
        let status = self.child.wait().expect("wait for cadmeshd");
        assert!(status.success(), "cadmeshd exited with {status}");
    }
}

impl Daemon {
    /// SIGKILL, as a crash or a power cut would: nothing is flushed.
    pub fn kill(mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Imports `data` as file `name` through `ImportUpload`: the header, then 64 KiB chunks; the
/// result, or the status the daemon answered.
pub async fn upload(
    c: &mut CadmeshClient<Channel>,
    name: &str,
    data: &[u8],
) -> Result<cadmesh_proto::v1::ImportResult, tonic::Status> {
    use cadmesh_proto::v1 as pb;
    let mut chunks = vec![pb::UploadChunk {
        body: Some(pb::upload_chunk::Body::Header(pb::UploadHeader {
            file_name: name.into(),
            size: data.len() as u64,
            ..Default::default()
        })),
    }];
    chunks.extend(data.chunks(64 * 1024).map(|d| pb::UploadChunk {
        body: Some(pb::upload_chunk::Body::Data(d.to_vec())),
    }));
    let mut events = c
        .import_upload(tokio_stream::iter(chunks))
        .await?
        .into_inner();
    while let Some(e) = events.message().await? {
        if let Some(pb::import_event::Body::Result(r)) = e.body {
            return Ok(r);
        }
    }
    Err(tonic::Status::unknown("the stream ended without a result"))
}

/// Imports `file` through `ImportPath` (or finds it in the cache): its scene, or the status the
/// daemon answered.
pub async fn import_path(
    c: &mut CadmeshClient<Channel>,
    file: &Path,
) -> Result<cadmesh_proto::v1::Scene, tonic::Status> {
    use cadmesh_proto::v1 as pb;
    let mut events = c
        .import_path(pb::ImportPathRequest {
            path: file.display().to_string(),
            codepage: String::new(),
            allow_missing_refs: false,
        })
        .await?
        .into_inner();
    while let Some(e) = events.message().await? {
        if let Some(pb::import_event::Body::Result(r)) = e.body {
            return r
                .scene
                .ok_or_else(|| tonic::Status::internal("a result without its scene"));
        }
    }
    Err(tonic::Status::unknown("the import ended without a result"))
}

/// A self-signed certificate for `localhost` and its key, written as PEM files into `dir`:
/// their paths, for `--tls-cert` and `--tls-key` (the certificate is also the client's CA).
pub fn self_signed_tls(dir: &Path) -> (PathBuf, PathBuf) {
    let cert = rcgen::generate_simple_self_signed(vec!["localhost".to_owned()])
        .expect("a self-signed certificate");
    let (cert_pem, key_pem) = (dir.join("cert.pem"), dir.join("key.pem"));
    std::fs::write(&cert_pem, cert.cert.pem()).expect("write cert.pem");
    std::fs::write(&key_pem, cert.key_pair.serialize_pem()).expect("write key.pem");
    (cert_pem, key_pem)
}
