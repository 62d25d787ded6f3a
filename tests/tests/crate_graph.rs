//! The invariants ARCHITECTURE.md states about which crate may depend on which, checked on the
//! real dependency graph (`cargo metadata`, normal dependencies only, transitively).

use serde_json::Value;
use std::collections::{BTreeSet, HashMap};

/// Crate name → the names of its normal (not dev, not build) dependencies.
fn graph() -> HashMap<String, Vec<String>> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    // Only this machine's platform: the others' crates (Windows consoles...) are not
    // downloaded, and the invariants are the same on every platform.
    let rustc = std::process::Command::new("rustc")
        .arg("-vV")
        .output()
        .expect("run rustc -vV");
    let host = String::from_utf8_lossy(&rustc.stdout)
        .lines()
        .find_map(|l| l.strip_prefix("host: ").map(str::to_owned))
        .expect("rustc -vV names the host");
    let out = std::process::Command::new(cargo)
        .args(["metadata", "--format-version", "1", "--offline"])
        .args(["--filter-platform", &host])
        .current_dir(cadmesh_tests::workspace())
        .output()
        .expect("run cargo metadata");
    assert!(
        out.status.success(),
        "cargo metadata: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let meta: Value = serde_json::from_slice(&out.stdout).expect("cargo metadata JSON");
    let name_of: HashMap<&str, &str> = meta["packages"]
        .as_array()
        .expect("packages")
        .iter()
        .map(|p| (p["id"].as_str().unwrap(), p["name"].as_str().unwrap()))
        .collect();
    let mut graph = HashMap::new();
    for node in meta["resolve"]["nodes"].as_array().expect("resolve.nodes") {
        let name = name_of[node["id"].as_str().unwrap()].to_owned();
        let deps = node["deps"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|d| {
                d["dep_kinds"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .any(|k| k["kind"].is_null())
            })
            .map(|d| name_of[d["pkg"].as_str().unwrap()].to_owned())
            .collect();
        graph.insert(name, deps);
    }
    graph
}

/// Every crate `root` depends on, directly or not.
fn closure(graph: &HashMap<String, Vec<String>>, root: &str) -> BTreeSet<String> {
    let mut seen = BTreeSet::new();
    let mut todo = vec![root.to_owned()];
    while let Some(c) = todo.pop() {
        for d in graph.get(&c).into_iter().flatten() {
            if seen.insert(d.clone()) {
                todo.push(d.clone());
            }
        }
    }
    seen
}

fn forbid(graph: &HashMap<String, Vec<String>>, krate: &str, forbidden: &[&str]) {
    let deps = closure(graph, krate);
    for f in forbidden {
        assert!(
            !deps.contains(*f),
            "{krate} must not depend on {f} (ARCHITECTURE.md); it does, through {:?}",
            graph[krate]
        );
    }
}

#[test]
fn the_crate_graph_keeps_its_boundaries() {
    let g = graph();
    // The geometry knows nothing of storage, RPC, FFI, thread pools or the rest of cadmesh.
    forbid(
        &g,
        "cadmesh-geometry",
        &[
            "sled",
            "tonic",
            "prost",
            "cxx",
            "rayon",
            "tokio",
            "serde_json",
            "cadmesh-engine",
            "cadmesh-occt",
        ],
    );
    // The engine knows nothing of C++, protobuf or tonic.
    forbid(
        &g,
        "cadmesh-engine",
        &[
            "tonic",
            "prost",
            "cxx",
            "tokio",
            "cadmesh-occt",
            "cadmesh-proto",
            "cadmesh-workers",
        ],
    );
    // Workers talk to OCCT only through the kernel trait: no OCCT, no tonic.
    forbid(&g, "cadmesh-workers", &["cxx", "cadmesh-occt", "tonic"]);
    // The API crate is generated code and translations, never OCCT.
    forbid(
        &g,
        "cadmesh-proto",
        &["cxx", "cadmesh-occt", "cadmesh-workers"],
    );
    // Only the OCCT bridge links C++ through cxx.
    for (krate, deps) in &g {
        if krate.starts_with("cadmesh-") && krate != "cadmesh-occt" {
            assert!(
                !deps.iter().any(|d| d == "cxx"),
                "{krate} uses cxx directly; only cadmesh-occt may"
            );
        }
    }
    // Only the daemon serves: reflection and health live there alone.
    for (krate, deps) in &g {
        if krate.starts_with("cadmesh-") && krate != "cadmesh-server" && krate != "cadmesh-tests" {
            for served in ["tonic-reflection", "tonic-health"] {
                assert!(
                    !deps.iter().any(|d| d == served),
                    "{krate} depends on {served}; only cadmesh-server serves"
                );
            }
        }
    }
}
