//! `cadmesh check`: the chord error measured in the kernel agrees with an independent
//! measurement, embedded and through the daemon alike.

use cadmesh_tests::daemon::Daemon;
use cadmesh_tests::{convert, fixture, path, run, shared, stderr};
use serde_json::Value;
use std::path::Path;

fn check_json(args: &[&str]) -> Value {
    let mut all = args.to_vec();
    all.extend(["--json"]);
    let out = run(&all);
    assert!(out.status.success(), "{}", stderr(&out));
    serde_json::from_slice(&out.stdout).expect("check --json prints JSON")
}

fn part<'a>(report: &'a Value, name: &str) -> &'a Value {
    report["parts"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == name)
        .unwrap_or_else(|| panic!("no part {name} in {report}"))
}

/// `step` converted into `glb` (with `flags`) in the store at `data`, and trimesh's reading of
/// its one mesh; `None` when trimesh is not installed (outside CI).
fn converted_mesh(
    test: &str,
    data: &Path,
    step: &Path,
    glb: &Path,
    flags: &[&str],
) -> Option<Value> {
    let out = convert(data, step, glb, flags);
    assert!(out.status.success(), "{}", stderr(&out));
    let read = cadmesh_tests::readers::trimesh(test, glb)?;
    let meshes = read["meshes"].as_object().unwrap();
    assert_eq!(meshes.len(), 1, "{read}");
    meshes.values().next().cloned()
}

/// The sphere through `points` by least squares: |p|² = 2 c·p + (r² − |c|²), linear in
/// (c, r² − |c|²); the normal equations solved by Gaussian elimination.
fn fit_sphere(points: &[[f64; 3]]) -> ([f64; 3], f64) {
    let mut m = [[0.0f64; 5]; 4];
    for p in points {
        let row = [2.0 * p[0], 2.0 * p[1], 2.0 * p[2], 1.0];
        let rhs = p[0] * p[0] + p[1] * p[1] + p[2] * p[2];
        for i in 0..4 {
            for j in 0..4 {
                m[i][j] += row[i] * row[j];
            }
            m[i][4] += row[i] * rhs;
        }
    }
    for col in 0..4 {
        let pivot = (col..4)
            .max_by(|&a, &b| m[a][col].abs().total_cmp(&m[b][col].abs()))
            .unwrap();
        m.swap(col, pivot);
        for row in 0..4 {
            if row != col {
                let f = m[row][col] / m[col][col];
                let pivot_row = m[col];
                for (x, p) in m[row][col..].iter_mut().zip(&pivot_row[col..]) {
                    *x -= f * p;
                }
            }
        }
    }
    let x: Vec<f64> = (0..4).map(|i| m[i][4] / m[i][i]).collect();
    let c = [x[0], x[1], x[2]];
    let r = (x[3] + c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt();
    (c, r)
}

/// The largest distance to the fitted sphere over the same seven samples per triangle the
/// kernel's measurer takes (centre, edge midpoints, halfway to each corner), in the glb's
/// metres, of the mesh named `name`.
fn sphere_chord_error(glb: &Path, name: &str) -> f64 {
    let (doc, buffers, _) = gltf::import(glb).unwrap();
    let mesh = doc
        .meshes()
        .find(|m| m.name() == Some(name))
        .unwrap_or_else(|| panic!("no mesh {name} in {}", glb.display()));
    let mut positions = Vec::new();
    let mut triangles = Vec::new();
    for p in mesh.primitives() {
        let reader = p.reader(|b| Some(&buffers[b.index()]));
        let base = positions.len() as u32;
        positions.extend(reader.read_positions().unwrap().map(|q| q.map(f64::from)));
        let idx: Vec<u32> = reader.read_indices().unwrap().into_u32().collect();
        triangles.extend(
            idx.chunks(3)
                .map(|t| [t[0] + base, t[1] + base, t[2] + base]),
        );
    }
    let (c, r) = fit_sphere(&positions);
    let samples = [
        [1.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0],
        [0.5, 0.5, 0.0],
        [0.0, 0.5, 0.5],
        [0.5, 0.0, 0.5],
        [2.0 / 3.0, 1.0 / 6.0, 1.0 / 6.0],
        [1.0 / 6.0, 2.0 / 3.0, 1.0 / 6.0],
        [1.0 / 6.0, 1.0 / 6.0, 2.0 / 3.0],
    ];
    let mut worst = 0.0f64;
    for t in &triangles {
        let [a, b, d] = t.map(|i| positions[i as usize]);
        for w in &samples {
            let q: Vec<f64> = (0..3)
                .map(|k| w[0] * a[k] + w[1] * b[k] + w[2] * d[k] - c[k])
                .collect();
            let distance = ((q[0] * q[0] + q[1] * q[1] + q[2] * q[2]).sqrt() - r).abs();
            worst = worst.max(distance);
        }
    }
    worst
}

#[test]
fn a_sphere_brepmesh_leaves_over_its_tolerance_is_refined_and_measured_as_an_independent_fit_finds()
{
    let test = "a_sphere_brepmesh_leaves_over_its_tolerance_is_refined_and_measured_as_an_independent_fit_finds";
    // trj6's "Sphere" part: one spherical face, where BRepMesh's own deflection check at its
    // nodes lets the error between them grow to twice the tolerance.
    let Some(trj6) = shared(test, "assemblies/trj6_pm4-ec-203.stp") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let report = check_json(&["--data-dir", path(&data), "check", path(&trj6)]);
    let sphere = part(&report, "Sphere");
    assert_eq!(sphere["faces"], 1, "{sphere}");
    let ours = sphere["max_chord_error"].as_f64().unwrap();
    let glb = dir.path().join("trj6.glb");
    let out = convert(&data, &trj6, &glb, &["--no-uv"]);
    assert!(out.status.success(), "{}", stderr(&out));
    // The glb is in metres, the check in the file's millimetres.
    let independent = sphere_chord_error(&glb, "Sphere") * 1000.0;
    assert!(
        (ours - independent).abs() <= 0.02 * independent,
        "measured {ours} mm, the sphere fit says {independent} mm"
    );
    // BRepMesh alone misses the tolerance on this face (its own check is at its nodes); the
    // face was made finer where its error was until the measured error was within, and what
    // convert wrote is that mesh.
    let tolerance = sphere["chord_tolerance"].as_f64().unwrap();
    assert_eq!(sphere["faces_within_unrefined"], 0, "{sphere}");
    assert!(sphere["refinements"].as_u64().unwrap() >= 1, "{sphere}");
    assert!(ours <= tolerance, "{sphere}");
    assert_eq!(sphere["faces_within"], 1, "{sphere}");
    let (triangles, unrefined) = (
        sphere["triangles"].as_u64().unwrap(),
        sphere["triangles_unrefined"].as_u64().unwrap(),
    );
    // Only where the error was: meshing the face again at a finer chord doubled its
    // triangles (1,486 -> 3,054); splitting the triangles over the tolerance adds a few.
    assert!(
        triangles > unrefined && triangles * 4 <= unrefined * 5,
        "{sphere}"
    );
    // The other parts were within from the start and keep the mesher's triangles.
    for p in report["parts"].as_array().unwrap() {
        if p["faces_within_unrefined"] == p["faces"] {
            assert_eq!(p["triangles"], p["triangles_unrefined"], "{p}");
        }
    }
    assert_eq!(report["faces_within_fraction"], 1.0, "{report}");
}

#[test]
fn check_reports_every_part_and_agrees_embedded_and_through_the_daemon() {
    let dir = tempfile::tempdir().unwrap();
    let bracket = fixture("bracket_assembly.step");
    let data = dir.path().join("data");
    let embedded = check_json(&["--data-dir", path(&data), "check", path(&bracket)]);
    let parts = embedded["parts"].as_array().unwrap();
    assert_eq!(parts.len(), 4, "one entry per prototype: {embedded}");
    for p in parts {
        let (error, tolerance) = (
            p["max_chord_error"].as_f64().unwrap(),
            p["chord_tolerance"].as_f64().unwrap(),
        );
        // Planes and cylinders at the default tolerance: every face within, no holes, and a
        // real (non-zero) error on the curved parts.
        assert!(error <= tolerance, "{p}");
        assert_eq!(p["faces_within"], p["faces"], "{p}");
        assert_eq!(p["failed_faces"], 0, "{p}");
        assert!(
            p["max_normal_deviation_deg"].as_f64().unwrap() < 90.0,
            "{p}"
        );
    }
    assert_eq!(embedded["faces_within_fraction"], 1.0);
    let block = part(&embedded, "Bearing block");
    assert!(block["max_chord_error"].as_f64().unwrap() > 0.0, "{block}");

    // A finer tolerance: a smaller error, more triangles; one part only with --part.
    let id = block["id"].as_str().unwrap();
    let fine = check_json(&[
        "--data-dir",
        path(&data),
        "check",
        path(&bracket),
        "--part",
        id,
        "--relative",
        "0.0002",
    ]);
    assert_eq!(fine["parts"].as_array().unwrap().len(), 1, "{fine}");
    let fine_block = &fine["parts"][0];
    assert!(
        fine_block["max_chord_error"].as_f64() < block["max_chord_error"].as_f64(),
        "{fine_block} vs {block}"
    );
    assert!(fine_block["triangles"].as_u64() > block["triangles"].as_u64());

    // Through a daemon: the same report.
    let daemon = Daemon::start(&dir.path().join("daemon"), &[]);
    let remote = check_json(&["--server", &daemon.url, "check", path(&bracket)]);
    assert_eq!(remote, embedded);
    // An unknown part is an input error naming it.
    let out = run(&[
        "--data-dir",
        path(&data),
        "check",
        path(&bracket),
        "--part",
        "no-such-part",
    ]);
    assert_eq!(out.status.code(), Some(3), "{}", stderr(&out));
    assert!(stderr(&out).contains("no-such-part"), "{}", stderr(&out));
}

/// A face BRepMesh leaves without triangles — the SolidWorks shell's planar face 228, whose
/// outer wire's coarse chord crosses the finely meshed arc it meets at a tangent — is
/// triangulated on the nodes its neighbours put on the shared edges, and welds to them: the
/// hole's 244 open edges are gone, and so are the T-junction (6 open edges) and the fold (3
/// edges walked twice) the crossing itself made.
#[test]
fn a_face_brepmesh_leaves_empty_is_filled_on_its_neighbours_nodes() {
    let test = "a_face_brepmesh_leaves_empty_is_filled_on_its_neighbours_nodes";
    let Some(step) = shared(test, "parts/upper_leg_module_shell_base.STEP") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let report = check_json(&["--data-dir", path(&data), "check", path(&step)]);
    let p = &report["parts"][0];
    assert_eq!(p["filled_faces"], 1, "{p}");
    assert_eq!(p["failed_faces"], 0, "{p}");
    // The filled face is measured like the others and within the tolerance.
    assert_eq!(p["faces_within"], p["faces"], "{p}");
    assert_eq!(report["faces_within_fraction"], 1.0, "{report}");

    let glb = dir.path().join("shell.glb");
    let Some(mesh) = converted_mesh(test, &data, &step, &glb, &["--no-uv"]) else {
        return;
    };
    let open = mesh["open_edges"].as_u64().unwrap();
    assert_eq!(open, 0, "the filled face left {open} open edges: {mesh}");
    // Nor a fold: the coarse chord was split on its own curve until it no longer crossed the
    // arc, so no edge is walked the same way by both its triangles.
    assert_eq!(mesh["winding_consistent"], true, "{mesh}");
}

/// The generated disk with nine holes 0.001 mm from its rim (`fixtures/rim_holes_disk.step`): at
/// a 1 mm chord the rim's chords cut through the holes and BRepMesh gives up on both caps.
/// cadmesh fills them on the nodes the wall and the holes have; a rim segment that crosses a
/// hole's is split on the rim's own circle until none does, and the wall gets the same nodes.
/// The part is then closed and wound one way, nothing faces away from its normals, and every
/// face is measured within the chord.
#[test]
fn caps_brepmesh_gives_up_on_at_a_coarse_chord_are_filled_closed_and_within() {
    let test = "caps_brepmesh_gives_up_on_at_a_coarse_chord_are_filled_closed_and_within";
    let disk = fixture("rim_holes_disk.step");
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let coarse = ["--chord-tolerance", "1"];
    let mut args = vec!["--data-dir", path(&data), "check", path(&disk)];
    args.extend(coarse);
    let report = check_json(&args);
    let p = &report["parts"][0];
    assert_eq!(p["filled_faces"], 2, "{p}");
    assert_eq!(p["failed_faces"], 0, "{p}");
    assert_eq!(p["faces_within"], p["faces"], "{p}");
    assert!(
        p["max_chord_error"].as_f64() <= p["chord_tolerance"].as_f64(),
        "{p}"
    );

    let glb = dir.path().join("disk.glb");
    let mut flags = vec!["--no-uv"];
    flags.extend(coarse);
    let Some(mesh) = converted_mesh(test, &data, &disk, &glb, &flags) else {
        return;
    };
    assert_eq!(mesh["open_edges"], 0, "{mesh}");
    assert_eq!(mesh["watertight"], true, "{mesh}");
    assert_eq!(mesh["winding_consistent"], true, "{mesh}");
    assert_eq!(mesh["facing_away"], 0, "{mesh}");
    // Inside the exact solid (every chord cuts inwards), and close to it (the angle tolerance
    // keeps the rim's chords short); the glb is in metres.
    let exact = std::f64::consts::PI * (20.0f64.powi(2) - 9.0 * 0.75f64.powi(2)) * 5.0 * 1e-9;
    let volume = mesh["volume"].as_f64().unwrap();
    assert!(
        volume < exact && volume > 0.99 * exact,
        "{volume} m³ against the exact {exact} m³"
    );
}

/// BRepMesh folds one triangle over the surface on eight B-spline faces of trj6's bottom cover
/// (its normal against the surface's): those faces are triangulated again on their own edge
/// nodes, and trimesh finds no triangle of the written meshes facing away from the surface
/// normals the file gives its corners.
#[test]
fn faces_brepmesh_folds_over_are_triangulated_again() {
    let test = "faces_brepmesh_folds_over_are_triangulated_again";
    let Some(trj6) = shared(test, "assemblies/trj6_pm4-ec-203.stp") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let report = check_json(&["--data-dir", path(&data), "check", path(&trj6)]);
    let cover = part(&report, "Cover_Bottom");
    assert_eq!(cover["unfolded_faces"], 8, "{cover}");
    assert_eq!(cover["faces_within"], cover["faces"], "{cover}");
    let glb = dir.path().join("trj6.glb");
    let out = convert(&data, &trj6, &glb, &["--no-uv"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let Some(read) = cadmesh_tests::readers::trimesh(test, &glb) else {
        return;
    };
    for (name, mesh) in read["meshes"].as_object().unwrap() {
        assert_eq!(mesh["facing_away"], 0, "{name}: {mesh}");
    }
}

/// Alias's spaceship has 7 faces whose one wire does not close: a single edge whose ends are
/// 1.6 mm apart, enclosing 0.011 mm² of surface along it. Neither BRepMesh nor the fallback can
/// triangulate them (the gap has no edge to put nodes on), and they need no triangles: the
/// whole face lies within the chord tolerance of its edge's nodes, which its neighbour's mesh
/// has. They are counted within, as collapsed, not as holes.
#[test]
fn slivers_along_an_open_wire_need_no_triangles_and_are_measured_within() {
    let test = "slivers_along_an_open_wire_need_no_triangles_and_are_measured_within";
    let Some(step) = shared(test, "parts/trj3_s1-al-214.stp") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let report = check_json(&["--data-dir", path(&data), "check", path(&step)]);
    let ship = part(&report, "space_ship");
    assert_eq!(ship["collapsed_faces"], 7, "{ship}");
    assert_eq!(ship["failed_faces"], 0, "{ship}");
    assert_eq!(ship["faces_within"], ship["faces"], "{ship}");
    assert!(
        ship["max_chord_error"].as_f64() <= ship["chord_tolerance"].as_f64(),
        "{ship}"
    );
    assert_eq!(report["faces_within_fraction"], 1.0, "{report}");
    // A tighter chord than the slivers are wide (about 0.03 mm): they are holes again.
    let fine = check_json(&[
        "--data-dir",
        path(&data),
        "check",
        path(&step),
        "--chord-tolerance",
        "0.02",
    ]);
    let ship = part(&fine, "space_ship");
    assert_eq!(ship["collapsed_faces"], 0, "{ship}");
    assert!(ship["failed_faces"].as_u64() > Some(0), "{ship}");
}

/// The files of `defects/` that convert: every face within the chord, and every mesh closed
/// where its B-rep is. The open ones are open in the file (OCCT's own count of free edges,
/// ShapeAnalysis through OCP): the toroidal face and the slow file are single faces, and of
/// bug32314's 13 shells 11 are closed while 2 are loose faces, which arrive as one mesh.
#[test]
fn defective_files_mesh_closed_where_their_b_rep_is_and_within_the_chord() {
    let test = "defective_files_mesh_closed_where_their_b_rep_is_and_within_the_chord";
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    // (file, meshes, of them closed)
    for (file, meshes, closed) in [
        ("bug25169_box-openshell.stp", 1, 1),
        ("bug28414_toroidal_surface.stp", 1, 0),
        ("bug29715_slow.stp", 1, 0),
        ("bug32314_corrupted.stp", 12, 11),
        ("trj10_ch1-id-chs.stp", 1, 1),
    ] {
        let Some(step) = shared(test, &format!("defects/{file}")) else {
            return;
        };
        let report = check_json(&["--data-dir", path(&data), "check", path(&step)]);
        assert_eq!(report["faces_within_fraction"], 1.0, "{file}: {report}");
        let glb = dir.path().join(format!("{file}.glb"));
        let out = convert(&data, &step, &glb, &["--no-uv"]);
        assert!(out.status.success(), "{file}: {}", stderr(&out));
        let Some(read) = cadmesh_tests::readers::trimesh(test, &glb) else {
            return;
        };
        let all: Vec<&Value> = read["meshes"].as_object().unwrap().values().collect();
        assert_eq!(all.len(), meshes, "{file}: {read}");
        let watertight = all.iter().filter(|m| m["watertight"] == true).count();
        assert_eq!(watertight, closed, "{file}: {read}");
        for m in all {
            assert_eq!(m["winding_consistent"], true, "{file}: {m}");
            assert_eq!(m["facing_away"], 0, "{file}: {m}");
        }
    }
}

/// as1_motor.igs, as OCCT's IGES reader builds it, has 18 surfaces of revolution whose wire
/// runs one end circle backwards and closes with a degenerated edge two turns long at no pole:
/// BRepMesh triangulated across that doubled domain (up to 76x the chord off the surface).
/// Repaired on import (wire_repair.cpp), every face is within the tolerance, as in the STEP
/// file the IGES was written from, from BRepMesh alone.
#[test]
fn the_iges_motor_s_doubled_wires_are_repaired_and_every_face_is_within_the_chord() {
    let test = "the_iges_motor_s_doubled_wires_are_repaired_and_every_face_is_within_the_chord";
    let (Some(iges), Some(step)) = (
        shared(test, "../iges/as1_motor.igs"),
        shared(test, "assemblies/as1_motor.step"),
    ) else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let from_iges = check_json(&["--data-dir", path(&data), "check", path(&iges)]);
    let from_step = check_json(&["--data-dir", path(&data), "check", path(&step)]);
    let faces = |r: &Value, key: &str| -> u64 {
        r["parts"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| p[key].as_u64().unwrap())
            .sum()
    };
    assert_eq!(faces(&from_iges, "faces"), 383, "{from_iges}");
    assert_eq!(
        faces(&from_iges, "faces_within_unrefined"),
        383,
        "BRepMesh alone keeps every repaired face within: {from_iges}"
    );
    assert_eq!(from_iges["faces_within_fraction"], 1.0, "{from_iges}");
    // Without the repair, BRepMesh's triangles on those faces strayed up to 76x.
    for p in from_iges["parts"].as_array().unwrap() {
        let ratio = p["max_chord_error"].as_f64().unwrap() / p["chord_tolerance"].as_f64().unwrap();
        assert!(ratio <= 1.0, "{}: {ratio}x the chord", p["name"]);
    }
    assert_eq!(from_step["faces_within_fraction"], 1.0, "{from_step}");
}

/// The faces a part's mesh lacks are in the scene's statistics (`GetStats`, `cadmesh stats`),
/// from the count records kept beside the meshes, the same embedded and through the daemon:
/// none at the default chord (trj3's open-wire slivers need no triangles there), five at a
/// chord finer than those slivers are wide, where neither BRepMesh nor the fill can
/// triangulate them.
#[test]
fn statistics_count_the_faces_a_mesh_lacks() {
    let test = "statistics_count_the_faces_a_mesh_lacks";
    let Some(step) = shared(test, "parts/trj3_s1-al-214.stp") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let daemon = Daemon::start(&dir.path().join("daemon"), &[]);
    let mut seen = Vec::new();
    for mode in [
        vec!["--data-dir", path(&data)],
        vec!["--server", daemon.url.as_str()],
    ] {
        let imported = check_json(&[&mode[..], &["import", path(&step)]].concat());
        let scene = imported["scene_id"].as_str().unwrap();
        let stats = check_json(&[&mode[..], &["stats", scene]].concat());
        assert_eq!(stats["holes"], 0, "{mode:?}: {stats}");
        let finer = run(&[
            &mode[..],
            &[
                "-q",
                "retessellate",
                scene,
                "--all",
                "--chord-tolerance",
                "0.02",
            ],
        ]
        .concat());
        assert!(finer.status.success(), "{}", stderr(&finer));
        let stats = check_json(&[&mode[..], &["stats", scene]].concat());
        assert_eq!(stats["holes"], 5, "{mode:?}: {stats}");
        assert_eq!(stats["per_part"][0]["holes"], 5, "{mode:?}: {stats}");
        assert!(stats["faces_over_tolerance"].is_u64(), "{stats}");
        seen.push((
            stats["holes"].clone(),
            stats["faces_over_tolerance"].clone(),
        ));
    }
    assert_eq!(seen[0], seen[1], "embedded and daemon agree");
}
