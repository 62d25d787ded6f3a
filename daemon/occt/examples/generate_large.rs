//! Writes a large STEP plant for the import benchmark (`scripts/bench-import.sh`), never
//! committed: `cargo run --release -p cadmesh-occt --example generate_large -- OUT PARTS
//! [BODIES [FASTENERS]]`. Each part is a frame of BODIES (default 16) solids of the generated
//! fixtures, about 0.8 MB of STEP at 16; FASTENERS (default 4) screws per part, instanced.

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let number = |k: usize, default: u32| -> u32 {
        match args.get(k) {
            None => default,
            Some(s) => s.parse().unwrap_or_else(|_| {
                eprintln!(
                    "error: argument {} must be a whole number, got {s:?}",
                    k + 1
                );
                std::process::exit(2)
            }),
        }
    };
    let (Some(out), true) = (args.first(), args.len() >= 2) else {
        eprintln!("usage: generate_large OUT PARTS [BODIES [FASTENERS]]");
        std::process::exit(2)
    };
    let (parts, bodies, fasteners) = (number(1, 0), number(2, 16), number(3, 4));
    let started = std::time::Instant::now();
    if let Err(e) =
        cadmesh_occt::fixtures::write_large(std::path::Path::new(out), parts, bodies, fasteners)
    {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
    let bytes = std::fs::metadata(out).map_or(0, |m| m.len());
    println!(
        "wrote {out}: {parts} parts of {bodies} bodies, {fasteners} screws each, {:.1} MB in {:.1} s",
        bytes as f64 / 1e6,
        started.elapsed().as_secs_f64()
    );
}
