//! The daemon's settings: flags, else environment, else the config file, else defaults.
//!
//! Every setting has the same name in all three places: `--part-time-budget`,
//! `CADMESH_PART_BUDGET`, `part_time_budget = 120` in the TOML file given by `--config`.

use clap::{Parser, Subcommand};
use serde::Deserialize;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// The cadmesh daemon: a shared cache of CAD scenes behind a gRPC API.
#[derive(Debug, Parser)]
#[command(name = "cadmeshd", version, about)]
pub struct Args {
    #[command(subcommand)]
    pub command: Option<Command>,
    /// A TOML file with any of the settings below (flags and environment win over it).
    #[arg(long, env = "CADMESH_CONFIG")]
    pub config: Option<PathBuf>,
    /// Address to listen on [default: 127.0.0.1:50551]. Anything but loopback requires TLS or
    /// a token.
    #[arg(long, env = "CADMESH_LISTEN")]
    pub listen: Option<SocketAddr>,
    /// The cache directory [default: $XDG_DATA_HOME/cadmesh].
    #[arg(long, env = "CADMESH_DATA_DIR")]
    pub data_dir: Option<PathBuf>,
    /// Directories whose files ImportPath may read (repeat, or ':'-separated in the environment).
    #[arg(long = "allow-dir", env = "CADMESH_ALLOW_DIRS", value_delimiter = ':')]
    pub allow_dirs: Vec<PathBuf>,
    /// Worker processes for OCCT work [default: one per core].
    #[arg(long, env = "CADMESH_WORKERS")]
    pub workers: Option<usize>,
    /// Resident-memory limit of each worker, e.g. 8G: a request whose worker grows past it
    /// fails with RESOURCE_EXHAUSTED and the worker is replaced [default: three quarters of
    /// the machine's (or the container's) memory shared by the workers, at least 512M].
    #[arg(long, env = "CADMESH_WORKER_MEMORY")]
    pub worker_memory_limit: Option<String>,
    /// Bearer token every call must carry ("authorization: Bearer TOKEN").
    #[arg(long, env = "CADMESH_TOKEN")]
    pub token: Option<String>,
    /// A file holding the bearer token (keeps it out of `ps` and of the config file).
    #[arg(long, env = "CADMESH_TOKEN_FILE")]
    pub token_file: Option<PathBuf>,
    /// TLS certificate chain, PEM; with --tls-key, the daemon serves TLS only.
    #[arg(long, env = "CADMESH_TLS_CERT", requires = "tls_key")]
    pub tls_cert: Option<PathBuf>,
    /// TLS private key, PEM.
    #[arg(long, env = "CADMESH_TLS_KEY", requires = "tls_cert")]
    pub tls_key: Option<PathBuf>,
    /// Largest upload accepted, e.g. 2G [default: 2G].
    #[arg(long, env = "CADMESH_MAX_UPLOAD")]
    pub max_upload_bytes: Option<String>,
    /// Size the cache is kept under, e.g. 20G; least recently used meshes, then scenes, are
    /// evicted [default: no limit].
    #[arg(long, env = "CADMESH_CACHE_LIMIT")]
    pub cache_size_limit: Option<String>,
    /// Longest one part may take to mesh, seconds [default: 120].
    #[arg(long, env = "CADMESH_PART_BUDGET")]
    pub part_time_budget: Option<f64>,
    /// Read every STEP file in one translation; by default a file of 4 MB or more is read part
    /// by part, each part in a worker, several at once, when its structure allows.
    #[arg(long, env = "CADMESH_READ_WHOLE")]
    pub read_whole: bool,
    /// Longest one STEP import may take, seconds [default: 600].
    #[arg(long, env = "CADMESH_IMPORT_BUDGET")]
    pub import_time_budget: Option<f64>,
    /// Seconds an upload may go without a chunk: a resumable upload is then discarded, a
    /// streamed one fails [default: 3600 resumable; streamed at most 120].
    #[arg(long, env = "CADMESH_UPLOAD_IDLE")]
    pub upload_idle_timeout: Option<f64>,
    /// Origins (e.g. http://localhost:5173) whose pages may call this daemon from a browser
    /// (CORS); off when none. The editor served by the daemon itself needs none.
    #[arg(
        long = "cors-origin",
        env = "CADMESH_CORS_ORIGINS",
        value_delimiter = ','
    )]
    pub cors_origins: Vec<String>,
    /// Bulk requests (exports, imports, whole-scene tessellations) admitted at once; more are
    /// refused with RESOURCE_EXHAUSTED and a retry hint [default: 2 per worker, plus 2].
    #[arg(long, env = "CADMESH_MAX_BULK")]
    pub max_bulk_requests: Option<usize>,
    /// NATS server with JetStream (e.g. nats://127.0.0.1:4222): turns on the Jobs API
    /// (SubmitJob, ListJobs, ...), the queue and the job records living there.
    #[arg(long, env = "CADMESH_NATS")]
    pub nats: Option<String>,
    /// Run queued jobs on this daemon (a farm node), as many at once as it has workers;
    /// needs --nats.
    #[arg(long, env = "CADMESH_FARM")]
    pub farm: bool,
    /// This node's name in job records [default: host name and process id].
    #[arg(long, env = "CADMESH_NODE_NAME")]
    pub node_name: Option<String>,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Serve OCCT requests on stdin/stdout (started by the daemon itself).
    #[command(hide = true)]
    Worker,
}

/// The config file: the same settings, snake_case.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    listen: Option<SocketAddr>,
    data_dir: Option<PathBuf>,
    allow_dirs: Option<Vec<PathBuf>>,
    workers: Option<usize>,
    worker_memory_limit: Option<Size>,
    token: Option<String>,
    token_file: Option<PathBuf>,
    tls_cert: Option<PathBuf>,
    tls_key: Option<PathBuf>,
    max_upload_bytes: Option<Size>,
    cache_size_limit: Option<Size>,
    part_time_budget: Option<f64>,
    read_whole: Option<bool>,
    import_time_budget: Option<f64>,
    upload_idle_timeout: Option<f64>,
    max_bulk_requests: Option<usize>,
    cors_origins: Option<Vec<String>>,
    nats: Option<String>,
    farm: Option<bool>,
    node_name: Option<String>,
}

/// A size in a config file: bytes, or a string such as "20G".
#[derive(Debug, Deserialize)]
#[serde(untagged)]
enum Size {
    Bytes(u64),
    Text(String),
}

/// A setting that cannot be used; every variant names the setting or the file.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The config file cannot be read.
    #[error("cannot read the config file {path}: {source}")]
    ReadFile {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The config file is not valid TOML for these settings (unknown keys included).
    #[error("config file {path}: {source}")]
    ParseFile {
        /// The file.
        path: PathBuf,
        /// What the TOML reader said, naming the key.
        source: Box<toml::de::Error>,
    },
    /// The token file cannot be read.
    #[error("cannot read the token file {path}: {source}")]
    ReadToken {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The token file holds no token.
    #[error("the token file {0} is empty")]
    EmptyToken(PathBuf),
    /// The token file can be read by any user, or changed by its group.
    #[error("the token file {path} is open to other users (mode {mode:03o}): `chmod 600 {path}` (or 640 for a group), then start again")]
    OpenToken {
        /// The file.
        path: PathBuf,
        /// Its permission bits.
        mode: u32,
    },
    /// A value out of range.
    #[error("{setting}: {problem}")]
    Invalid {
        /// The flag, and where else it could have come from.
        setting: String,
        /// What is wrong with the value.
        problem: String,
    },
    /// Settings that contradict each other or are incomplete.
    #[error("{0}")]
    Conflict(&'static str),
    /// A public address with neither TLS nor a token.
    #[error("refusing to listen on {0} without TLS or a token: only loopback addresses are served without either")]
    Exposed(SocketAddr),
}

/// TLS identity files.
#[derive(Debug, Clone)]
pub struct Tls {
    pub cert: PathBuf,
    pub key: PathBuf,
}

/// The settings the daemon runs with.
#[derive(Debug)]
pub struct Settings {
    pub listen: SocketAddr,
    pub data_dir: Option<PathBuf>,
    pub allow_dirs: Vec<PathBuf>,
    pub workers: Option<usize>,
    pub worker_memory_limit: Option<u64>,
    pub token: Option<String>,
    pub tls: Option<Tls>,
    pub max_upload_bytes: u64,
    pub cache_size_limit: Option<u64>,
    pub part_time_budget: Duration,
    pub read_whole: bool,
    pub import_time_budget: Duration,
    pub upload_idle_timeout: Duration,
    pub max_bulk_requests: usize,
    pub cors_origins: Vec<String>,
    pub nats: Option<String>,
    pub farm: bool,
    pub node_name: String,
}

impl Settings {
    /// Flags and environment (`args`) over the config file over the defaults.
    pub fn resolve(args: Args) -> Result<Settings, ConfigError> {
        let file = match &args.config {
            Some(path) => read_file(path)?,
            None => File::default(),
        };
        let origin = |flag: &str| match &args.config {
            Some(path) => format!(
                "--{flag} (or {} in {})",
                flag.replace('-', "_"),
                path.display()
            ),
            None => format!("--{flag}"),
        };
        let invalid = |flag: &str, problem: String| ConfigError::Invalid {
            setting: origin(flag),
            problem,
        };
        let size = |arg: Option<String>, file: Option<Size>, flag: &str| match (arg, file) {
            (Some(text), _) | (None, Some(Size::Text(text))) => {
                parse_size(&text).map(Some).map_err(|e| invalid(flag, e))
            }
            (None, Some(Size::Bytes(n))) => Ok(Some(n)),
            (None, None) => Ok(None),
        };
        let seconds = |value: Option<f64>, default: f64, flag: &str| {
            let secs = value.unwrap_or(default);
            if secs > 0.0 && secs.is_finite() {
                Ok(Duration::from_secs_f64(secs))
            } else {
                Err(invalid(
                    flag,
                    format!("must be a positive number of seconds, got {secs}"),
                ))
            }
        };
        let token = match (
            args.token.or(file.token),
            args.token_file.or(file.token_file),
        ) {
            (Some(_), Some(_)) => {
                return Err(ConfigError::Conflict(
                    "give the token or a token file, not both",
                ))
            }
            (Some(token), None) => Some(token),
            (None, Some(path)) => Some(read_token(&path)?),
            (None, None) => None,
        };
        let tls = match (
            args.tls_cert.or(file.tls_cert),
            args.tls_key.or(file.tls_key),
        ) {
            (Some(cert), Some(key)) => Some(Tls { cert, key }),
            (None, None) => None,
            _ => {
                return Err(ConfigError::Conflict(
                    "TLS needs both a certificate (tls_cert) and a key (tls_key)",
                ))
            }
        };
        let settings = Settings {
            listen: args
                .listen
                .or(file.listen)
                .unwrap_or_else(|| SocketAddr::from(([127, 0, 0, 1], 50551))),
            data_dir: args.data_dir.or(file.data_dir),
            allow_dirs: if args.allow_dirs.is_empty() {
                file.allow_dirs.unwrap_or_default()
            } else {
                args.allow_dirs
            },
            workers: args.workers.or(file.workers),
            worker_memory_limit: size(
                args.worker_memory_limit,
                file.worker_memory_limit,
                "worker-memory-limit",
            )?,
            token,
            tls,
            max_upload_bytes: size(
                args.max_upload_bytes,
                file.max_upload_bytes,
                "max-upload-bytes",
            )?
            .unwrap_or(2 << 30),
            cache_size_limit: size(
                args.cache_size_limit,
                file.cache_size_limit,
                "cache-size-limit",
            )?,
            read_whole: args.read_whole || file.read_whole.unwrap_or(false),
            part_time_budget: seconds(
                args.part_time_budget.or(file.part_time_budget),
                120.0,
                "part-time-budget",
            )?,
            import_time_budget: seconds(
                args.import_time_budget.or(file.import_time_budget),
                600.0,
                "import-time-budget",
            )?,
            upload_idle_timeout: seconds(
                args.upload_idle_timeout.or(file.upload_idle_timeout),
                3600.0,
                "upload-idle-timeout",
            )?,
            // Each admitted export holds its scene's meshes and file in memory while it runs;
            // a few per worker keep the workers busy without piling memory up.
            max_bulk_requests: args
                .max_bulk_requests
                .or(file.max_bulk_requests)
                .unwrap_or_else(|| 2 * args.workers.or(file.workers).unwrap_or_else(cores) + 2),
            cors_origins: Vec::new(),
            nats: args.nats.clone().or(file.nats),
            farm: args.farm || file.farm.unwrap_or(false),
            node_name: args
                .node_name
                .clone()
                .or(file.node_name)
                .unwrap_or_else(default_node_name),
        };
        let mut settings = settings;
        settings.cors_origins = if args.cors_origins.is_empty() {
            file.cors_origins.unwrap_or_default()
        } else {
            args.cors_origins
        };
        if settings.farm && settings.nats.is_none() {
            return Err(ConfigError::Conflict(
                "--farm takes jobs from a queue: give --nats nats://HOST:4222 too",
            ));
        }
        if settings.max_bulk_requests == 0 {
            return Err(invalid("max-bulk-requests", "must be at least 1".into()));
        }
        if settings.workers == Some(0) {
            return Err(invalid("workers", "must be at least 1".into()));
        }
        if !settings.listen.ip().is_loopback() && settings.token.is_none() && settings.tls.is_none()
        {
            return Err(ConfigError::Exposed(settings.listen));
        }
        Ok(settings)
    }
}

fn read_file(path: &Path) -> Result<File, ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::ReadFile {
        path: path.to_owned(),
        source,
    })?;
    toml::from_str(&text).map_err(|source| ConfigError::ParseFile {
        path: path.to_owned(),
        source: Box::new(source),
    })
}

fn read_token(path: &Path) -> Result<String, ConfigError> {
    use std::os::unix::fs::PermissionsExt;
    let unreadable = |source| ConfigError::ReadToken {
        path: path.to_owned(),
        source,
    };
    // A secret anyone can read is no secret (ssh refuses such keys for the same reason). A
    // group may read it: Kubernetes gives a secret's files to the pod's fsGroup.
    let mode = std::fs::metadata(path)
        .map_err(unreadable)?
        .permissions()
        .mode()
        & 0o777;
    if mode & 0o027 != 0 {
        return Err(ConfigError::OpenToken {
            path: path.to_owned(),
            mode,
        });
    }
    let text = std::fs::read_to_string(path).map_err(unreadable)?;
    let token = text.trim();
    if token.is_empty() {
        return Err(ConfigError::EmptyToken(path.to_owned()));
    }
    Ok(token.to_owned())
}

/// "1048576", "512M", "20G", "1.5T" (binary multiples; a trailing "B" or "iB" is allowed).
fn parse_size(text: &str) -> Result<u64, String> {
    let t = text.trim();
    let t = t
        .strip_suffix("iB")
        .or_else(|| t.strip_suffix('B'))
        .unwrap_or(t);
    let (number, scale) = match t.char_indices().last() {
        Some((i, c)) if c.is_ascii_alphabetic() => {
            let scale = match c.to_ascii_uppercase() {
                'K' => 1u64 << 10,
                'M' => 1 << 20,
                'G' => 1 << 30,
                'T' => 1 << 40,
                _ => return Err(format!("unknown size unit in '{text}' (use K, M, G or T)")),
            };
            (&t[..i], scale)
        }
        _ => (t, 1),
    };
    let value: f64 = number
        .trim()
        .parse()
        .map_err(|_| format!("'{text}' is not a size (e.g. 512M, 20G)"))?;
    if !(value > 0.0 && value.is_finite()) {
        return Err(format!("'{text}' must be a positive size"));
    }
    Ok((value * scale as f64) as u64)
}

fn cores() -> usize {
    std::thread::available_parallelism().map_or(2, |n| n.get())
}

/// The host name and process id: unique among the nodes of one farm.
fn default_node_name() -> String {
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|h| h.trim().to_owned())
        .unwrap_or_else(|_| "node".to_owned());
    format!("{host}-{}", std::process::id())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(extra: &[&str]) -> Args {
        Args::try_parse_from(std::iter::once("cadmeshd").chain(extra.iter().copied())).unwrap()
    }

    #[test]
    fn sizes_read_as_people_write_them() {
        assert_eq!(parse_size("1048576"), Ok(1 << 20));
        assert_eq!(parse_size("512M"), Ok(512 << 20));
        assert_eq!(parse_size("20GB"), Ok(20 << 30));
        assert_eq!(parse_size("1.5 GiB"), Ok(3 << 29));
        assert!(parse_size("12X").is_err());
        assert!(parse_size("-1G").is_err());
        assert!(parse_size("lots").is_err());
    }

    #[test]
    fn flags_win_over_the_file_and_the_file_over_defaults() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("cadmeshd.toml");
        std::fs::write(
            &path,
            "listen = \"127.0.0.1:6000\"\nworkers = 3\ncache_size_limit = \"2G\"\npart_time_budget = 30\n",
        )
        .unwrap();
        let config = path.to_str().unwrap();
        let s = Settings::resolve(args(&["--config", config, "--workers", "5"])).unwrap();
        assert_eq!(s.listen.port(), 6000);
        assert_eq!(s.workers, Some(5));
        assert_eq!(s.cache_size_limit, Some(2 << 30));
        assert_eq!(s.part_time_budget, Duration::from_secs(30));
        assert_eq!(s.import_time_budget, Duration::from_secs(600));
        assert_eq!(s.max_upload_bytes, 2 << 30);
        assert!(!s.read_whole);
        std::fs::write(&path, "read_whole = true\n").unwrap();
        let s = Settings::resolve(args(&["--config", config])).unwrap();
        assert!(s.read_whole);
    }

    #[test]
    fn bad_settings_name_what_is_wrong() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("cadmeshd.toml");
        std::fs::write(&path, "wokers = 3\n").unwrap();
        let e = Settings::resolve(args(&["--config", path.to_str().unwrap()]))
            .unwrap_err()
            .to_string();
        assert!(e.contains("wokers") && e.contains("cadmeshd.toml"), "{e}");
        std::fs::write(&path, "part_time_budget = -1\n").unwrap();
        let e = Settings::resolve(args(&["--config", path.to_str().unwrap()]))
            .unwrap_err()
            .to_string();
        assert!(e.contains("part_time_budget") && e.contains("-1"), "{e}");
        let e = Settings::resolve(args(&["--listen", "0.0.0.0:50551"]))
            .unwrap_err()
            .to_string();
        assert!(e.contains("without TLS or a token"), "{e}");
        assert!(Settings::resolve(args(&["--listen", "0.0.0.0:50551", "--token", "t"])).is_ok());
    }

    proptest::proptest! {
        /// Any text as a config file: settings or an error naming the file, never a panic.
        #[test]
        fn any_config_text_reads_or_is_refused(text in "[a-z_ =\\[\\]\"0-9.,GMT\n-]{0,200}") {
            let dir = tempfile::tempdir().unwrap();
            let path = dir.path().join("cadmeshd.toml");
            std::fs::write(&path, &text).unwrap();
            if let Err(e) = read_file(&path) {
                proptest::prop_assert!(e.to_string().contains("cadmeshd.toml"), "{e}");
            }
        }

        /// Sizes as written read back as their bytes; anything else is an error, not a panic.
        #[test]
        fn sizes_read_back(n in 1u64..4096, unit in 0usize..5, junk in ".{0,12}") {
            let (suffix, scale) = [("", 1u64), ("K", 1 << 10), ("M", 1 << 20), ("G", 1 << 30), ("T", 1 << 40)][unit];
            proptest::prop_assert_eq!(parse_size(&format!("{n}{suffix}")), Ok(n * scale));
            let _ = parse_size(&junk);
        }
    }
}
