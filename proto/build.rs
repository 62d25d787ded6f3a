//! Compiles `cadmesh/v1/*.proto` with the vendored protoc (a fresh machine needs none) and
//! writes the descriptor set that server reflection serves.

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let protoc = protoc_bin_vendored::protoc_bin_path()?;
    // prost-build finds protoc through PROTOC.
    std::env::set_var("PROTOC", protoc);
    let out = std::path::PathBuf::from(std::env::var("OUT_DIR")?);
    tonic_prost_build::configure()
        .file_descriptor_set_path(out.join("cadmesh_descriptor.bin"))
        .compile_protos(&["cadmesh/v1/cadmesh.proto"], &["."])?;
    println!("cargo:rerun-if-changed=cadmesh/v1/cadmesh.proto");
    Ok(())
}
