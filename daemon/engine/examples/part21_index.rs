//! Times the Rust side of reading a STEP file part by part (issue 15), with no kernel: the
//! structure check every import makes first, the index of its records, its parts, its assembly
//! tree and the parts' documents. Prints one line per file; `scripts/bench-split.sh` runs it.
//!
//! Usage: part21_index STEP...

use cadmesh_engine::part21::{self, Index};
use cadmesh_engine::source::StepSource;
use std::path::Path;
use std::time::Instant;

fn main() {
    for file in std::env::args().skip(1) {
        match time(Path::new(&file)) {
            Ok(line) => println!("{line}"),
            Err(e) => println!("{file}: {e}"),
        }
    }
}

fn time(path: &Path) -> Result<String, String> {
    let source = StepSource::read(path).map_err(|e| e.to_string())?;
    let data = &source.data;
    let t = Instant::now();
    cadmesh_engine::structure_scan::check(data).map_err(|e| e.to_string())?;
    let _ = cadmesh_engine::structure_scan::self_references(data);
    let checked = t.elapsed().as_secs_f64();
    let t = Instant::now();
    drop(Index::scan_on_one_thread(data).map_err(|e| e.to_string())?);
    let scan_one = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let index = Index::scan(data).map_err(|e| e.to_string())?;
    let scan = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let parts = part21::parts(data, &index).map_err(|e| e.to_string())?;
    let found = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let tree = part21::tree(data, &index).map_err(|e| e.to_string())?;
    let treed = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let bytes: usize = parts
        .iter()
        .map(|p| part21::document(data, &index, p).len())
        .sum();
    let written = t.elapsed().as_secs_f64();
    Ok(format!(
        "{}: {} MB, {} records: structure check {checked:.2} s, scan {scan:.2} s (one thread {scan_one:.2} s), {} parts {found:.2} s, tree of {} nodes {treed:.2} s, documents ({} MB) {written:.2} s",
        source.name,
        data.len() >> 20,
        index.records.len(),
        parts.len(),
        tree.len(),
        bytes >> 20
    ))
}
