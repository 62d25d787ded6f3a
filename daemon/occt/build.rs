//! Builds OCCT once per target directory, then the project's own C++ bridge against it.
//!
//! `occt_sys::build_occt()` runs cmake every time it is called, and cmake reconfigures and
//! recompiles all of OCCT's ~4,500 files whenever the flags differ (a dev build hands it `-g`,
//! a release build does not). So it is called only when the installed libraries are missing;
//! `occt_path()` resolves to `<target>/OCCT`, shared by every profile.

use std::path::{Path, PathBuf};

fn main() {
    let occt = installed_occt().unwrap_or_else(|| {
        occt_sys::build_occt();
        occt_sys::occt_path()
    });
    let include = include_dir(&occt);
    let lib = occt.join("lib");

    cxx_build::bridge("src/bridge.rs")
        .files(CPP_SOURCES.iter().map(|f| format!("cpp/{f}")))
        .include(&include)
        .include("cpp")
        .std("c++17")
        .flag_if_supported("-Wno-deprecated-declarations")
        .flag_if_supported("-Wno-unused-parameter")
        .opt_level(2)
        .compile("cadmesh_occt_bridge");

    println!("cargo:rustc-link-search=native={}", lib.display());
    println!("cargo:rustc-link-arg=-Wl,--start-group");
    for toolkit in TOOLKITS {
        println!("cargo:rustc-link-lib=static={toolkit}");
    }
    println!("cargo:rustc-link-arg=-Wl,--end-group");
    println!("cargo:rustc-link-lib=dylib=stdc++");
    println!("cargo:rustc-link-lib=dylib=pthread");
    println!("cargo:rustc-link-lib=dylib=dl");
    println!("cargo:rerun-if-changed=src/bridge.rs");
    println!("cargo:rerun-if-changed=cpp");
}

const CPP_SOURCES: &[&str] = &[
    "brep.cpp",
    "fill.cpp",
    "fixtures.cpp",
    "measure.cpp",
    "metadata.cpp",
    "step_import.cpp",
    "subdivide.cpp",
    "tessellate.cpp",
    "wire_repair.cpp",
];

/// OCCT toolkits that an XCAF STEP reader with meshing and BinTools needs, in link order.
const TOOLKITS: &[&str] = &[
    "TKDESTEP",
    "TKDEIGES",
    "TKXCAF",
    "TKVCAF",
    "TKCAF",
    "TKLCAF",
    "TKCDF",
    "TKBinXCAF",
    "TKBin",
    "TKBinL",
    "TKDE",
    "TKXSBase",
    "TKMesh",
    "TKShHealing",
    "TKBool",
    "TKBO",
    "TKFillet",
    "TKOffset",
    "TKFeat",
    "TKPrim",
    "TKHLR",
    "TKTopAlgo",
    "TKGeomAlgo",
    "TKBRep",
    "TKGeomBase",
    "TKG3d",
    "TKG2d",
    "TKService",
    "TKV3d",
    "TKMath",
    "TKernel",
];

/// An OCCT already built on this machine: `$CADMESH_OCCT_DIR`, this target directory's, or the
/// one in the machine's shared target directory (`~/.cache/cadmesh/target/OCCT`, what
/// `scripts/env.sh` sets up). A `cargo build` with another target directory then reuses it
/// instead of spending half an hour compiling OCCT again.
fn installed_occt() -> Option<PathBuf> {
    println!("cargo:rerun-if-env-changed=CADMESH_OCCT_DIR");
    let mut candidates: Vec<PathBuf> = Vec::new();
    if let Some(dir) = std::env::var_os("CADMESH_OCCT_DIR") {
        candidates.push(dir.into());
    }
    candidates.push(occt_sys::occt_path());
    if let Some(home) = std::env::var_os("HOME") {
        candidates.push(Path::new(&home).join(".cache/cadmesh/target/OCCT"));
    }
    candidates.into_iter().find(|c| is_installed(c))
}

fn is_installed(occt: &Path) -> bool {
    occt.join("lib/libTKernel.a").exists()
        && include_dir(occt).join("Standard_Version.hxx").exists()
}

fn include_dir(occt: &Path) -> PathBuf {
    let nested = occt.join("include/opencascade");
    if nested.join("Standard_Version.hxx").exists() {
        nested
    } else {
        occt.join("include")
    }
}
