//! The STEP files the project generates itself (committed in `fixtures/`): the README's sample
//! and the tests that must run without `../shared`. Generated shapes stand beside the real CAD
//! files of `../shared/fixtures`, never instead of them.
//!
//! Run `cargo run -p cadmesh-occt --example generate_fixtures -- fixtures` to rewrite them.

use crate::bridge::ffi::{self, XColor, XFixtureInstance, XFixturePart};
use std::path::{Path, PathBuf};

/// The name the CP1251 fixture's part gets, written as raw Windows-1251 bytes.
pub const CP1251_NAME: &str = "Пластина с отверстиями";
/// The non-ASCII node name of the assembly fixture.
pub const UNICODE_NAME: &str = "Stift Ø30 – Halter";

fn color(r: f32, g: f32, b: f32) -> XColor {
    XColor { r, g, b, a: 1.0 }
}

const NO_COLOR: XColor = XColor {
    r: 0.0,
    g: 0.0,
    b: 0.0,
    a: 0.0,
};

fn part(shape: &str, name: &str, c: XColor, face: XColor) -> XFixturePart {
    XFixturePart {
        shape: shape.into(),
        name: name.into(),
        color: c,
        face_color: face,
    }
}

fn at(part: u32, group: i32, translation: [f64; 3], rotation_z: f64) -> XFixtureInstance {
    XFixtureInstance {
        part,
        group,
        translation,
        rotation_z,
    }
}

fn write(
    path: &Path,
    assembly: &str,
    groups: &[&str],
    parts: Vec<XFixturePart>,
    instances: Vec<XFixtureInstance>,
) -> Result<(), String> {
    let groups: Vec<String> = groups.iter().map(|g| g.to_string()).collect();
    let shown = path.display().to_string();
    ffi::write_fixture_step(&shown, assembly, &groups, &parts, &instances)
        .map_err(|e| format!("{shown}: {}", e.what()))
}

/// Writes every fixture into `dir`; returns the files written.
pub fn write_all(dir: &Path) -> Result<Vec<PathBuf>, String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let steel = color(0.55, 0.6, 0.68);
    let orange = color(0.95, 0.55, 0.1);
    let red = color(0.8, 0.1, 0.1);
    let dark = color(0.2, 0.2, 0.22);
    let grey = color(0.7, 0.7, 0.7);
    let mut written = Vec::new();
    let mut single = |file: &str, p: XFixturePart| -> Result<(), String> {
        let path = dir.join(file);
        write(&path, "", &[], vec![p], vec![])?;
        written.push(path);
        Ok(())
    };
    single(
        "plate_with_holes.step",
        part("plate", "Plate 120x80 with holes", steel, NO_COLOR),
    )?;
    single(
        "filleted_block.step",
        part("filleted_block", "Filleted block", orange, red),
    )?;
    single(
        "cross_drilled_pin.step",
        part("cross_pin", "Cross-drilled pin", grey, NO_COLOR),
    )?;
    single(
        "rim_holes_disk.step",
        part(
            "rim_holes_disk",
            "Disk with holes at its rim",
            steel,
            NO_COLOR,
        ),
    )?;

    // A named, coloured assembly: plate, block on it, pin on the block, and four instances of
    // one screw prototype in a "Fasteners" sub-assembly.
    let assembly = dir.join("bracket_assembly.step");
    write(
        &assembly,
        "Bracket assembly",
        &["Fasteners"],
        vec![
            part("plate", "Base plate", steel, NO_COLOR),
            part("filleted_block", "Bearing block", orange, red),
            part("cross_pin", UNICODE_NAME, grey, NO_COLOR),
            part("screw", "Screw M8x20", dark, NO_COLOR),
        ],
        vec![
            at(0, -1, [0.0, 0.0, 0.0], 0.0),
            at(1, -1, [30.0, 20.0, 8.0], 0.0),
            at(2, -1, [60.0, 40.0, 38.0], 0.0),
            at(3, 0, [20.0, 20.0, 8.0], 0.0),
            at(3, 0, [100.0, 20.0, 8.0], 15.0),
            at(3, 0, [20.0, 60.0, 8.0], 30.0),
            at(3, 0, [100.0, 60.0, 8.0], 45.0),
        ],
    )?;
    written.push(assembly);

    // Hidden-geometry removal's cases: three closed housings side by side, each with a block
    // inside; the first is sealed (its block cannot be seen), the second has a window in
    // front of its block, the third only a slot high in its wall through which its block is
    // seen looking steeply down.
    let enclosures = dir.join("enclosures.step");
    write(
        &enclosures,
        "Enclosure test rig",
        &[],
        vec![
            part("housing", "Sealed housing", grey, NO_COLOR),
            part("housing_window", "Housing with window", grey, NO_COLOR),
            part("housing_slot", "Housing with slot", grey, NO_COLOR),
            part("block", "Hidden block", orange, NO_COLOR),
            part("block", "Block behind window", orange, NO_COLOR),
            part("block", "Block below slot", orange, NO_COLOR),
        ],
        vec![
            at(0, -1, [0.0, 0.0, 0.0], 0.0),
            at(1, -1, [0.0, 150.0, 0.0], 0.0),
            at(2, -1, [0.0, 300.0, 0.0], 0.0),
            at(3, -1, [35.0, 35.0, 42.0], 0.0),
            at(4, -1, [35.0, 185.0, 42.0], 0.0),
            at(5, -1, [30.0, 320.0, 4.0], 0.0),
        ],
    )?;
    written.push(enclosures);

    // The plate again, its name as raw CP1251 bytes as some CAD systems write them undeclared.
    let cp1251 = dir.join("cp1251_named_part.step");
    let ascii_name = "CP1251 PLACEHOLDER";
    write(
        &cp1251,
        "",
        &[],
        vec![part("plate", ascii_name, steel, NO_COLOR)],
        vec![],
    )?;
    let text = std::fs::read(&cp1251).map_err(|e| format!("{}: {e}", cp1251.display()))?;
    let (encoded, _, _) = encoding_rs::WINDOWS_1251.encode(CP1251_NAME);
    let replaced = replace_all(&text, ascii_name.as_bytes(), &encoded);
    std::fs::write(&cp1251, replaced).map_err(|e| format!("{}: {e}", cp1251.display()))?;
    written.push(cp1251);
    Ok(written)
}

fn replace_all(haystack: &[u8], needle: &[u8], with: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(haystack.len());
    let mut i = 0;
    while i < haystack.len() {
        if haystack[i..].starts_with(needle) {
            out.extend_from_slice(with);
            i += needle.len();
        } else {
            out.push(haystack[i]);
            i += 1;
        }
    }
    out
}

/// Writes a plant of `parts` distinct parts (`bodies` solids each) and `fasteners` screws per
/// part to `path`, with OCCT's STEP writer: the large-file benchmark's input, never committed.
/// About 0.8 MB per part of 16 bodies.
pub fn write_large(path: &Path, parts: u32, bodies: u32, fasteners: u32) -> Result<(), String> {
    let shown = path.display().to_string();
    ffi::write_large_step(&shown, parts, bodies, fasteners)
        .map_err(|e| format!("{shown}: {}", e.what()))
}
