//! One pass over a Part 21 file's bytes that finds every entity record of its DATA section —
//! where it starts and ends, its type names, the entities it references — without building
//! any of them.
//!
//! The lexical rules that matter for finding a record's end and its references: strings are
//! in single quotes with `''` for a quote, binary literals in double quotes, comments between
//! `/*` and `*/`; a record ends at the first `;` outside all three.

use rustc_hash::FxHashMap as HashMap;
use std::ops::Range;

/// Files this large are scanned in stretches on several threads (below, one thread is faster
/// than starting others).
pub const PARALLEL_FROM: usize = 16 << 20;
/// At most this many stretches: beyond, the stitching on one thread is the bottleneck.
const MAX_SCAN_THREADS: usize = 8;

/// How many stretches to scan `data` in: one per core, one for a small file.
pub fn stretches_for(data: &[u8]) -> usize {
    if data.len() < PARALLEL_FROM {
        return 1;
    }
    std::thread::available_parallelism().map_or(1, |n| n.get().min(MAX_SCAN_THREADS))
}

/// Why a file cannot be indexed; offsets are bytes from the start of the file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ScanError {
    /// No `DATA` section.
    #[error("no DATA section")]
    NoData,
    /// A record that does not start `#id =`.
    #[error("at byte {at}: expected an entity record (#id = ...)")]
    NotARecord {
        /// Where.
        at: usize,
    },
    /// The file ends inside a record, string or comment.
    #[error("entity #{id} (from byte {at}) is cut off: the file ends inside it")]
    Unterminated {
        /// The record's id.
        id: u64,
        /// Where it starts.
        at: usize,
    },
    /// Two records with one id.
    #[error("entity #{id} is defined twice (bytes {first} and {second})")]
    Duplicate {
        /// The id.
        id: u64,
        /// Where each starts.
        first: usize,
        /// See `first`.
        second: usize,
    },
}

/// One entity record: `#id = TYPE(...);` or a complex `#id = (A(...) B(...));`.
#[derive(Debug, Clone, PartialEq)]
pub struct Record {
    /// Its id.
    pub id: u64,
    /// The whole record, `#` to `;` included.
    pub text: Range<usize>,
    /// Where its value starts (after `=` and blanks).
    pub body: usize,
    /// Its references, in [`Index::refs_of`].
    refs: Range<u32>,
}

/// The records of a file's DATA section, in file order.
#[derive(Debug, Default)]
pub struct Index {
    /// The bytes before the DATA section's first record (the header, `DATA;` included).
    pub preamble: Range<usize>,
    /// Every record.
    pub records: Vec<Record>,
    refs: Vec<u64>,
    by_id: Positions,
}

impl Index {
    /// Indexes `data` (Part 21 text): a large file in stretches, one per core, at once.
    pub fn scan(data: &[u8]) -> Result<Index, ScanError> {
        Index::scan_with(data, stretches_for(data))
    }

    /// [`Index::scan`] on one thread, whatever the file's size (to measure what the stretches
    /// gain).
    pub fn scan_on_one_thread(data: &[u8]) -> Result<Index, ScanError> {
        Index::scan_with(data, 1)
    }

    /// [`Index::scan`] in up to `stretches` stretches at once ([`in_stretches`]).
    fn scan_with(data: &[u8], stretches: usize) -> Result<Index, ScanError> {
        let start = data_section(data).ok_or(ScanError::NoData)?;
        let scanned = in_stretches(data, start, stretches, scan_span)?;
        let mut index = Index {
            preamble: 0..start,
            ..Index::default()
        };
        index
            .records
            .reserve(scanned.iter().map(|s| s.records.len()).sum());
        index
            .refs
            .reserve(scanned.iter().map(|s| s.refs.len()).sum());
        for mut span in scanned {
            let offset = index.refs.len() as u32;
            for mut r in span.records.drain(..) {
                r.refs = r.refs.start + offset..r.refs.end + offset;
                let n = index.records.len() as u32;
                if let Some(first) = index.by_id.get(r.id) {
                    return Err(ScanError::Duplicate {
                        id: r.id,
                        first: index.records[first as usize].text.start,
                        second: r.text.start,
                    });
                }
                index.by_id.insert(r.id, n, index.records.len());
                index.records.push(r);
            }
            index.refs.append(&mut span.refs);
        }
        Ok(index)
    }

    /// The record with id `id`.
    pub fn get(&self, id: u64) -> Option<&Record> {
        self.by_id.get(id).map(|i| &self.records[i as usize])
    }

    /// Where the record with id `id` is in file order.
    pub fn position(&self, id: u64) -> Option<usize> {
        self.by_id.get(id).map(|i| i as usize)
    }

    /// The record at `position` in file order.
    pub fn at(&self, position: u32) -> &Record {
        &self.records[position as usize]
    }

    /// The ids `record` references, in text order (repeats kept).
    pub fn refs_of(&self, record: &Record) -> &[u64] {
        &self.refs[record.refs.start as usize..record.refs.end as usize]
    }

    /// The closure of `roots` under references: every record reachable from them, roots
    /// included, as ids in no particular order. References to ids with no record are left out.
    pub fn closure(&self, roots: impl IntoIterator<Item = u64>) -> Vec<u64> {
        let mut marks = Marks::new(self);
        self.mark_closure(roots, &mut marks);
        marks
            .positions()
            .iter()
            .map(|&p| self.records[p as usize].id)
            .collect()
    }

    /// Marks the closure of `roots` (see [`Index::closure`]) in `marks`, past what it holds.
    pub fn mark_closure(&self, roots: impl IntoIterator<Item = u64>, marks: &mut Marks) {
        let mut stack: Vec<u64> = roots.into_iter().collect();
        while let Some(id) = stack.pop() {
            let Some(position) = self.by_id.get(id) else {
                continue;
            };
            if marks.mark(position) {
                let record = &self.records[position as usize];
                stack.extend(self.refs_of(record).iter().copied());
            }
        }
    }
}

/// Each id's position in file order. Writers number records densely from 1 (OCCT, most CAD
/// systems): then a plain array, a quarter of a hash map's memory on a 19-million-record file
/// and no hashing on every lookup; ids far sparser than the records fall back to a map.
#[derive(Debug, Default)]
struct Positions {
    dense: Vec<u32>,
    sparse: Option<HashMap<u64, u32>>,
}

/// The dense array's mark of an id with no record.
const NONE: u32 = u32::MAX;

impl Positions {
    fn get(&self, id: u64) -> Option<u32> {
        match &self.sparse {
            Some(map) => map.get(&id).copied(),
            None => self
                .dense
                .get(usize::try_from(id).ok()?)
                .copied()
                .filter(|&p| p != NONE),
        }
    }

    /// Records `id` at `position`; `count` is how many records there are so far.
    fn insert(&mut self, id: u64, position: u32, count: usize) {
        if self.sparse.is_none() {
            let dense_enough = id <= 4 * count as u64 + (1 << 20);
            match usize::try_from(id) {
                Ok(at) if dense_enough => {
                    if at >= self.dense.len() {
                        let grown = (at + 1).max(self.dense.len() * 2);
                        self.dense.resize(grown, NONE);
                    }
                    self.dense[at] = position;
                    return;
                }
                _ => {
                    let map = self
                        .dense
                        .iter()
                        .enumerate()
                        .filter(|(_, &p)| p != NONE)
                        .map(|(id, &p)| (id as u64, p))
                        .collect();
                    self.dense = Vec::new();
                    self.sparse = Some(map);
                }
            }
        }
        if let Some(map) = &mut self.sparse {
            map.insert(id, position);
        }
    }
}

/// A set of an index's records by position, emptied in constant time: one per pass over many
/// parts, where a hash set per part would cost a hash per record each time.
pub struct Marks {
    /// Per record, the generation that last marked it.
    stamp: Vec<u32>,
    generation: u32,
    marked: Vec<u32>,
}

impl Marks {
    /// An empty set over the records of `index`.
    pub fn new(index: &Index) -> Marks {
        Marks {
            stamp: vec![0; index.records.len()],
            generation: 1,
            marked: Vec::new(),
        }
    }

    /// Empties it.
    pub fn clear(&mut self) {
        self.generation += 1;
        self.marked.clear();
    }

    /// Adds the record at `position`; false if it was in already.
    pub fn mark(&mut self, position: u32) -> bool {
        let stamp = &mut self.stamp[position as usize];
        if *stamp == self.generation {
            return false;
        }
        *stamp = self.generation;
        self.marked.push(position);
        true
    }

    /// Whether the record at `position` is in.
    pub fn contains(&self, position: u32) -> bool {
        self.stamp[position as usize] == self.generation
    }

    /// The positions in it, in the order they were added.
    pub fn positions(&self) -> &[u32] {
        &self.marked
    }
}

/// The type name of a simple record (`TYPE` of `TYPE(...)`), or of every part of a complex one
/// (`(A(...) B(...))`), from the text at `body`.
pub fn type_names(data: &[u8], body: usize) -> Vec<&[u8]> {
    let ident = |at: usize| identifier(data, at);
    if data.get(body) != Some(&b'(') {
        return vec![ident(body)];
    }
    // A complex record: names at depth 1, each followed by its parenthesized arguments.
    let mut names = Vec::new();
    let mut at = body + 1;
    loop {
        at = skip_blanks_and_comments(data, at);
        if at >= data.len() || data[at] == b')' {
            return names;
        }
        let name = ident(at);
        if name.is_empty() {
            return names;
        }
        names.push(name);
        at = skip_blanks_and_comments(data, at + name.len());
        if data.get(at) != Some(&b'(') {
            return names;
        }
        let mut ignored: Vec<u64> = Vec::new();
        match scan_group(data, at, &mut ignored) {
            Some(end) => at = end,
            None => return names,
        }
    }
}

/// Where a scan puts the references it finds.
pub trait References {
    /// A reference to `id`, its `#` at byte `at`.
    fn push_reference(&mut self, id: u64, at: usize);
    /// How many it holds.
    fn count(&self) -> usize;
}

/// The ids alone.
impl References for Vec<u64> {
    fn push_reference(&mut self, id: u64, _at: usize) {
        self.push(id);
    }
    fn count(&self) -> usize {
        self.len()
    }
}

/// Each id with where its `#` is.
impl References for Vec<(u64, usize)> {
    fn push_reference(&mut self, id: u64, at: usize) {
        self.push((id, at));
    }
    fn count(&self) -> usize {
        self.len()
    }
}

/// One record as [`walk`] meets it.
#[derive(Debug, Clone, PartialEq)]
pub struct Scanned {
    /// Its id.
    pub id: u64,
    /// The whole record, `#` to `;` included.
    pub text: Range<usize>,
    /// Where its value starts (after `=` and blanks).
    pub body: usize,
    /// Its references: this range of the list the scan appends them to.
    pub refs: Range<usize>,
}

/// Walks the DATA section of `data` record by record, in file order, from `from` (a record's
/// start) until the end of the section or the first record that starts at or after `until`:
/// each record's references are appended to `refs`, then `each` sees the record (and may
/// empty `refs`, to walk a file of any size in the memory of one record). Returns where it
/// stopped; stops at the first error, the scan's or `each`'s.
pub(crate) fn walk<R: References, E: From<ScanError>>(
    data: &[u8],
    from: usize,
    until: usize,
    refs: &mut R,
    mut each: impl FnMut(Scanned, &mut R) -> Result<(), E>,
) -> Result<usize, E> {
    let mut at = from;
    loop {
        at = skip_blanks_and_comments(data, at);
        if at >= data.len() || at >= until || data[at..].starts_with(b"ENDSEC") {
            return Ok(at);
        }
        let record_start = at;
        let (id, after) = record_head(data, at).ok_or(ScanError::NotARecord { at })?;
        let body = skip_blanks_and_comments(data, after);
        let refs_start = refs.count();
        let end = scan_value(data, body, refs).ok_or(ScanError::Unterminated {
            id,
            at: record_start,
        })?;
        let record = Scanned {
            id,
            text: record_start..end,
            body,
            refs: refs_start..refs.count(),
        };
        each(record, refs)?;
        at = end;
    }
}

/// The records of one stretch of the DATA section, scanned on a thread of its own.
struct Span {
    /// Where it stopped: the next stretch is right only if it was scanned from here.
    stopped: usize,
    records: Vec<Record>,
    /// Their references; each record's range counts from the stretch's first.
    refs: Vec<u64>,
}

fn scan_span(data: &[u8], from: usize, until: usize) -> Result<Span, ScanError> {
    let mut records = Vec::new();
    let mut refs = Vec::new();
    let stopped = walk(data, from, until, &mut refs, |r, _| {
        records.push(Record {
            id: r.id,
            text: r.text,
            body: r.body,
            refs: r.refs.start as u32..r.refs.end as u32,
        });
        Ok::<(), ScanError>(())
    })?;
    Ok(Span {
        stopped,
        records,
        refs,
    })
}

/// What one stretch of the DATA section gives: its result, and where it stopped.
pub trait Stretch {
    /// Where the walk of the stretch stopped ([`walk`]'s answer).
    fn stopped(&self) -> usize;
}

impl Stretch for Span {
    fn stopped(&self) -> usize {
        self.stopped
    }
}

/// `each` run over the DATA section (from `start`) in up to `pieces` stretches at once, one
/// thread each: `each(from, until)` walks the records from `from` until the first that starts
/// at or after `until`. The stretches' results in file order, each from the record where the
/// one before stopped: a stretch cut where no record starts (inside a string) is dropped,
/// and the rest walked again, on this thread, from where the one before stopped.
pub fn in_stretches<T: Stretch + Send>(
    data: &[u8],
    start: usize,
    pieces: usize,
    each: impl Fn(&[u8], usize, usize) -> Result<T, ScanError> + Sync,
) -> Result<Vec<T>, ScanError> {
    let cuts = cuts(data, start, pieces);
    let each = &each;
    let results: Vec<Result<T, ScanError>> = std::thread::scope(|s| {
        let handles: Vec<_> = cuts
            .iter()
            .enumerate()
            .map(|(k, &from)| {
                let until = cuts.get(k + 1).copied().unwrap_or(usize::MAX);
                s.spawn(move || each(data, from, until))
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or_else(|p| std::panic::resume_unwind(p)))
            .collect()
    });
    let mut out = Vec::with_capacity(results.len());
    let mut at = start;
    for (result, &from) in results.into_iter().zip(&cuts) {
        if from != at {
            out.push(each(data, at, usize::MAX)?);
            break;
        }
        let stretch = result?;
        at = stretch.stopped();
        out.push(stretch);
    }
    Ok(out)
}

/// Where to cut the DATA section `start..` of `data` into up to `pieces` stretches: at the
/// first `#id =` at a line's start after each even cut. A cut may fall inside a string that
/// holds such a line; the stretch before it then stops elsewhere, and the stitching notices.
fn cuts(data: &[u8], start: usize, pieces: usize) -> Vec<usize> {
    let mut out = vec![start];
    let step = (data.len() - start) / pieces.max(1);
    for k in 1..pieces {
        let mut at = start + k * step;
        while let Some(nl) = memchr::memchr(b'\n', &data[at..]) {
            at += nl + 1;
            if record_head(data, at).is_some() {
                break;
            }
        }
        if at > *out.last().unwrap_or(&start) && at < data.len() {
            out.push(at);
        }
    }
    out
}

/// The first type name of the record whose value starts at `body`, as [`type_names`] gives it,
/// without collecting the others.
pub fn first_type_name(data: &[u8], body: usize) -> &[u8] {
    if data.get(body) == Some(&b'(') {
        identifier(data, skip_blanks_and_comments(data, body + 1))
    } else {
        identifier(data, body)
    }
}

/// The identifier (letters, digits, `_`) at `at`; empty if there is none.
pub(super) fn identifier(data: &[u8], at: usize) -> &[u8] {
    let len = data[at..]
        .iter()
        .take_while(|b| b.is_ascii_alphanumeric() || **b == b'_')
        .count();
    &data[at..at + len]
}

/// The offset just past the `DATA;` (or `DATA(...);`) that opens the data section.
pub(crate) fn data_section(data: &[u8]) -> Option<usize> {
    let mut at = 0;
    loop {
        at = skip_blanks_and_comments(data, at);
        if at >= data.len() {
            return None;
        }
        if data[at..].starts_with(b"DATA") {
            let after = skip_blanks_and_comments(data, at + 4);
            match data.get(after)? {
                b';' => return Some(after + 1),
                b'(' => {
                    let mut ignored: Vec<u64> = Vec::new();
                    let end = scan_group(data, after, &mut ignored)?;
                    let end = skip_blanks_and_comments(data, end);
                    return (data.get(end) == Some(&b';')).then_some(end + 1);
                }
                _ => {}
            }
        }
        // Past the next statement of the header.
        let mut ignored: Vec<u64> = Vec::new();
        at = scan_value(data, at, &mut ignored)?;
    }
}

/// `#id =` at `at`: the id and the offset after `=`.
fn record_head(data: &[u8], at: usize) -> Option<(u64, usize)> {
    let digits = at + 1;
    if data.get(at) != Some(&b'#') {
        return None;
    }
    let len = data[digits..]
        .iter()
        .take_while(|b| b.is_ascii_digit())
        .count();
    let id = std::str::from_utf8(&data[digits..digits + len])
        .ok()?
        .parse()
        .ok()?;
    let eq = skip_blanks_and_comments(data, digits + len);
    (data.get(eq) == Some(&b'=')).then_some((id, eq + 1))
}

/// Where a scan ends.
#[derive(Clone, Copy, PartialEq)]
enum End {
    /// Just past the `;` that ends the statement.
    Statement,
    /// Just past the `)` that closes the group opening where the scan starts.
    Group,
}

/// From `at` to its [`End`], collecting `#id` references (outside strings, binary literals
/// and comments) into `refs`. `None` if the data ends first.
fn scan_to(end: End, data: &[u8], mut at: usize, refs: &mut impl References) -> Option<usize> {
    let mut depth = 0usize;
    while at < data.len() {
        match data[at] {
            b';' if end == End::Statement => return Some(at + 1),
            b'(' => {
                depth += 1;
                at += 1;
            }
            b')' => {
                depth = depth.saturating_sub(1);
                at += 1;
                if end == End::Group && depth == 0 {
                    return Some(at);
                }
            }
            b'\'' => at = past_string(data, at)?,
            b'"' => at = at + 1 + memchr::memchr(b'"', &data[at + 1..])? + 1,
            b'/' if data.get(at + 1) == Some(&b'*') => at = past_comment(data, at)?,
            b'#' => at = scan_reference(data, at, refs),
            _ => at += 1,
        }
    }
    None
}

fn scan_value(data: &[u8], at: usize, refs: &mut impl References) -> Option<usize> {
    scan_to(End::Statement, data, at, refs)
}

fn scan_group(data: &[u8], at: usize, refs: &mut impl References) -> Option<usize> {
    scan_to(End::Group, data, at, refs)
}

/// Past the `#id` at `at`, its id pushed onto `refs`.
fn scan_reference(data: &[u8], at: usize, refs: &mut impl References) -> usize {
    let digits = &data[at + 1..];
    let len = digits.iter().take_while(|b| b.is_ascii_digit()).count();
    if let Some(id) = std::str::from_utf8(&digits[..len])
        .ok()
        .and_then(|s| s.parse().ok())
    {
        refs.push_reference(id, at);
    }
    at + 1 + len
}

/// Just past the string whose opening quote is at `at` (`''` is a quote inside it).
pub(super) fn past_string(data: &[u8], at: usize) -> Option<usize> {
    let mut i = at + 1;
    loop {
        let quote = i + memchr::memchr(b'\'', &data[i..])?;
        if data.get(quote + 1) == Some(&b'\'') {
            i = quote + 2;
        } else {
            return Some(quote + 1);
        }
    }
}

/// Just past the comment opening at `at`.
fn past_comment(data: &[u8], at: usize) -> Option<usize> {
    memchr::memmem::find(&data[at + 2..], b"*/").map(|end| at + 2 + end + 2)
}

pub(super) fn skip_blanks_and_comments(data: &[u8], mut at: usize) -> usize {
    loop {
        while at < data.len() && data[at].is_ascii_whitespace() {
            at += 1;
        }
        if data[at..].starts_with(b"/*") {
            match past_comment(data, at) {
                Some(end) => at = end,
                None => return data.len(),
            }
        } else {
            return at;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const FILE: &[u8] =
        b"ISO-10303-21;\nHEADER;\nFILE_DESCRIPTION(('a;b'),'2;1');\nENDSEC;\nDATA;\n\
        #1=PRODUCT('it''s; #9','n',$,(#2));\n\
        /* #77 in a comment; */ #2 = PRODUCT_CONTEXT('',#3,'mechanical');\n\
        #3=(NAMED_UNIT(*) LENGTH_UNIT() SI_UNIT(.MILLI.,.METRE.));\n\
        #4=SHAPE_DEFINITION_REPRESENTATION(#1,#3,\"0F\");\nENDSEC;\nEND-ISO-10303-21;\n";

    /// The records and references of `index`, to compare two scans.
    fn listing(index: &Index) -> Vec<(u64, Range<usize>, usize, Vec<u64>)> {
        index
            .records
            .iter()
            .map(|r| (r.id, r.text.clone(), r.body, index.refs_of(r).to_vec()))
            .collect()
    }

    #[test]
    fn a_scan_in_stretches_equals_one_on_one_thread_even_when_a_cut_falls_in_a_string() {
        let mut file = String::from("ISO-10303-21;\nHEADER;\nENDSEC;\nDATA;\n");
        for id in 1..400u64 {
            if id % 37 == 0 {
                // A string holding lines that look like records: a cut may land on them.
                let fake: String = (0..20)
                    .map(|k| format!("\n#{} = FAKE(#{id});", 9000 + k))
                    .collect();
                file.push_str(&format!("#{id} = NOTE('{fake}\n',#{});\n", id - 1));
            } else {
                file.push_str(&format!(
                    "#{id} = EDGE('',#{},(#{},#{}));\n",
                    id + 1,
                    id / 2,
                    id / 3
                ));
            }
        }
        file.push_str("ENDSEC;\nEND-ISO-10303-21;\n");
        let data = file.as_bytes();
        let one = Index::scan_with(data, 1).unwrap();
        assert_eq!(one.records.len(), 399);
        let starts: Vec<usize> = one.records.iter().map(|r| r.text.start).collect();
        assert!(
            cuts(data, one.preamble.end, 64)
                .iter()
                .any(|c| !starts.contains(c)),
            "no cut falls in a string: the test tests less than it says"
        );
        for threads in [2, 3, 7, 16, 64] {
            let many = Index::scan_with(data, threads).unwrap();
            assert_eq!(listing(&many), listing(&one), "{threads} stretches");
            assert_eq!(many.get(200).map(|r| r.id), Some(200));
            assert_eq!(many.preamble, one.preamble);
        }
        // Errors are found whichever stretch holds them.
        let twice = file.replace("#300 = EDGE", "#10 = EDGE");
        for threads in [1, 4] {
            let e = Index::scan_with(twice.as_bytes(), threads).unwrap_err();
            assert!(matches!(e, ScanError::Duplicate { id: 10, .. }), "{e:?}");
        }
        let cut = &data[..data.len() * 3 / 4];
        for threads in [1, 4] {
            let e = Index::scan_with(cut, threads).unwrap_err();
            assert!(matches!(e, ScanError::Unterminated { .. }), "{e:?}");
        }
    }

    #[test]
    fn records_their_types_and_references_are_found_past_strings_and_comments() {
        let index = Index::scan(FILE).unwrap();
        let ids: Vec<u64> = index.records.iter().map(|r| r.id).collect();
        assert_eq!(ids, [1, 2, 3, 4]);
        let one = index.get(1).unwrap();
        assert_eq!(index.refs_of(one), [2]);
        assert!(FILE[one.text.clone()].ends_with(b"(#2));"));
        assert_eq!(index.refs_of(index.get(2).unwrap()), [3]);
        assert_eq!(
            type_names(FILE, index.get(2).unwrap().body),
            [b"PRODUCT_CONTEXT"]
        );
        let complex = type_names(FILE, index.get(3).unwrap().body);
        assert_eq!(complex, [&b"NAMED_UNIT"[..], b"LENGTH_UNIT", b"SI_UNIT"]);
        let mut closure = index.closure([1]);
        closure.sort_unstable();
        assert_eq!(closure, [1, 2, 3]);
        assert!(FILE[index.preamble.clone()].ends_with(b"\nDATA;"));
    }

    #[test]
    fn sparse_ids_are_found_as_dense_ones_are() {
        // Ids far apart (a writer numbering by blocks) move the positions to a map midway.
        let file =
            b"DATA;\n#1=A(#900000000000);\n#7=B(#1);\n#900000000000=C(#7);\n#3=D();\nENDSEC;";
        let index = Index::scan(file).unwrap();
        for (id, position) in [(1, 0), (7, 1), (900000000000, 2), (3, 3)] {
            assert_eq!(index.position(id), Some(position), "#{id}");
        }
        assert_eq!(index.position(2), None);
        let mut closure = index.closure([7]);
        closure.sort_unstable();
        assert_eq!(closure, [1, 7, 900000000000]);
    }

    #[test]
    fn bad_files_are_named_by_what_is_wrong_where() {
        let error = |data: &[u8]| Index::scan(data).unwrap_err();
        assert_eq!(
            error(b"ISO-10303-21;\nHEADER;\nENDSEC;\n"),
            ScanError::NoData
        );
        let cut = b"ISO-10303-21;\nDATA;\n#1=PRODUCT('a',(#2));\n#2=PRODUCT('b";
        assert_eq!(error(cut), ScanError::Unterminated { id: 2, at: 42 });
        let twice = b"DATA;\n#1=A();\n#1=B();\nENDSEC;";
        let duplicate = ScanError::Duplicate {
            id: 1,
            first: 6,
            second: 14,
        };
        assert_eq!(error(twice), duplicate);
        assert_eq!(
            error(b"DATA;\nPRODUCT();\nENDSEC;"),
            ScanError::NotARecord { at: 6 }
        );
    }
}
