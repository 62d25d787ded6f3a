//! The CLI's answers to bad input: each names the problem, exits with its documented code, and
//! leaves no half-written output behind.

use cadmesh_tests::{convert, fixture, path, run, stderr};

fn code(o: &std::process::Output) -> i32 {
    o.status.code().expect("exited, not killed by a signal")
}

#[test]
fn a_missing_input_is_named_with_exit_code_3() {
    let data = tempfile::tempdir().unwrap();
    let o = run(&[
        "--data-dir",
        path(data.path()),
        "convert",
        "/no/such/model.step",
        "-o",
        "/tmp/cadmesh-never.glb",
    ]);
    assert_eq!(code(&o), 3);
    assert!(stderr(&o).contains("/no/such/model.step"), "{}", stderr(&o));
    assert!(!std::path::Path::new("/tmp/cadmesh-never.glb").exists());
}

#[test]
fn a_file_that_is_not_step_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let obj = dir.path().join("model.step");
    std::fs::write(&obj, "v 0 0 0\nv 1 0 0\nf 1 2 1\n").unwrap();
    let out = dir.path().join("model.fbx");
    let o = convert(dir.path(), &obj, &out, &[]);
    assert_eq!(code(&o), 3);
    assert!(
        stderr(&o).contains("model.step is not a STEP file"),
        "{}",
        stderr(&o)
    );
    assert!(!out.exists(), "no output, not even a partial one");
    assert_eq!(
        std::fs::read_dir(dir.path())
            .unwrap()
            .filter(|e| e
                .as_ref()
                .unwrap()
                .file_name()
                .to_string_lossy()
                .contains("partial"))
            .count(),
        0
    );
}

/// A valid ISO 10303-21 file whose data section holds no shape.
const NO_GEOMETRY: &str = "ISO-10303-21;
HEADER;
FILE_DESCRIPTION(('no geometry'),'2;1');
FILE_NAME('empty.step','2026-01-01T00:00:00',(''),(''),'','','');
FILE_SCHEMA(('AUTOMOTIVE_DESIGN { 1 0 10303 214 1 1 1 1 }'));
ENDSEC;
DATA;
#1=APPLICATION_CONTEXT('automotive design');
ENDSEC;
END-ISO-10303-21;
";

#[test]
fn a_step_file_without_geometry_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let step = dir.path().join("empty.step");
    std::fs::write(&step, NO_GEOMETRY).unwrap();
    let o = run(&[
        "--data-dir",
        path(dir.path()),
        "convert",
        path(&step),
        "-o",
        path(&dir.path().join("e.glb")),
    ]);
    assert_eq!(code(&o), 3, "{}", stderr(&o));
    let err = stderr(&o);
    assert!(err.contains("empty.step"), "{err}");
    assert!(
        err.contains("no geometry") || err.contains("no shape"),
        "{err}"
    );
}

#[test]
fn an_unwritable_output_fails_before_the_import() {
    let data = tempfile::tempdir().unwrap();
    let o = run(&[
        "--data-dir",
        path(data.path()),
        "convert",
        path(&fixture("plate_with_holes.step")),
        "-o",
        "/no/such/dir/plate.fbx",
    ]);
    assert_eq!(code(&o), 4);
    assert!(
        stderr(&o).contains("cannot write /no/such/dir/plate.fbx"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn bad_options_name_the_flag() {
    let data = tempfile::tempdir().unwrap();
    let plate = fixture("plate_with_holes.step");
    let cases: &[(&[&str], &str)] = &[
        (&["--relative", "5"], "--relative"),
        (&["--angular-tolerance", "0"], "--angular-tolerance"),
        (&["--chord-tolerance", "-1"], "--chord-tolerance"),
        (&["--codepage", "klingon"], "--codepage"),
    ];
    for (flags, named) in cases {
        let mut args = vec![
            "--data-dir",
            path(data.path()),
            "convert",
            path(&plate),
            "-o",
            "/tmp/cadmesh-bad.glb",
        ];
        args.extend_from_slice(flags);
        let o = run(&args);
        assert_eq!(code(&o), 2, "{flags:?}: {}", stderr(&o));
        assert!(stderr(&o).contains(named), "{flags:?}: {}", stderr(&o));
    }
    let o = run(&[
        "--data-dir",
        path(data.path()),
        "convert",
        path(&plate),
        "-o",
        "/tmp/plate.obj",
    ]);
    assert_eq!(code(&o), 2);
    assert!(stderr(&o).contains(".fbx or .glb"), "{}", stderr(&o));
}

#[test]
fn an_absurdly_fine_tolerance_is_refused_naming_the_part() {
    let data = tempfile::tempdir().unwrap();
    let out = tempfile::tempdir().unwrap();
    let glb = out.path().join("plate.glb");
    let o = run(&[
        "--data-dir",
        path(data.path()),
        "convert",
        path(&fixture("plate_with_holes.step")),
        "-o",
        path(&glb),
        "--chord-tolerance",
        "0.0000001",
    ]);
    assert_eq!(code(&o), 5, "{}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.contains("Plate 120x80 with holes") && err.contains("too fine"),
        "{err}"
    );
    assert!(!glb.exists());
}

#[test]
fn a_part_over_its_time_budget_is_stopped_and_named() {
    let data = tempfile::tempdir().unwrap();
    let out = tempfile::tempdir().unwrap();
    let o = run(&[
        "--data-dir",
        path(data.path()),
        "convert",
        path(&fixture("bracket_assembly.step")),
        "-o",
        path(&out.path().join("b.glb")),
        "--part-time-budget",
        "0.000001",
        "--strict",
    ]);
    assert_eq!(code(&o), 5, "{}", stderr(&o));
    let err = stderr(&o);
    assert!(err.contains("budget") && err.contains("part '"), "{err}");
}

#[test]
fn a_failed_part_is_skipped_with_a_warning_unless_strict() {
    let data = tempfile::tempdir().unwrap();
    let out = tempfile::tempdir().unwrap();
    let glb = out.path().join("b.glb");
    // At 1 µm the filleted block's curved area is expected to need ~44k triangles: over a 30k
    // budget. The plate's holes and the screws' shanks stay under it.
    let input = fixture("bracket_assembly.step");
    let args = [
        "--data-dir",
        path(data.path()),
        "convert",
        path(&input),
        "-o",
        path(&glb),
        "--chord-tolerance",
        "0.001",
        "--max-triangles",
        "30000",
    ];
    let o = run(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("warning: skipped part 'Bearing block'"),
        "{}",
        stderr(&o)
    );
    assert!(!stderr(&o).contains("'Base plate'"), "{}", stderr(&o));
    let meshes = cadmesh_tests::readers::glb(&glb).mesh_triangles.len();
    assert_eq!(meshes, 2, "plate and screw");
    let mut strict = args.to_vec();
    strict.push("--strict");
    let o = run(&strict);
    assert_eq!(code(&o), 5, "{}", stderr(&o));
}

#[test]
fn a_cache_held_by_another_process_is_named_with_a_hint() {
    let data = tempfile::tempdir().unwrap();
    // This test process holds the sled lock, as a running cadmeshd would.
    let _held = cadmesh_engine::store::Store::open(data.path()).unwrap();
    let out = tempfile::tempdir().unwrap();
    let o = convert(
        data.path(),
        &fixture("plate_with_holes.step"),
        &out.path().join("p.glb"),
        &[],
    );
    assert_eq!(code(&o), 6, "{}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.contains("cannot open the cache") && err.contains("another cadmesh process"),
        "{err}"
    );
}
