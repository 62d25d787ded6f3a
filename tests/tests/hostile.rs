//! The mutation campaign: hostile variants of real STEP files (truncated, bits flipped, entity
//! lines duplicated or deleted, references to missing entities or to themselves, absurd
//! numbers, a 1 MB name, parentheses nested 10,000 deep), an empty file, binary behind a STEP
//! header and a gzip bomb, all uploaded to a real daemon with two workers. Every case must end
//! in a result or a clear error (a status that names the file) within its budget; the daemon
//! must live on, keep its worker count, and every scene it stored must still export; and every
//! case the kernel failed or ran out of time on ends the same in a fresh daemon (a read must not
//! depend on what its worker did before). The test runs a seeded few hundred; `scripts/fuzz.sh`
//! runs thousands and prints the counts.

use cadmesh_proto::v1 as pb;
use cadmesh_tests::daemon::{upload, Daemon};
use cadmesh_tests::mutate::{self, Case};
use cadmesh_tests::process::children;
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

/// What the campaign saw: outcome → count, and the slowest case.
#[derive(Default)]
struct Tally {
    outcomes: BTreeMap<String, usize>,
    slowest: (Duration, String),
    cases: usize,
    /// Cases the kernel did not finish (its budget ran out, or its worker died), with what the
    /// daemon answered: a fresh worker must answer the same.
    unfinished: Vec<(usize, Code)>,
}

/// Runs `cases` through `daemon`, asserting the rules of the module on each.
async fn campaign(daemon: &Daemon, cases: &[Case], budget: Duration) -> Tally {
    let mut c = daemon.client().await;
    let mut tally = Tally::default();
    for (i, case) in cases.iter().enumerate() {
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
                if matches!(s.code(), Code::DeadlineExceeded | Code::Internal) {
                    tally.unfinished.push((i, s.code()));
                }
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
        children(daemon.pid()).len() <= 2,
        "{} workers",
        children(daemon.pid()).len()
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

/// The campaign daemon's import budget, seconds: a read of a file of a few hundred KB gets
/// 1/20 of it (3 s), room for a loaded CI machine while a hang still ends quickly.
const BUDGET: &str = "60";

/// Replays the cases `tally` saw the kernel fail or run out of time on, each in a fresh daemon
/// (a worker that never read anything before) with three times the budget: each must end the
/// same way, or a read depends on what its worker did before — unless the campaign ran out of
/// time on a case the fresh daemon needed at least half the campaign's share for (slow under
/// load, not different). The cases that differ, as (label, in the campaign, fresh).
async fn replayed_fresh(tally: &Tally, cases: &[Case]) -> Vec<(String, Code, Code)> {
    let mut differ = Vec::new();
    // CADMESH_HOSTILE_KEEP=DIR keeps these cases' bytes there, to reproduce one by hand.
    let keep = std::env::var_os("CADMESH_HOSTILE_KEEP").map(std::path::PathBuf::from);
    let budget: f64 = BUDGET.parse().expect("BUDGET is a number of seconds");
    for &(i, code) in &tally.unfinished {
        let case = &cases[i];
        if let Some(dir) = &keep {
            let name = format!("{i:03}-{:?}-{}", code, case.name);
            std::fs::create_dir_all(dir).unwrap();
            std::fs::write(dir.join(name), &case.data).unwrap();
        }
        let dir = tempfile::tempdir().unwrap();
        let fresh = Daemon::start(
            dir.path(),
            &["--workers", "1", "--import-time-budget", "180"],
        );
        let mut c = fresh.client().await;
        let started = Instant::now();
        let again = match upload(&mut c, &case.name, &case.data).await {
            Ok(_) => Code::Ok,
            Err(s) => s.code(),
        };
        let share = budget * (1.0 / 20.0 + case.data.len() as f64 / 1e6 / 300.0);
        let slow = code == Code::DeadlineExceeded && started.elapsed().as_secs_f64() >= share / 2.0;
        if again != code && !slow {
            differ.push((format!("{} of {}", case.label, case.name), code, again));
        }
        fresh.stop();
    }
    differ
}

async fn assert_fresh_agrees(tally: &Tally, cases: &[Case]) {
    let differ = replayed_fresh(tally, cases).await;
    println!(
        "replayed in a fresh daemon: {} cases the kernel failed or ran out of time on, {} ended differently: {differ:?}",
        tally.unfinished.len(),
        differ.len()
    );
    assert!(
        differ.is_empty(),
        "reads depend on what the worker did before: {differ:?}"
    );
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
    let leaf = std::fs::read_to_string(fixture(mutate::structures_leaf())).unwrap();
    out.extend(mutate::structures(&leaf, 10_000));
    out
}

fn daemon(dir: &std::path::Path) -> Daemon {
    Daemon::start(dir, &["--workers", "2", "--import-time-budget", BUDGET])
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
    assert_fresh_agrees(&tally, &cases).await;
    // Some variants survive (a flipped bit in a comment), most do not: both paths ran.
    assert!(tally.outcomes.get("imported").copied().unwrap_or(0) > 0);
    assert!(tally.outcomes.len() > 1, "{:?}", tally.outcomes);
}

/// Thousands of cases over the generated and the shared fixtures: `scripts/fuzz.sh` (seed and
/// count from CADMESH_FUZZ_SEED and CADMESH_FUZZ_PER_KIND).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "long: run by scripts/fuzz.sh"]
async fn fuzz_campaign() {
    let env = cadmesh_tests::env_number;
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
    assert_fresh_agrees(&tally, &cases).await;
}

/// A read that hangs (a damaged file OCCT loops on for more than 300 s, found by the campaign)
/// is stopped at its share of the default 600 s import budget: 30 s for a file this small.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_read_that_hangs_is_stopped_at_its_share_of_the_budget() {
    let files: Vec<_> = GENERATED.iter().map(|n| fixture(n)).collect();
    let case = &cases(1, 5, &files)[1];
    assert_eq!(
        (case.label.as_str(), case.name.as_str()),
        ("11 bits flipped", "bracket_assembly.step"),
        "the campaign's cases changed: pick the hanging one again"
    );
    let dir = tempfile::tempdir().unwrap();
    let d = Daemon::start(dir.path(), &["--workers", "1"]);
    let mut c = d.client().await;
    let started = Instant::now();
    let e = upload(&mut c, &case.name, &case.data).await.unwrap_err();
    let took = started.elapsed();
    assert_eq!(e.code(), Code::DeadlineExceeded, "{e:?}");
    assert!(
        e.message().contains("bracket_assembly.step") && e.message().contains("1/20"),
        "{e:?}"
    );
    assert!(took < Duration::from_secs(45), "stopped after {took:?}");
    // The pool goes on: a good file imports next.
    let good = std::fs::read(fixture("plate_with_holes.step")).unwrap();
    upload(&mut c, "plate_with_holes.step", &good)
        .await
        .unwrap();
    d.stop();
}

/// Assembly structures no CAD system writes: 10,000 levels deep (OCCT's translator recursed
/// out of the reader's stack) imports whole and exports; an assembly that contains itself
/// (OCCT recursed for ever) is refused before OCCT sees it, naming the entities.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn deep_and_cyclic_assemblies_import_or_are_refused_by_name() {
    let leaf = std::fs::read_to_string(fixture(mutate::structures_leaf())).unwrap();
    let cases = mutate::structures(&leaf, 10_000);
    let dir = tempfile::tempdir().unwrap();
    let d = Daemon::start(dir.path(), &["--workers", "2"]);
    let mut c = d.client().await;
    let nested = upload(&mut c, &cases[0].name, &cases[0].data)
        .await
        .unwrap_or_else(|e| panic!("{}: {e:?}", cases[0].label));
    let scene = nested.scene.unwrap();
    assert_eq!(scene.nodes.len(), 10_001, "{}", cases[0].label);
    for format in [pb::Format::Glb, pb::Format::Fbx] {
        let mut chunks = c
            .export(pb::ExportRequest {
                scene_id: scene.scene_id.clone(),
                format: format as i32,
                ..Default::default()
            })
            .await
            .unwrap()
            .into_inner();
        let mut bytes = 0;
        while let Some(m) = chunks.message().await.unwrap() {
            if let Some(pb::file_chunk::Body::Data(d)) = m.body {
                bytes += d.len();
            }
        }
        assert!(bytes > 10_000, "{format:?}: {bytes} bytes");
    }
    for case in &cases[1..] {
        let e = upload(&mut c, &case.name, &case.data).await.unwrap_err();
        assert_eq!(e.code(), Code::FailedPrecondition, "{}: {e:?}", case.label);
        assert!(
            e.message().contains(&case.name) && e.message().contains("cycle"),
            "{}: {e:?}",
            case.label
        );
    }
    d.stop();
}

/// An entity that refers to itself (an oriented edge whose edge is itself) sent OCCT's
/// translator recursing through its reader's whole 1 GiB stack, and the worker died after a
/// second or more — or ran out of time first, on a loaded machine. The reference is unset
/// before OCCT reads the file: the part imports as the undamaged file does (OCCT's wire
/// fixing closes the wire without the edge), with warnings that name the entity.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_entity_that_refers_to_itself_is_read_with_the_reference_unset() {
    let name = "cp1251_named_part.step";
    // Bytes: the file's names are in windows-1251.
    let good = std::fs::read(fixture(name)).unwrap();
    let edge: &[u8] = b"#140 = ORIENTED_EDGE('',*,*,#141,.F.);";
    let at = good
        .windows(edge.len())
        .position(|w| w == edge)
        .expect("the fixture changed: pick another edge");
    let mut damaged = good.clone();
    damaged[at + edge.len() - 9..at + edge.len() - 6].copy_from_slice(b"140");
    let dir = tempfile::tempdir().unwrap();
    let d = Daemon::start(dir.path(), &["--workers", "1"]);
    let mut c = d.client().await;
    let faces = |r: &pb::ImportResult| -> Vec<(u32, u32)> {
        let scene = r.scene.as_ref().unwrap();
        scene.parts.iter().map(|p| (p.faces, p.edges)).collect()
    };
    let read = upload(&mut c, name, &damaged)
        .await
        .unwrap_or_else(|e| panic!("{e:?}"));
    let warnings = &read.scene.as_ref().unwrap().warnings;
    assert!(
        warnings.iter().any(|w| w.contains(name)
            && w.contains("entity #140 (ORIENTED_EDGE) refers to itself")),
        "{warnings:?}"
    );
    let undamaged = upload(&mut c, name, &good).await.unwrap();
    assert_eq!(faces(&read), faces(&undamaged));
    d.stop();
}
