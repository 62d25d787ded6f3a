//! Reading a STEP file part by part (`cadmesh_engine::part21`: each part's records written as a
//! document of its own) against OCCT's reading of the whole file: every part comes out with the
//! same name, the same B-rep (faces by surface type, solids, edges, area, volume, bounds) and
//! the same colours.

use cadmesh_engine::kernel::{ImportedDocument, ImportedPrototype, Kernel};
use cadmesh_engine::part21::{self, Index};
use cadmesh_engine::progress::Progress;
use cadmesh_engine::split;
use cadmesh_occt::OcctKernel;
use cadmesh_tests::{fixture, shared};
use std::io::Read;
use std::path::Path;

/// What must agree of one part exactly: its name, counts and colours; and its measures (area,
/// volume, bounds), within [`close`].
type Summary = ((String, [u32; 11], u32, u32, Vec<String>), Vec<f64>);

fn summary(doc: &ImportedDocument, p: &ImportedPrototype) -> Summary {
    let s = &p.shape;
    let mut measures = vec![s.area, s.volume];
    measures.extend(s.bbox);
    let colour = |c: Option<usize>| c.map_or("-".to_owned(), |c| format!("{:?}", doc.colors[c].0));
    let mut colours = vec![colour(p.color)];
    colours.extend(p.face_colors.iter().map(|&c| colour(c)));
    let name = String::from_utf16_lossy(&p.name);
    (
        (name, s.surface_types, s.solids, s.edges, colours),
        measures,
    )
}

/// Measures agree to 1e-6 of the part's size: the same B-rep, healed in its own document, may
/// come out with other vertex tolerances, which move its bounds by as much (as1_motor: 7e-4 of
/// 130 mm).
fn close(a: &[f64], b: &[f64]) -> bool {
    let size = a
        .iter()
        .chain(b)
        .map(|v| v.abs())
        .filter(|v| v.is_finite())
        .fold(1.0, f64::max);
    a.len() == b.len()
        && a.iter()
            .zip(b)
            .all(|(x, y)| x == y || (x - y).abs() <= 1e-6 * size.max(x.abs()))
}

fn read(path: &Path) -> Vec<u8> {
    let bytes = std::fs::read(path).unwrap();
    if bytes.starts_with(&[0x1f, 0x8b]) {
        let mut out = Vec::new();
        flate2::read::GzDecoder::new(&bytes[..])
            .read_to_end(&mut out)
            .unwrap();
        out
    } else {
        bytes
    }
}

/// The file's parts read one by one match its parts read whole; or why it cannot be split.
fn parts_match(path: &Path) -> Result<(), String> {
    let name = path.file_name().unwrap().to_string_lossy().into_owned();
    let data = read(path);
    let kernel = OcctKernel::default();
    let whole = kernel
        .read_step(&data, &name, &[], &Progress::silent())
        .map_err(|e| format!("the whole file: {e}"))?;
    let mut expected: Vec<Summary> = whole
        .prototypes
        .iter()
        .map(|p| summary(&whole, p))
        .collect();
    let index = Index::scan(&data).map_err(|e| e.to_string())?;
    let parts = part21::parts(&data, &index).map_err(|e| e.to_string())?;
    let mut split = Vec::new();
    for part in &parts {
        let document = part21::document(&data, &index, part);
        let one = kernel
            .read_step(&document, &name, &[], &Progress::silent())
            .unwrap_or_else(|e| panic!("{name}, part #{}: {e}", part.definition));
        // A part is one prototype, or more where OCCT makes one of each representation joined
        // to the part's (as1_pe_203: a solid, and a compound of its wireframe); so it does in
        // the whole file.
        assert!(
            !one.prototypes.is_empty(),
            "{name}, part #{}",
            part.definition
        );
        assert_eq!(one.unit_to_meter, whole.unit_to_meter, "{name}");
        split.extend(one.prototypes.iter().map(|p| summary(&one, p)));
    }
    let by_key = |a: &Summary, b: &Summary| a.0.cmp(&b.0);
    expected.sort_by(by_key);
    split.sort_by(by_key);
    assert_eq!(split.len(), expected.len(), "{name}: parts");
    for (s, e) in split.iter().zip(&expected) {
        assert_eq!(s.0, e.0, "{name}");
        assert!(
            close(&s.1, &e.1),
            "{name}, {}: {:?} vs {:?}",
            s.0 .0,
            s.1,
            e.1
        );
    }
    Ok(())
}

/// The committed fixtures with more than one face.
const GENERATED: [&str; 3] = [
    "bracket_assembly.step",
    "enclosures.step",
    "filleted_block.step",
];

#[test]
fn generated_parts_read_alone_as_in_the_whole_file() {
    for file in GENERATED {
        parts_match(&fixture(file)).unwrap();
    }
}

/// Every real file of `../shared` but the two plants (whose parts each declare their own
/// precision, and the whole file is healed at the coarsest: see the module's note), and what
/// keeps the others from being split.
#[test]
fn real_parts_read_alone_as_in_the_whole_file() {
    let test = "real_parts_read_alone_as_in_the_whole_file";
    let unsplittable = [
        (
            "assemblies/FS_Hotend_Mount_Bambu_X1C.step",
            "components and a shape of its own",
        ),
        (
            "defects/bug32314_corrupted.stp",
            "expected an entity record",
        ),
        ("defects/select_segfault_210e3.stp", "the whole file"),
        ("defects/trj10_ch1-id-chs.stp", "no product with a shape"),
        (
            "parts/nist_ftc_08_asme1_ap242-e1-tg.stp",
            "tessellated geometry",
        ),
    ];
    let Some(root) = shared(test, "") else {
        return;
    };
    let mut files = Vec::new();
    for dir in ["assemblies", "defects", "parts"] {
        for entry in std::fs::read_dir(root.join(dir)).unwrap() {
            files.push(format!(
                "{dir}/{}",
                entry.unwrap().file_name().to_string_lossy()
            ));
        }
    }
    files.sort();
    assert!(files.len() >= 25, "{files:?}");
    for rel in &files {
        let outcome = parts_match(&root.join(rel));
        match unsplittable.iter().find(|(file, _)| file == rel) {
            Some((_, why)) => match outcome {
                Err(e) => assert!(e.contains(why), "{rel}: {e}"),
                Ok(()) => panic!("{rel} was split, and matched"),
            },
            None => outcome.unwrap_or_else(|e| panic!("{rel}: {e}")),
        }
    }
}

/// One node as both readers must give it: depth, names, placement, colour and what it places
/// (its prototype's summary).
type NodeView = (
    usize,
    String,
    String,
    Option<String>,
    Option<String>,
    Vec<(String, String)>,
);

fn nodes_of(doc: &ImportedDocument) -> Vec<(NodeView, [f64; 12], u32)> {
    let mut depth = vec![0usize; doc.nodes.len()];
    doc.nodes
        .iter()
        .enumerate()
        .map(|(k, n)| {
            depth[k] = n.parent.map_or(0, |p| depth[p] + 1);
            // What it places, but for its edge count (compared apart: healing at another
            // precision may merge or split an edge), with the part's metadata.
            let prototype = n.prototype.map(|p| {
                let ((name, types, solids, _, colours), _) = summary(doc, &doc.prototypes[p]);
                let metadata: Vec<(String, String)> = doc.prototypes[p]
                    .metadata
                    .iter()
                    .map(|(k, v)| (String::from_utf16_lossy(k), String::from_utf16_lossy(v)))
                    .collect();
                format!("{:?}", (name, types, solids, colours, metadata))
            });
            // An occurrence's colour that repeats its part's own changes nothing shown; OCCT
            // puts one there when a styled item of the part's shape also matches the placed
            // shape (Hall_Effect_XY_Endstop: a part placed once, at the origin).
            let own = n.prototype.and_then(|p| doc.prototypes[p].color);
            let colour = n
                .color
                .filter(|&c| own.is_none_or(|o| doc.colors[o] != doc.colors[c]))
                .map(|c| format!("{:?}", doc.colors[c].0));
            // XCAF names a component no occurrence of the file names after the label it
            // refers to ("=>[0:1:1:3]"): the labels of one document, not of the other.
            let mut instance = String::from_utf16_lossy(&n.instance_name);
            if instance.starts_with("=>[") {
                instance = "=>[label]".to_owned();
            }
            let view = (
                depth[k],
                String::from_utf16_lossy(&n.name),
                instance,
                prototype,
                colour,
                n.metadata
                    .iter()
                    .map(|(k, v)| (String::from_utf16_lossy(k), String::from_utf16_lossy(v)))
                    .collect(),
            );
            let edges = n.prototype.map_or(0, |p| doc.prototypes[p].shape.edges);
            (view, n.transform, edges)
        })
        .collect()
}

/// The file read part by part, tree and all, equals the file read whole: the same nodes in the
/// same order, with the same names, placements (to 1e-9 of the largest), colours and
/// prototypes. `Err` says why it cannot be split.
fn document_matches(path: &Path) -> Result<(), String> {
    let name = path.file_name().unwrap().to_string_lossy().into_owned();
    let data = read(path);
    let kernel = OcctKernel::default();
    let whole = kernel
        .read_step(&data, &name, &[], &Progress::silent())
        .map_err(|e| format!("the whole file: {e}"))?;
    let at_once = |read: &dyn Fn() -> split::PartRead| read();
    let nothing = |_: split::PartDone| {};
    let (split, _) = split::read_by_parts(
        &kernel,
        &data,
        &name,
        1,
        &Progress::silent(),
        &at_once,
        &nothing,
    )
    .unwrap()
    .map_err(|why| format!("whole file: {why}"))?;
    assert_eq!(split.unit_to_meter, whole.unit_to_meter, "{name}");
    let (a, b) = (nodes_of(&split), nodes_of(&whole));
    for (k, (s, w)) in a.iter().zip(&b).enumerate() {
        assert_eq!(s.0, w.0, "{name}: node {k}");
        let size = w.1.iter().fold(1.0f64, |m, v| m.max(v.abs()));
        assert!(
            s.1.iter()
                .zip(&w.1)
                .all(|(x, y)| (x - y).abs() <= 1e-9 * size),
            "{name}: node {k} ({}) placed at {:?}, whole file {:?}",
            s.0 .1,
            s.1,
            w.1
        );
        assert!(
            s.2.abs_diff(w.2) * 100 <= w.2,
            "{name}: node {k} ({}) has {} edges, {} in the whole file",
            s.0 .1,
            s.2,
            w.2
        );
    }
    assert_eq!(a.len(), b.len(), "{name}: nodes");
    Ok(())
}

#[test]
fn generated_files_read_by_parts_as_whole() {
    for file in GENERATED {
        document_matches(&fixture(file)).unwrap();
    }
}

/// The large-file benchmark's plant, at a small size: skids of parts of many solids each, with
/// instanced screws.
#[test]
fn a_generated_plant_reads_by_parts_as_whole() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("plant.step");
    cadmesh_occt::fixtures::write_large(&file, 45, 3, 2).unwrap();
    document_matches(&file).unwrap();
}

#[test]
fn real_files_read_by_parts_as_whole() {
    let test = "real_files_read_by_parts_as_whole";
    let Some(root) = shared(test, "") else {
        return;
    };
    let mut failures = Vec::new();
    for dir in ["assemblies", "defects", "parts"] {
        let mut files: Vec<_> = std::fs::read_dir(root.join(dir))
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        files.sort();
        for file in files {
            let outcome = std::panic::catch_unwind(|| document_matches(&file));
            match outcome {
                Ok(Ok(())) => eprintln!("{}: same", file.display()),
                Ok(Err(why)) => eprintln!("{}: {why}", file.display()),
                Err(e) => {
                    let why = e
                        .downcast_ref::<String>()
                        .cloned()
                        .or_else(|| e.downcast_ref::<&str>().map(|s| s.to_string()))
                        .unwrap_or_default();
                    failures.push(format!("{}: {why}", file.display()));
                }
            }
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
}

#[test]
#[ignore]
fn plants_read_by_parts_as_whole() {
    let Some(root) = shared("plants_read_by_parts_as_whole", "") else {
        return;
    };
    for file in ["large/plant-215.step.gz", "large/plant-1435.step.gz"] {
        document_matches(&root.join(file)).unwrap();
    }
}
