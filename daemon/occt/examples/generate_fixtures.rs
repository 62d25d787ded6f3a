//! Writes the project's generated STEP fixtures: `cargo run -p cadmesh-occt --example
//! generate_fixtures -- fixtures`.

fn main() {
    let dir = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "fixtures".to_owned());
    match cadmesh_occt::fixtures::write_all(std::path::Path::new(&dir)) {
        Ok(files) => {
            for f in files {
                println!("wrote {}", f.display());
            }
        }
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    }
}
