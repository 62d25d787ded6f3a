//! OCCT in worker processes: the same results as in-process, and a worker that crashes, is
//! killed or overruns its budget fails only its own request.

use cadmesh_engine::engine::{Engine, Limits};
use cadmesh_engine::import::ImportOptions;
use cadmesh_engine::kernel::{Kernel, KernelError, KernelMeshParams};
use cadmesh_engine::progress::Progress;
use cadmesh_engine::store::Store;
use cadmesh_occt::OcctKernel;
use cadmesh_tests::{cadmesh_bin, fixture};
use cadmesh_workers::{WorkerCommand, WorkerPool};
use std::sync::Arc;
use std::time::{Duration, Instant};

fn pool(size: usize) -> WorkerPool {
    WorkerPool::new(
        WorkerCommand {
            program: cadmesh_bin(),
            args: vec!["worker".into()],
        },
        size,
    )
}

#[test]
fn workers_give_the_same_scene_and_meshes_as_in_process() {
    let file = fixture("bracket_assembly.step");
    let run = |kernel: Arc<dyn Kernel>| {
        let data = tempfile::tempdir().unwrap();
        let e = Engine::new(kernel, Store::open(data.path()).unwrap(), Limits::default());
        let imported = e
            .import_file(&file, &ImportOptions::default(), &Progress::silent())
            .unwrap();
        let (meshes, report) = e
            .meshes(&imported.scene, &Progress::silent(), &|_, _, _| {})
            .unwrap();
        assert!(report.failures.is_empty(), "{:?}", report.failures);
        let meshes: Vec<_> = meshes.into_iter().map(|m| (*m.unwrap()).clone()).collect();
        (imported.scene, meshes)
    };
    let (scene_a, meshes_a) = run(Arc::new(OcctKernel::default()));
    let (mut scene_b, meshes_b) = run(Arc::new(pool(2)));
    // When each was imported is not what is compared, nor why each read the file whole (the
    // pool could read it by parts, but it is small).
    scene_b.imported_at = scene_a.imported_at;
    assert!(
        scene_b.reader.starts_with("whole file: smaller than"),
        "{}",
        scene_b.reader
    );
    scene_b.reader = scene_a.reader.clone();
    assert_eq!(scene_a, scene_b);
    assert_eq!(meshes_a, meshes_b);
}

/// A B-rep and parameters that keep BRepMesh busy for seconds: the filleted block at a chord
/// of 0.05 µm.
fn slow_job() -> (Vec<u8>, KernelMeshParams) {
    let data = std::fs::read(fixture("filleted_block.step")).unwrap();
    let doc = OcctKernel::default()
        .read_step(&data, "filleted_block.step", &[], &Progress::silent())
        .unwrap();
    let params = KernelMeshParams {
        deflection: 0.00005,
        angle: 0.01,
        min_size: 0.0,
        max_edge: 0.0,
        planar_minimal: false,
        parallel: false,
        measure: false,
        refine_faces: false,
    };
    (doc.prototypes[0].brep.clone(), params)
}

fn quick_job_works(p: &WorkerPool) {
    let data = std::fs::read(fixture("plate_with_holes.step")).unwrap();
    let doc = p
        .read_step(&data, "plate_with_holes.step", &[], &Progress::silent())
        .expect("the next request succeeds");
    assert_eq!(doc.prototypes.len(), 1);
}

/// The parts of bracket_assembly.step as the split import gives them to the kernel.
fn part_documents() -> Vec<Vec<u8>> {
    use cadmesh_engine::part21::{self, index::Index};
    let data = std::fs::read(fixture("bracket_assembly.step")).unwrap();
    let index = Index::scan(&data).unwrap();
    let parts = part21::parts(&data, &index).unwrap();
    assert!(parts.len() >= 3, "{} parts", parts.len());
    parts
        .iter()
        .map(|p| part21::document(&data, &index, p))
        .collect()
}

#[test]
fn the_parts_of_one_file_share_a_worker_which_yields_its_place_to_other_requests() {
    let documents = part_documents();
    let p = pool(1);
    let mut reader = p.part_reader();
    for (k, document) in documents.iter().enumerate() {
        let doc = reader
            .read(document, &format!("part {k}"), &Progress::silent())
            .unwrap();
        assert!(!doc.prototypes.is_empty(), "part {k}");
    }
    assert_eq!(
        p.workers_started(),
        1,
        "one process reads the parts of a file"
    );
    // The pool is full with the reader's worker parked: another request takes its place
    // rather than waiting for the reader to end, and the reader goes on in a new worker.
    let (brep, mut params) = slow_job();
    params.deflection = 0.5;
    params.angle = 0.5;
    let mesh = p.tessellate(&brep, &params, &Progress::silent()).unwrap();
    assert!(!mesh.faces.is_empty());
    assert_eq!(p.workers_started(), 2);
    reader
        .read(&documents[0], "part 0 again", &Progress::silent())
        .unwrap();
    assert_eq!(p.workers_started(), 3);
    drop(reader);
    // A whole file never goes to a worker that read anything before.
    quick_job_works(&p);
    assert_eq!(p.workers_started(), 4);
}

#[test]
fn a_part_that_fails_is_not_followed_by_another_in_its_worker() {
    let documents = part_documents();
    let p = pool(1);
    let mut reader = p.part_reader();
    reader
        .read(&documents[0], "part 0", &Progress::silent())
        .unwrap();
    let broken = b"ISO-10303-21;\nHEADER;\nENDSEC;\nDATA;\n#1=FOO(;\nENDSEC;\nEND-ISO-10303-21;\n";
    assert!(reader
        .read(broken, "broken part", &Progress::silent())
        .is_err());
    reader
        .read(&documents[1], "part 1", &Progress::silent())
        .unwrap();
    assert_eq!(
        p.workers_started(),
        2,
        "the part after a failed one is read by a fresh worker"
    );
}

#[test]
fn a_killed_worker_fails_its_request_and_is_replaced() {
    let p = pool(1);
    let (brep, params) = slow_job();
    let busy = p.clone();
    let job = std::thread::spawn(move || busy.tessellate(&brep, &params, &Progress::silent()));
    let started = Instant::now();
    let pid = loop {
        if let Some(&pid) = p.busy_pids().first() {
            break pid;
        }
        assert!(
            started.elapsed() < Duration::from_secs(20),
            "the worker never got busy"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    std::thread::sleep(Duration::from_millis(300));
    let killed = std::process::Command::new("kill")
        .args(["-9", &pid.to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    match job.join().unwrap() {
        Err(KernelError::Crashed(msg)) => assert!(
            msg.contains("worker process") && msg.contains("signal 9"),
            "{msg}"
        ),
        other => panic!("expected a failure, got {:?}", other.map(|m| m.faces.len())),
    }
    quick_job_works(&p);
}

#[test]
fn a_worker_over_its_budget_is_stopped_and_the_pool_goes_on() {
    let p = pool(1);
    let (brep, params) = slow_job();
    let progress = Progress::silent().child(Some(Duration::from_millis(300)));
    let started = Instant::now();
    let result = p.tessellate(&brep, &params, &progress);
    assert!(
        matches!(result, Err(KernelError::TimedOut)),
        "{:?}",
        result.map(|m| m.faces.len())
    );
    assert!(
        started.elapsed() < Duration::from_secs(10),
        "stopped within the grace period"
    );
    quick_job_works(&p);
}

#[test]
fn a_cancelled_request_is_abandoned_at_once() {
    let p = pool(1);
    let (brep, params) = slow_job();
    let progress = Progress::silent();
    let cancel = progress.clone();
    std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(300));
        cancel.cancel();
    });
    let result = p.tessellate(&brep, &params, &progress);
    assert!(
        matches!(result, Err(KernelError::Cancelled)),
        "{:?}",
        result.map(|m| m.faces.len())
    );
    quick_job_works(&p);
}
