//! The mutation campaign: hostile variants of real STEP files (truncated, bits flipped, entity
//! lines duplicated or deleted, references to missing entities or to themselves, absurd
//! numbers, a 1 MB name, parentheses nested 10,000 deep), an empty file, binary behind a STEP
//! header and a gzip bomb, all uploaded to a real daemon with two workers. Every case must end
//! in a result or a clear error (a status that names the file) within its budget; the daemon
//! must live on, keep its worker count, and every scene it stored must still export. The test
//! runs a seeded few hundred; `scripts/fuzz.sh` runs thousands and prints the counts.

use cadmesh_proto::v1 as pb;
use cadmesh_tests::daemon::{upload, Daemon};
use cadmesh_tests::mutate::{self, Case};
use cadmesh_tests::{fixture, shared_root};
use std::collections::BTreeMap;
use std::time::{Duration, Instant};
use tonic::Code;

const GENERATED: [&str; 5] = [
    "bracket_assembly.step",
    "plate_with_holes.step",
    "filleted_block.step",
    "cross_drilled_pin.step",
    "cp1251_named_part.step",
];

/// The daemon's worker processes (its children).
fn workers_of(pid: u32) -> usize {
    std::fs::read_to_string(format!("/proc/{pid}/task/{pid}/children"))
        .map(|s| s.split_whitespace().count())
        .unwrap_or(0)
}

/// What the campaign saw: outcome → count, and the slowest case.
#[derive(Default)]
struct Tally {
    outcomes: BTreeMap<String, usize>,
    slowest: (Duration, String),
    cases: usize,
}

/// Runs `cases` through `daemon`, asserting the rules of the module on each.
async fn campaign(daemon: &Daemon, cases: &[Case], budget: Duration) -> Tally {
    let mut c = daemon.client().await;
    let mut tally = Tally::default();
    for case in cases {
        let started = Instant::now();
        let outcome = tokio::time::timeout(budget, upload(&mut c, &case.name, &case.data)).await;
        let took = started.elapsed();
        let what = format!("{} of {}", case.label, case.name);
        let key = match outcome {
            Err(_) => panic!("{what}: no answer within {budget:?}"),
            Ok(Ok(_)) => "imported".to_owned(),
            Ok(Err(s)) => {
                assert!(
                    matches!(
                        s.code(),
                        Code::InvalidArgument
                            | Code::FailedPrecondition
                            | Code::DeadlineExceeded
                            | Code::ResourceExhausted
                            | Code::Internal
                    ),
                    "{what}: {s:?} (the daemon or its transport broke?)"
                );
                assert!(
                    s.message().contains(&case.name),
                    "{what}: the message does not name the file: {}",
                    s.message()
                );
                format!("{:?}", s.code())
            }
        };
        *tally.outcomes.entry(key).or_default() += 1;
        if took > tally.slowest.0 {
            tally.slowest = (took, what);
        }
        tally.cases += 1;
    }
    // The daemon lives on, with no more workers than it was given, and its cache is whole:
    // every scene it stored exports.
    assert!(
        workers_of(daemon.pid()) <= 2,
        "{} workers",
        workers_of(daemon.pid())
    );
    let scenes = c
        .list_scenes(pb::ListScenesRequest {})
        .await
        .expect("the daemon answers after the campaign")
        .into_inner()
        .scenes;
    for s in &scenes {
        // A scene whose every part is damaged beyond meshing is refused as such, naming it.
        let mut refused = |e: tonic::Status| {
            assert!(
                e.code() == Code::FailedPrecondition && e.message().contains(&s.source_name),
                "export of {}: {e:?}",
                s.source_name
            );
            *tally
                .outcomes
                .entry("stored, not meshable".into())
                .or_default() += 1;
        };
        let mut chunks = match c
            .export(pb::ExportRequest {
                scene_id: s.scene_id.clone(),
                format: pb::Format::Glb as i32,
                ..Default::default()
            })
            .await
        {
            Ok(r) => r.into_inner(),
            Err(e) => {
                refused(e);
                continue;
            }
        };
        let mut bytes = 0;
        loop {
            match chunks.message().await {
                Ok(Some(m)) => {
                    if let Some(pb::file_chunk::Body::Data(d)) = m.body {
                        bytes += d.len();
                    }
                }
                Ok(None) => break,
                Err(e) => {
                    refused(e);
                    bytes = usize::MAX;
                    break;
                }
            }
        }
        assert!(bytes > 0, "{}", s.source_name);
    }
    tally
}

fn print(tally: &Tally, seed: u64) {
    let outcomes: Vec<String> = tally
        .outcomes
        .iter()
        .map(|(k, n)| format!("{k} {n}"))
        .collect();
    println!(
        "mutation campaign (seed {seed}): {} cases: {}; slowest {:.2} s ({}); the daemon lived on",
        tally.cases,
        outcomes.join(", "),
        tally.slowest.0.as_secs_f64(),
        tally.slowest.1
    );
}

fn cases(seed: u64, per_kind: usize, files: &[std::path::PathBuf]) -> Vec<Case> {
    let mut rng = fastrand::Rng::with_seed(seed);
    let mut out = Vec::new();
    for f in files {
        let data = std::fs::read(f).unwrap();
        let name = f.file_name().unwrap().to_string_lossy().into_owned();
        out.extend(mutate::mutations(&mut rng, &name, &data, per_kind));
    }
    out.extend(mutate::specials(200 << 20));
    out
}

fn daemon(dir: &std::path::Path) -> Daemon {
    Daemon::start(dir, &["--workers", "2", "--import-time-budget", "20"])
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn hostile_files_end_in_a_result_or_a_clear_error_and_the_daemon_lives_on() {
    let seed = 1;
    let files: Vec<_> = GENERATED.iter().map(|n| fixture(n)).collect();
    let cases = cases(seed, 5, &files);
    assert!(cases.len() >= 150, "{} cases", cases.len());
    let dir = tempfile::tempdir().unwrap();
    let d = daemon(dir.path());
    let tally = campaign(&d, &cases, Duration::from_secs(60)).await;
    print(&tally, seed);
    // Some variants survive (a flipped bit in a comment), most do not: both paths ran.
    assert!(tally.outcomes.get("imported").copied().unwrap_or(0) > 0);
    assert!(tally.outcomes.len() > 1, "{:?}", tally.outcomes);
}

/// Thousands of cases over the generated and the shared fixtures: `scripts/fuzz.sh` (seed and
/// count from CADMESH_FUZZ_SEED and CADMESH_FUZZ_PER_KIND).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "long: run by scripts/fuzz.sh"]
async fn fuzz_campaign() {
    let env = |k: &str, default: u64| {
        std::env::var(k)
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(default)
    };
    let seed = env("CADMESH_FUZZ_SEED", 1);
    let per_kind = env("CADMESH_FUZZ_PER_KIND", 20) as usize;
    let mut files: Vec<_> = GENERATED.iter().map(|n| fixture(n)).collect();
    if let Some(root) = shared_root() {
        for dir in ["parts", "assemblies"] {
            let mut more: Vec<_> = std::fs::read_dir(root.join(dir))
                .unwrap()
                .map(|e| e.unwrap().path())
                .filter(|p| std::fs::metadata(p).is_ok_and(|m| m.len() < 4 << 20))
                .collect();
            more.sort();
            files.extend(more);
        }
    }
    let cases = cases(seed, per_kind, &files);
    let dir = tempfile::tempdir().unwrap();
    let d = daemon(dir.path());
    let tally = campaign(&d, &cases, Duration::from_secs(120)).await;
    print(&tally, seed);
}
