//! A real `nats-server` (Debian's, installed by scripts/setup.sh) with JetStream on a free
//! loopback port and a temporary store, for the farm's tests.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// A running nats-server, killed when dropped.
pub struct Nats {
    child: Option<Child>,
    port: u16,
    store: PathBuf,
    log: PathBuf,
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

impl Nats {
    /// Starts nats-server with JetStream, its store under `dir`.
    pub fn start(dir: &Path) -> Nats {
        let mut nats = Nats {
            child: None,
            port: free_port(),
            store: dir.join("jetstream"),
            log: dir.join("nats-server.log"),
        };
        // The free port can be taken between `free_port` and nats-server's bind (tests run in
        // parallel and their daemons bind port 0): then it exits, and another port is tried.
        for _ in 0..5 {
            if nats.spawn() {
                return nats;
            }
            nats.port = free_port();
        }
        panic!(
            "nats-server did not start: {}",
            std::fs::read_to_string(&nats.log).unwrap_or_default()
        );
    }

    /// Starts nats-server on `self.port` and waits until it says it is ready and answers;
    /// false when it exited first (its port taken).
    fn spawn(&mut self) -> bool {
        let bin = ["/usr/sbin/nats-server", "/usr/bin/nats-server"]
            .into_iter()
            .find(|p| Path::new(p).exists())
            .expect("nats-server is installed (scripts/setup.sh installs Debian's)");
        let child = Command::new(bin)
            .args([
                "-js",
                "-a",
                "127.0.0.1",
                "-p",
                &self.port.to_string(),
                "-sd",
            ])
            .arg(&self.store)
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&self.log).expect("nats log"))
            .spawn()
            .expect("start nats-server");
        let child = self.child.insert(child);
        let started = Instant::now();
        loop {
            if let Ok(Some(_)) = child.try_wait() {
                self.child = None;
                return false;
            }
            // Something answering on the port is not enough: it may be another process that
            // took the port; nats-server's own log says when it listens.
            let ready =
                std::fs::read_to_string(&self.log).is_ok_and(|log| log.contains("Server is ready"));
            if ready && std::net::TcpStream::connect(("127.0.0.1", self.port)).is_ok() {
                return true;
            }
            assert!(
                started.elapsed() < Duration::from_secs(20),
                "nats-server did not start: {}",
                std::fs::read_to_string(&self.log).unwrap_or_default()
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// `nats://127.0.0.1:PORT`.
    pub fn url(&self) -> String {
        format!("nats://127.0.0.1:{}", self.port)
    }

    /// Kills it (SIGKILL) and starts it again on the same port and store.
    pub fn restart(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
        assert!(
            self.spawn(),
            "nats-server did not start again on port {}: {}",
            self.port,
            std::fs::read_to_string(&self.log).unwrap_or_default()
        );
    }
}

impl Drop for Nats {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}
