//! deploy/: the systemd units pass `systemd-analyze verify`, and every manifest's flags,
//! environment variables, config keys, ports and probes agree with the binary.

use cadmesh_tests::{cadmesh_bin, workspace};
use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::process::Command;

fn cadmeshd() -> PathBuf {
    cadmesh_bin().with_file_name("cadmeshd")
}

/// The flags and environment variables `cadmeshd --help` documents.
fn known() -> (HashSet<String>, HashSet<String>) {
    let out = Command::new(cadmeshd()).arg("--help").output().unwrap();
    let help = String::from_utf8_lossy(&out.stdout).into_owned();
    let flags = help
        .split_whitespace()
        .filter(|w| w.starts_with("--"))
        .map(|w| {
            w.trim_end_matches([',', '.'])
                .split('=')
                .next()
                .unwrap()
                .to_owned()
        })
        .collect();
    let envs = help
        .split("env: ")
        .skip(1)
        .map(|s| {
            s.split(|c: char| !(c.is_ascii_uppercase() || c == '_'))
                .next()
                .unwrap()
                .to_owned()
        })
        .collect();
    (flags, envs)
}

/// `cadmeshd --config FILE` gets past reading the file (it may stop later, on a token file
/// or a NATS server this machine does not have, but not on a key it does not know).
fn config_is_accepted(toml_text: &str) {
    let err = startup_errors(toml_text);
    assert!(!err.contains("config file"), "{toml_text}\n{err}");
}

/// What `cadmeshd --config` (of `toml_text`) says on stderr as it starts and stops.
fn startup_errors(toml_text: &str) -> String {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("cadmeshd.toml");
    std::fs::write(&file, toml_text).unwrap();
    let out = Command::new(cadmeshd())
        .arg("--config")
        .arg(&file)
        .args(["--listen", "127.0.0.1:0", "--data-dir"])
        .arg(dir.path().join("data"))
        .args(["--nats", "nats://127.0.0.1:1"])
        .output()
        .unwrap();
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn deploy(rel: &str) -> PathBuf {
    workspace().join("deploy").join(rel)
}

#[test]
fn systemd_units_verify() {
    let Some(analyze) = ["/usr/bin/systemd-analyze", "/bin/systemd-analyze"]
        .into_iter()
        .find(|p| Path::new(p).exists())
    else {
        assert!(
            std::env::var_os("CI").is_none(),
            "systemd-analyze is missing on CI"
        );
        println!("SKIPPED systemd_units_verify: no systemd-analyze");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let (flags, _) = known();
    for unit in ["cadmeshd.service", "cadmesh-farm.service"] {
        let text = std::fs::read_to_string(deploy(&format!("systemd/{unit}"))).unwrap();
        let exec = text
            .lines()
            .find_map(|l| l.strip_prefix("ExecStart="))
            .expect("an ExecStart");
        for w in exec.split_whitespace().filter(|w| w.starts_with("--")) {
            assert!(flags.contains(w), "{unit}: cadmeshd has no {w}");
        }
        // Verified against the binary this build made (the unit names its installed path).
        let text = text.replace("/usr/local/bin/cadmeshd", &cadmeshd().display().to_string());
        let copy = dir.path().join(unit);
        std::fs::write(&copy, text).unwrap();
        let out = Command::new(analyze)
            .arg("verify")
            .arg(&copy)
            .output()
            .unwrap();
        // What it finds wrong with a unit names the unit (notes about the host do not).
        let said = String::from_utf8_lossy(&out.stderr);
        assert!(
            out.status.success() && !said.contains(unit),
            "{unit}: {said}"
        );
    }
    // The check can fail: a key cadmeshd does not know is refused, naming the file.
    assert!(startup_errors("no_such_key = 1\n").contains("config file"));
    for config in ["cadmeshd.toml", "cadmesh-farm.toml"] {
        config_is_accepted(&std::fs::read_to_string(deploy(config)).unwrap());
    }
}

#[test]
fn kubernetes_and_compose_agree_with_the_binary() {
    let (flags, envs) = known();
    let text = std::fs::read_to_string(deploy("kubernetes/cadmesh.yaml")).unwrap();
    let docs: Vec<serde_yaml::Value> = serde_yaml::Deserializer::from_str(&text)
        .map(|d| serde::Deserialize::deserialize(d).unwrap())
        .collect();
    let kind = |d: &serde_yaml::Value| d["kind"].as_str().unwrap_or_default().to_owned();
    let config = docs
        .iter()
        .find(|d| kind(d) == "ConfigMap")
        .expect("a ConfigMap");
    let toml_text = config["data"]["cadmeshd.toml"].as_str().unwrap();
    config_is_accepted(toml_text);
    let listen: toml::Value = toml::from_str(toml_text).unwrap();
    let port: u64 = listen["listen"]
        .as_str()
        .unwrap()
        .rsplit(':')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    let mut workloads = 0;
    for d in docs
        .iter()
        .filter(|d| ["StatefulSet", "Deployment"].contains(&kind(d).as_str()))
    {
        workloads += 1;
        let name = d["metadata"]["name"].as_str().unwrap();
        for c in d["spec"]["template"]["spec"]["containers"]
            .as_sequence()
            .unwrap()
        {
            for a in c["args"].as_sequence().unwrap() {
                let a = a.as_str().unwrap();
                if a.starts_with("--") {
                    assert!(flags.contains(a), "{name}: cadmeshd has no {a}");
                }
            }
            let ports = c["ports"].as_sequence().unwrap();
            assert!(
                ports
                    .iter()
                    .any(|p| p["containerPort"].as_u64() == Some(port)
                        && p["name"].as_str() == Some("grpc")),
                "{name}: port {port} named grpc"
            );
            for probe in ["readinessProbe", "livenessProbe"] {
                assert_eq!(
                    c[probe]["grpc"]["port"].as_u64(),
                    Some(port),
                    "{name}: {probe}"
                );
            }
            assert!(
                c["resources"]["limits"]["memory"].is_string(),
                "{name}: a memory limit"
            );
        }
    }
    assert_eq!(
        workloads, 2,
        "the daemon's StatefulSet and the farm's Deployment"
    );
    let sts = docs.iter().find(|d| kind(d) == "StatefulSet").unwrap();
    assert_eq!(
        sts["spec"]["replicas"].as_u64(),
        Some(1),
        "sled has one writer"
    );
    let service = docs.iter().find(|d| kind(d) == "Service").unwrap();
    assert_eq!(
        service["spec"]["ports"][0]["targetPort"].as_str(),
        Some("grpc")
    );
    let scaler = docs.iter().find(|d| kind(d) == "ScaledObject").unwrap();
    let trigger = &scaler["spec"]["triggers"][0]["metadata"];
    assert_eq!(trigger["stream"].as_str(), Some("CADMESH_JOBS"));
    assert_eq!(trigger["consumer"].as_str(), Some("cadmesh-farm"));

    let compose: serde_yaml::Value =
        serde_yaml::from_str(&std::fs::read_to_string(deploy("compose.yaml")).unwrap()).unwrap();
    for (name, service) in compose["services"].as_mapping().unwrap() {
        let name = name.as_str().unwrap();
        if name == "nats" {
            assert!(service["command"]
                .as_sequence()
                .unwrap()
                .iter()
                .any(|a| a == "-js"));
            continue;
        }
        for (key, _) in service["environment"].as_mapping().unwrap() {
            let key = key.as_str().unwrap();
            assert!(envs.contains(key), "{name}: cadmeshd reads no {key}");
        }
        for a in service["command"].as_sequence().into_iter().flatten() {
            let a = a.as_str().unwrap();
            assert!(
                !a.starts_with("--") || flags.contains(a),
                "{name}: cadmeshd has no {a}"
            );
        }
    }
    let containerfile = std::fs::read_to_string(deploy("container/Containerfile")).unwrap();
    for env in containerfile
        .split_whitespace()
        .filter(|w| w.starts_with("CADMESH_") && w.contains('='))
    {
        let key = env.split('=').next().unwrap();
        // CADMESH_CACHE is scripts/env.sh's (the build stage); CADMESH_LOG the log filter.
        if key == "CADMESH_CACHE" || key == "CADMESH_LOG" {
            continue;
        }
        assert!(envs.contains(key), "Containerfile: cadmeshd reads no {key}");
    }
    assert!(containerfile.contains(&format!("EXPOSE {port}")));
}
