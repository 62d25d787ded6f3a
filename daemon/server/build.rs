//! Embeds the browser editor (`client-web/dist`, built by `bash scripts/web.sh`) into cadmeshd,
//! so the daemon serves it with no other step. A missing or stale build (older than any
//! source of the page or the API it speaks) stops the build here with what to run, rather than
//! serving a blank or outdated page.

use std::path::{Path, PathBuf};
use std::time::SystemTime;

fn main() {
    let root = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").expect("set by cargo"))
        .join("../..")
        .canonicalize()
        .expect("the workspace root");
    let web = root.join("client-web");
    let dist = web.join("dist");
    let stamp = dist.join(".stamp");
    let sources = [
        web.join("src"),
        web.join("index.html"),
        web.join("style.css"),
        web.join("icon.svg"),
        web.join("build.mjs"),
        web.join("package.json"),
        root.join("proto/cadmesh/v1/cadmesh.proto"),
    ];
    for s in &sources {
        println!("cargo:rerun-if-changed={}", s.display());
    }
    println!("cargo:rerun-if-changed={}", dist.display());
    println!("cargo:rerun-if-changed={}", stamp.display());
    let built = std::fs::metadata(&stamp).and_then(|m| m.modified()).ok();
    let newest = sources.iter().filter_map(|s| newest(s)).max();
    match (built, newest) {
        (None, _) => fail(&format!(
            "the browser editor is not built ({} is missing)",
            stamp.display()
        )),
        (Some(b), Some(n)) if n > b => fail("the browser editor's build is older than its sources"),
        _ => {}
    }
    let mut assets = Vec::new();
    collect(&dist, &dist, &mut assets);
    assets.sort();
    let mut code = String::from(
        "/// The built page's files: URL path, content type, bytes.\npub static ASSETS: &[(&str, &str, &[u8])] = &[\n",
    );
    for (url, path) in &assets {
        code.push_str(&format!(
            "    ({url:?}, {:?}, include_bytes!({:?})),\n",
            content_type(url),
            path.display().to_string()
        ));
    }
    code.push_str("];\n");
    let out = PathBuf::from(std::env::var("OUT_DIR").expect("set by cargo")).join("web_assets.rs");
    std::fs::write(out, code).expect("write web_assets.rs");
}

fn fail(why: &str) -> ! {
    panic!("\n\n{why}: run `bash scripts/web.sh` (it installs the npm packages and builds client-web/dist), then build again.\n\n");
}

/// The newest modification time under `path`.
fn newest(path: &Path) -> Option<SystemTime> {
    let meta = std::fs::metadata(path).ok()?;
    if !meta.is_dir() {
        return meta.modified().ok();
    }
    std::fs::read_dir(path)
        .ok()?
        .flatten()
        .filter_map(|e| newest(&e.path()))
        .max()
}

fn collect(root: &Path, dir: &Path, out: &mut Vec<(String, PathBuf)>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let path = e.path();
        if path.is_dir() {
            collect(root, &path, out);
        } else if e.file_name() != ".stamp" {
            let rel = path.strip_prefix(root).expect("under dist");
            out.push((
                format!("/{}", rel.display()),
                path.canonicalize().expect("a file"),
            ));
        }
    }
}

fn content_type(url: &str) -> &'static str {
    match url.rsplit('.').next() {
        Some("html") => "text/html; charset=utf-8",
        Some("js") => "text/javascript; charset=utf-8",
        Some("css") => "text/css; charset=utf-8",
        Some("svg") => "image/svg+xml",
        Some("png") => "image/png",
        Some("map") => "application/json",
        Some("wasm") => "application/wasm",
        _ => "application/octet-stream",
    }
}
