//! What reading a STEP file part by part would give (issue 15), measured: per file, the Rust
//! index of its records and its parts (`cadmesh_engine::part21`), OCCT's read of the whole file
//! in one worker process, and the same parts read one document each, largest first, by 1 and
//! by 2 worker processes at once. Nothing is stored; `scripts/bench-split.sh` runs it.
//!
//! Usage: split_read CADMESH_BINARY STEP...

use cadmesh_engine::kernel::Kernel;
use cadmesh_engine::part21::{self, Index};
use cadmesh_engine::progress::Progress;
use cadmesh_engine::source::StepSource;
use cadmesh_workers::{WorkerCommand, WorkerPool};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let Some((program, files)) = args[1..].split_first() else {
        eprintln!("usage: split_read CADMESH_BINARY STEP...");
        std::process::exit(2);
    };
    let command = WorkerCommand {
        program: PathBuf::from(program),
        args: vec!["worker".to_owned()],
    };
    println!("| file | index (Rust) | parts | whole file, 1 worker | parts, 1 worker | parts, 2 workers | 2 workers vs whole |");
    println!("|---|---|---|---|---|---|---|");
    for file in files {
        if let Err(e) = bench(&command, Path::new(file)) {
            println!("| {file} | {e} | | | | | |");
        }
    }
}

fn bench(command: &WorkerCommand, path: &Path) -> Result<(), String> {
    let source = StepSource::read(path).map_err(|e| e.to_string())?;
    let name = source.name.clone();
    let started = Instant::now();
    let index = Index::scan(&source.data).map_err(|e| e.to_string())?;
    let scanned = started.elapsed().as_secs_f64();
    let parts = part21::parts(&source.data, &index).map_err(|e| format!("not split: {e}"))?;
    let found = started.elapsed().as_secs_f64() - scanned;
    let mut documents: Vec<Vec<u8>> = parts
        .iter()
        .map(|p| part21::document(&source.data, &index, p))
        .collect();
    let indexed = started.elapsed().as_secs_f64();
    eprintln!(
        "{name}: {} records ({} in the parts' documents), {} MB: scan {scanned:.2} s, parts {found:.2} s, documents {:.2} s",
        index.records.len(),
        parts.iter().map(|p| p.records.len()).sum::<usize>(),
        source.data.len() >> 20,
        indexed - scanned - found
    );
    documents.sort_by_key(|d| std::cmp::Reverse(d.len()));

    let whole = {
        let pool = WorkerPool::new(command.clone(), 1);
        warm_up(&pool, &documents, &name)?;
        let started = Instant::now();
        let doc = pool
            .read_step(&source.data, &name, &[], &Progress::silent())
            .map_err(|e| e.to_string())?;
        eprintln!("{name}: whole file, kernel phases {:?}", doc.phases);
        started.elapsed().as_secs_f64()
    };
    let split = |workers: usize| -> Result<f64, String> {
        let pool = WorkerPool::new(command.clone(), workers);
        warm_up(&pool, &documents, &name)?;
        let next = AtomicUsize::new(0);
        let phases = std::sync::Mutex::new(std::collections::BTreeMap::<String, f64>::new());
        let started = Instant::now();
        let failures: Vec<String> = std::thread::scope(|s| {
            let threads: Vec<_> = (0..workers)
                .map(|_| {
                    s.spawn(|| {
                        let mut failed = Vec::new();
                        while let Some(d) = documents.get(next.fetch_add(1, Ordering::Relaxed)) {
                            match pool.read_step(d, &name, &[], &Progress::silent()) {
                                Ok(doc) => {
                                    let mut sum = phases.lock().unwrap();
                                    for (phase, s) in doc.phases {
                                        *sum.entry(phase).or_default() += s;
                                    }
                                }
                                Err(e) => failed.push(e.to_string()),
                            }
                        }
                        failed
                    })
                })
                .collect();
            threads
                .into_iter()
                .flat_map(|t| t.join().unwrap_or_default())
                .collect()
        });
        eprintln!(
            "{name}: parts in {workers} workers, kernel phases summed {:?}",
            phases.lock().unwrap()
        );
        match failures.first() {
            Some(e) => Err(format!("{} parts failed: {e}", failures.len())),
            None => Ok(started.elapsed().as_secs_f64()),
        }
    };
    let (one, two) = (split(1)?, split(2)?);
    println!(
        "| {} | {indexed:.2} s | {} | {whole:.2} s | {one:.2} s | {two:.2} s | {:.2}× |",
        path.file_name().unwrap_or_default().to_string_lossy(),
        parts.len(),
        two / whole
    );
    Ok(())
}

/// Starts the pool's workers (one read each of the smallest part), so that no timing includes
/// a process start.
fn warm_up(pool: &WorkerPool, documents: &[Vec<u8>], name: &str) -> Result<(), String> {
    let smallest = documents.last().ok_or("no parts")?;
    std::thread::scope(|s| {
        for _ in 0..2 {
            s.spawn(|| pool.read_step(smallest, name, &[], &Progress::silent()));
        }
    });
    Ok(())
}
