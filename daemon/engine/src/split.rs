//! Reading a STEP file part by part: each part's records ([`part21::parts`]) written as a
//! document of its own and translated by the kernel, several at once, largest first; the
//! assembly tree read in Rust ([`part21::tree`]); the two put together as the one
//! [`ImportedDocument`] the whole file's translation gives.
//!
//! A file the split cannot handle (see [`part21::Unsplittable`], [`part21::TreeError`]) is
//! reported with the reason, and the caller reads it whole ([`Route::Whole`]).

use crate::kernel::{ImportedDocument, ImportedNode, ImportedPrototype, Kernel, KernelError};
use crate::part21::{self, Index, TreeNode};
use crate::progress::{Progress, StopReason};
use rustc_hash::FxHashMap as HashMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

/// Which reader an import went through, and why.
#[derive(Debug, Clone, PartialEq)]
pub enum Route {
    /// Part by part, `parts` documents on up to `workers` kernels at once.
    Split {
        /// Documents translated.
        parts: usize,
        /// Translations at once.
        workers: usize,
    },
    /// The whole file in one translation, for this reason.
    Whole(String),
}

impl Route {
    /// For reports: "split into 71 parts, 2 at once" or "whole file: <reason>".
    pub fn describe(&self) -> String {
        match self {
            Route::Split { parts, workers } => {
                format!("split into {parts} parts, read {workers} at once")
            }
            Route::Whole(why) => format!("whole file: {why}"),
        }
    }
}

/// One part's read, as the kernel gives it.
pub type PartRead = Result<ImportedDocument, KernelError>;

/// Runs one part's read as a unit of work: the engine's takes a scheduler slot for it; `|read|
/// read()` runs it at once.
pub type Unit<'a> = dyn Fn(&dyn Fn() -> PartRead) -> PartRead + Sync + 'a;

/// Told as each part's read ends, in the thread that read it (so, from several at once).
pub type OnRead<'a> = dyn Fn(PartDone<'_>) + Sync + 'a;

/// A part whose read has just ended, and the parts read so far.
pub struct PartDone<'a> {
    /// Its B-reps (none when its read failed), each with the entry its prototype has in the
    /// document the file reads as (and in [`PartDone::so_far`]'s).
    pub breps: Vec<(String, &'a [u8])>,
    /// Parts read so far (failed ones included), and in the file.
    pub read: usize,
    /// See `read`.
    pub total: usize,
    /// The parts read so far put together as the file's document would be with only them
    /// ([`assemble`]), their prototypes' B-reps left empty (their entries say whose they are);
    /// None while none can be put together.
    pub so_far: &'a dyn Fn() -> Option<ImportedDocument>,
}

/// `doc` without its B-reps' bytes: what [`PartDone::so_far`] assembles, cheap to keep and
/// to copy for every part.
fn without_breps(doc: &ImportedDocument) -> ImportedDocument {
    ImportedDocument {
        nodes: doc.nodes.clone(),
        prototypes: doc
            .prototypes
            .iter()
            .map(|p| ImportedPrototype {
                name: p.name.clone(),
                entry: p.entry.clone(),
                brep: Vec::new(),
                color: p.color,
                face_colors: p.face_colors.clone(),
                shape: p.shape,
                metadata: p.metadata.clone(),
            })
            .collect(),
        colors: doc.colors.clone(),
        unit_to_meter: doc.unit_to_meter,
        file_unit: doc.file_unit.clone(),
        warnings: Vec::new(),
        missing_references: Vec::new(),
        phases: Vec::new(),
    }
}

/// Files smaller than this are read whole: the split's own cost (a scan, a document per
/// part, a translation start per part) is then more than it saves.
pub const MIN_SPLIT_BYTES: usize = 4 << 20;

/// The file `data` read part by part on up to `workers` kernel calls at once, each through a
/// [`Kernel::part_reader`] of its own and run through
/// `unit`; `Ok(Err(why))` when it cannot be split, `Err` when the kernel
/// was stopped (cancelled, out of time). A part the kernel fails on is left out with a warning
/// naming it; the rest of the file is kept. `on_read` hears of each part as its read ends.
pub fn read_by_parts(
    kernel: &dyn Kernel,
    data: &[u8],
    file_name: &str,
    workers: usize,
    progress: &Progress,
    unit: &Unit,
    on_read: &OnRead,
) -> Result<Result<(ImportedDocument, Route), String>, KernelError> {
    let whole = |why: String| Ok(Err(why));
    let started = std::time::Instant::now();
    let index = match Index::scan(data) {
        Ok(index) => index,
        Err(e) => return whole(e.to_string()),
    };
    let parts = match part21::parts(data, &index) {
        Ok(parts) => parts,
        Err(e) => return whole(e.to_string()),
    };
    let tree = match part21::tree(data, &index) {
        Ok(tree) => tree,
        Err(e) => return whole(e.to_string()),
    };
    // Largest first, so that the last part to finish is a small one. Each document is written
    // by the thread that sends it and dropped once read: at most one per worker is in memory.
    let mut order: Vec<(usize, usize)> = parts
        .iter()
        .enumerate()
        .map(|(k, p)| {
            let bytes = p
                .records
                .iter()
                .filter_map(|&id| index.get(id))
                .map(|r| r.text.len())
                .sum();
            (k, bytes)
        })
        .collect();
    order.sort_by_key(|&(_, bytes)| std::cmp::Reverse(bytes));
    // But the smallest part first of all: it is read in a moment, so that a client watching
    // the import sees a part at once rather than after the largest one's read (taken from the
    // end of the order, it lengthens the import's tail by no more than its own short read).
    if order.len() > 2 {
        order.rotate_right(1);
    }
    let indexed = started.elapsed().as_secs_f64();
    let workers = workers.clamp(1, order.len().max(1));
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<Result<ImportedDocument, KernelError>>>> =
        Mutex::new(vec![None; parts.len()]);
    let total = order.len();
    // Each part's name, for the progress that tells who watches which parts are in.
    let names: HashMap<u64, String> = tree
        .iter()
        .map(|n| (n.definition, String::from_utf16_lossy(&n.product.name)))
        .collect();
    let first_read: Mutex<Option<f64>> = Mutex::new(None);
    // The parts read so far without their B-reps, for `on_read`.
    let light: Mutex<HashMap<u64, ImportedDocument>> = Mutex::default();
    let so_far = || {
        let parts = light.lock().ok()?.clone();
        assemble(&tree, parts, Vec::new()).ok()
    };
    // Each part's read stops when the import does; its own progress reports stay inside it
    // (each part's fraction is not the file's).
    let quiet = progress.reporting(|_| {});
    std::thread::scope(|s| {
        for _ in 0..workers {
            s.spawn(|| {
                let reader = std::cell::RefCell::new(kernel.part_reader());
                loop {
                    if progress.should_stop() {
                        return;
                    }
                    let Some(&(k, _)) = order.get(next.fetch_add(1, Ordering::Relaxed)) else {
                        return;
                    };
                    let document = part21::document(data, &index, &parts[k]);
                    // Named for the kernel's messages (and the crash tests' fault injection).
                    let name = format!("{file_name}, part #{}", parts[k].definition);
                    let read = unit(&|| reader.borrow_mut().read(&document, &name, &quiet));
                    drop(document);
                    let finished = done.fetch_add(1, Ordering::Relaxed) + 1;
                    if let Ok(mut first) = first_read.lock() {
                        first.get_or_insert_with(|| started.elapsed().as_secs_f64());
                    }
                    let name = names.get(&parts[k].definition).map_or("", String::as_str);
                    progress.report(
                        &format!("read {finished} of {total} parts, the last '{name}'"),
                        finished as f64 / total as f64,
                    );
                    let definition = parts[k].definition;
                    let mut breps = Vec::new();
                    if let Ok(doc) = &read {
                        if let Ok(mut light) = light.lock() {
                            light.insert(definition, without_breps(doc));
                        }
                        let many = doc.prototypes.len() > 1;
                        for (j, p) in doc.prototypes.iter().enumerate() {
                            breps.push((entry(definition, many.then_some(j)), p.brep.as_slice()));
                        }
                    }
                    on_read(PartDone {
                        breps,
                        read: finished,
                        total,
                        so_far: &so_far,
                    });
                    if let Ok(mut results) = results.lock() {
                        results[k] = Some(read);
                    }
                }
            });
        }
    });
    if let Some(reason) = progress.stop_reason() {
        return Err(stopped(reason));
    }
    drop(index);
    let results = results.into_inner().unwrap_or_else(|p| p.into_inner());
    let mut read = HashMap::default();
    let mut warnings = Vec::new();
    for (part, result) in parts.iter().zip(results) {
        match result {
            Some(Ok(doc)) => {
                read.insert(part.definition, doc);
            }
            Some(Err(e @ (KernelError::Cancelled | KernelError::TimedOut))) => return Err(e),
            Some(Err(e)) => {
                let name = names.get(&part.definition).map_or("", String::as_str);
                warnings.push(format!(
                    "part '{name}' (PRODUCT_DEFINITION #{}) could not be read and is left out: {e}",
                    part.definition
                ));
            }
            None => return Err(KernelError::Cancelled),
        }
    }
    if read.is_empty() {
        let first = warnings.first().map_or("", String::as_str);
        return whole(format!("no part could be read by itself ({first})"));
    }
    let read_wall = started.elapsed().as_secs_f64() - indexed;
    let route = Route::Split {
        parts: parts.len(),
        workers,
    };
    match assemble(&tree, read, warnings) {
        Ok(mut doc) => {
            // The split's own phases beside the parts' summed kernel phases: the index (scan,
            // parts, tree), the parts' reads (their documents written) as the clock saw them,
            // and putting the parts together.
            doc.phases.push(("split index".to_owned(), indexed));
            let first = first_read.into_inner().ok().flatten().unwrap_or(0.0);
            doc.phases
                .push(("split first part read (wall)".to_owned(), first));
            doc.phases
                .push(("split reads (wall)".to_owned(), read_wall));
            let total = started.elapsed().as_secs_f64();
            doc.phases
                .push(("split assemble".to_owned(), total - indexed - read_wall));
            Ok(Ok((doc, route)))
        }
        Err(why) => whole(why),
    }
}

/// The tree with each part's own document put in place of its occurrences.
fn assemble(
    tree: &[TreeNode],
    mut parts: HashMap<u64, ImportedDocument>,
    mut warnings: Vec<String>,
) -> Result<ImportedDocument, String> {
    let mut units = parts
        .values()
        .map(|d| (d.unit_to_meter, d.file_unit.clone()));
    let Some((unit_to_meter, file_unit)) = units.next() else {
        return Err("no part could be read by itself".to_owned());
    };
    if let Some((other, _)) = units.find(|(u, _)| *u != unit_to_meter) {
        return Err(format!(
            "its parts are read in different units ({unit_to_meter} and {other} m)"
        ));
    }
    let mut out = ImportedDocument {
        nodes: Vec::new(),
        prototypes: Vec::new(),
        colors: Vec::new(),
        unit_to_meter,
        file_unit,
        warnings: Vec::new(),
        missing_references: Vec::new(),
        phases: Vec::new(),
    };
    // Each part's prototypes and colours, once, in the tree's order of first use.
    let mut placed: HashMap<u64, Vec<ImportedNode>> = HashMap::default();
    for node in tree.iter().filter(|n| !n.assembly) {
        let Some(mut doc) = parts.remove(&node.definition) else {
            continue;
        };
        let colours: Vec<usize> = doc
            .colors
            .iter()
            .map(|c| match out.colors.iter().position(|o| o == c) {
                Some(k) => k,
                None => {
                    out.colors.push(*c);
                    out.colors.len() - 1
                }
            })
            .collect();
        let remap = |c: Option<usize>| c.and_then(|c| colours.get(c).copied());
        let base = out.prototypes.len();
        let many = doc.prototypes.len() > 1;
        for (k, p) in doc.prototypes.drain(..).enumerate() {
            out.prototypes.push(ImportedPrototype {
                color: remap(p.color),
                face_colors: p.face_colors.into_iter().map(remap).collect(),
                entry: entry(node.definition, many.then_some(k)),
                ..p
            });
        }
        for n in &mut doc.nodes {
            n.prototype = n.prototype.map(|p| p + base);
            n.color = remap(n.color);
            n.entry = entry(node.definition, None);
        }
        warnings.extend(doc.warnings);
        for (phase, seconds) in doc.phases {
            match out.phases.iter_mut().find(|(p, _)| *p == phase) {
                Some((_, s)) => *s += seconds,
                None => out.phases.push((phase, seconds)),
            }
        }
        let roots = doc.nodes.iter().filter(|n| n.parent.is_none()).count();
        if roots != 1 {
            return Err(format!(
                "part #{} reads as {roots} shapes, not one",
                node.definition
            ));
        }
        placed.insert(node.definition, doc.nodes);
    }
    // The tree, with each part's nodes in place of its occurrence; subtrees with no part left
    // out, as OCCT leaves out shapes with nothing in them.
    let scale = 1.0 / unit_to_meter;
    let mut index_of: Vec<Option<usize>> = vec![None; tree.len()];
    let has_part = has_part_below(tree, &placed);
    for (k, node) in tree.iter().enumerate() {
        if !has_part[k] {
            continue;
        }
        let parent = match node.parent {
            Some(p) => match index_of[p] {
                Some(p) => Some(p),
                None => continue,
            },
            None => None,
        };
        let mut transform = node.transform;
        for r in 0..3 {
            transform[r * 4 + 3] *= scale;
        }
        let at = out.nodes.len();
        index_of[k] = Some(at);
        if node.assembly {
            out.nodes.push(ImportedNode {
                parent,
                name: node.product.name.clone(),
                instance_name: node.instance_name.clone(),
                transform,
                prototype: None,
                color: None,
                entry: entry(node.definition, None),
                metadata: node.product.metadata(unit_to_meter),
            });
            continue;
        }
        let Some(nodes) = placed.get(&node.definition) else {
            continue;
        };
        for (j, n) in nodes.iter().enumerate() {
            let mut n = n.clone();
            if j == 0 {
                n.parent = parent;
                n.instance_name = node.instance_name.clone();
                n.transform = transform;
            } else {
                n.parent = n.parent.map(|p| p + at);
            }
            out.nodes.push(n);
        }
    }
    out.warnings = capped(warnings);
    Ok(out)
}

/// The translator's messages (see `append_checks` in the bridge), as many per phase as one
/// read of the whole file shows: the first [`MESSAGES_PER_PHASE`] by entity, then a count of
/// the rest. Each part's read capped its own; together they would say far more. Other
/// warnings are kept as they are, first.
fn capped(warnings: Vec<String>) -> Vec<String> {
    let mut out = Vec::new();
    // Per phase: its messages with their entity's id, and the count of those not shown.
    type Phase = (String, Vec<(u64, String)>, usize);
    let mut phases: Vec<Phase> = Vec::new();
    for w in warnings {
        let Some((phase, rest)) = w.split_once([',', ':']) else {
            out.push(w);
            continue;
        };
        if !phase.bytes().all(|b| b.is_ascii_lowercase() || b == b' ') || phase.is_empty() {
            out.push(w);
            continue;
        }
        let at = match phases.iter().position(|(p, _, _)| p == phase) {
            Some(k) => k,
            None => {
                phases.push((phase.to_owned(), Vec::new(), 0));
                phases.len() - 1
            }
        };
        let rest = rest.trim_start();
        if let Some(count) = rest.strip_suffix(" more messages") {
            match count.parse::<usize>() {
                Ok(n) => phases[at].2 += n,
                Err(_) => out.push(w),
            }
            continue;
        }
        let entity = rest
            .strip_prefix('#')
            .and_then(|r| r.split(|c: char| !c.is_ascii_digit()).next())
            .and_then(|n| n.parse().ok())
            .unwrap_or(0);
        phases[at].1.push((entity, w));
    }
    for (phase, mut messages, mut more) in phases {
        messages.sort_by_key(|(entity, _)| *entity);
        more += messages.len().saturating_sub(MESSAGES_PER_PHASE);
        out.extend(
            messages
                .into_iter()
                .take(MESSAGES_PER_PHASE)
                .map(|(_, m)| m),
        );
        if more > 0 {
            out.push(format!("{phase}: {more} more messages"));
        }
    }
    out
}

/// Messages shown per phase: the bridge's `kMaxChecks`.
const MESSAGES_PER_PHASE: usize = 40;

/// Per tree node, whether a read part is at or below it.
fn has_part_below(tree: &[TreeNode], placed: &HashMap<u64, Vec<ImportedNode>>) -> Vec<bool> {
    let mut has = vec![false; tree.len()];
    // Children come after their parents: one backward pass carries the answer up.
    for k in (0..tree.len()).rev() {
        if !tree[k].assembly && placed.contains_key(&tree[k].definition) {
            has[k] = true;
        }
        if has[k] {
            if let Some(p) = tree[k].parent {
                has[p] = true;
            }
        }
    }
    has
}

/// A node's or prototype's entry: the STEP entity it comes from (`#12`), and which of its
/// shapes (`#12:1`) where it has several.
fn entry(definition: u64, shape: Option<usize>) -> String {
    match shape {
        Some(k) => format!("#{definition}:{}", k + 1),
        None => format!("#{definition}"),
    }
}

fn stopped(reason: StopReason) -> KernelError {
    match reason {
        StopReason::Cancelled => KernelError::Cancelled,
        StopReason::TimedOut => KernelError::TimedOut,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_are_capped_per_phase_as_one_read_caps_them() {
        let mut warnings = vec!["part 'a' has no faces".to_owned()];
        for part in 0..3 {
            for k in 0..30 {
                let id = 1000 - part * 100 - k;
                warnings.push(format!("translation, #{id} StepGeom_Circle: warning: poor"));
            }
            warnings.push("translation: 5 more messages".to_owned());
        }
        warnings.push("reading, file: warning: header".to_owned());
        let out = capped(warnings);
        assert_eq!(out[0], "part 'a' has no faces");
        let translation: Vec<&String> = out
            .iter()
            .filter(|w| w.starts_with("translation,"))
            .collect();
        assert_eq!(translation.len(), 40);
        // The lowest entities first, as the whole file's read lists them.
        assert!(
            translation[0].starts_with("translation, #771 "),
            "{}",
            translation[0]
        );
        assert!(
            out.contains(&"translation: 65 more messages".to_owned()),
            "{out:?}"
        );
        assert!(out.contains(&"reading, file: warning: header".to_owned()));
    }
}
