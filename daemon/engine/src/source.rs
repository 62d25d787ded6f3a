//! Reading a CAD source — STEP, IGES or OCCT's BREP, plain or gzip-compressed — recognised by
//! its content (not its extension), checked and content-hashed before any kernel sees it.

use crate::external_refs;
use std::io::Read;
use std::path::Path;

/// The formats a source may be in, told apart by content.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CadFormat {
    /// ISO 10303-21 (STEP AP203, AP214, AP242).
    Step,
    /// IGES 5.x: fixed 80-column records, the section letter in column 73.
    Iges,
    /// OCCT's own B-rep text (BRepTools), one shape.
    Brep,
}

impl CadFormat {
    /// Its name in messages.
    pub fn name(self) -> &'static str {
        match self {
            CadFormat::Step => "STEP",
            CadFormat::Iges => "IGES",
            CadFormat::Brep => "BREP",
        }
    }
}

/// A CAD file's bytes, decompressed, with its format and content hash. (Named for the format
/// it first read; STEP, IGES and BREP all arrive as one.)
#[derive(Debug, Clone)]
pub struct StepSource {
    /// The file name (for messages and as the scene's display name).
    pub name: String,
    /// What the content is.
    pub format: CadFormat,
    /// The file's text, decompressed.
    pub data: Vec<u8>,
    /// BLAKE3 of `data`.
    pub hash: [u8; 32],
    /// The file's size as it came (compressed or not), bytes.
    pub raw_bytes: u64,
    /// The files a multi-file assembly refers to that were found beside it (empty for a
    /// single file). `hash` covers them.
    pub references: Vec<Reference>,
}

/// A file a multi-file STEP assembly refers to, decompressed, under the name the referring
/// file gives it (relative to the main file's directory, `/`-separated).
#[derive(Debug, Clone, PartialEq)]
pub struct Reference {
    /// The name, e.g. `as1-nut.stp` or `parts/nut.stp`.
    pub name: String,
    /// Its text.
    pub data: Vec<u8>,
}

/// Why a source cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    /// The file cannot be opened or read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// What the OS said.
        source: std::io::Error,
    },
    /// The file is gzip but does not decompress.
    #[error("{path} looks gzip-compressed but does not decompress: {source}")]
    Gzip {
        /// The file.
        path: String,
        /// What flate2 said.
        source: std::io::Error,
    },
    /// The file is gzip and expands far beyond what a CAD file compresses to.
    #[error("{path} expands past {limit} bytes, {ratio}x its compressed size (CAD files compress about 4-10x): refused as a likely gzip bomb")]
    Expands {
        /// The file.
        path: String,
        /// The most it may expand to, bytes.
        limit: u64,
        /// That limit over the compressed size.
        ratio: u64,
    },
    /// A name the file gives an external document cannot be followed.
    #[error("{path}: {source}")]
    BadReference {
        /// The file that names it.
        path: String,
        /// What is wrong with the name.
        source: crate::external_refs::BadReference,
    },
    /// A file the assembly refers to exists beside it but may not be read.
    #[error("{path} refers to {name}, which cannot be used: {reason}")]
    Reference {
        /// The file that names it.
        path: String,
        /// The name it gives.
        name: String,
        /// Why not.
        reason: String,
    },
    /// A zip that is not a multi-file assembly cadmesh can read.
    #[error("{path} is a zip archive but cannot be imported: {detail}")]
    Zip {
        /// The archive.
        path: String,
        /// What is wrong.
        detail: String,
    },
    /// The file is none of the formats read.
    #[error("{path} is not a STEP file (nor IGES or BREP): it does not start with \"ISO-10303-21;\", an IGES start record or a BREP header (starts with {start:?})")]
    NotStep {
        /// The file.
        path: String,
        /// Its first characters, for the message.
        start: String,
    },
}

/// `model.step.gz` → `model`: the name a file's outputs take (without `.gz` or `.zip` and
/// without its extension; `as1-main.stp.zip`, a multi-file assembly zipped by the CLI, →
/// `as1-main`).
pub fn file_stem(path: &Path) -> String {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let name = [".gz", ".GZ", ".zip", ".ZIP"]
        .iter()
        .find_map(|suffix| name.strip_suffix(suffix))
        .unwrap_or(&name);
    match name.rsplit_once('.') {
        Some((stem, _)) if !stem.is_empty() => stem.to_owned(),
        _ => name.to_owned(),
    }
}

impl StepSource {
    /// Reads `path`, decompressing gzip (by magic number, whatever the extension), with the
    /// files it refers to when it is the main file of a multi-file assembly.
    pub fn read(path: &Path) -> Result<StepSource, SourceError> {
        StepSource::read_checked(path, &|_| Ok(()))
    }

    /// [`StepSource::read`], asking `check` about every referenced file (by its canonical path)
    /// before reading it: a server refuses what its policy does not allow.
    pub fn read_checked(path: &Path, check: &ReferenceCheck) -> Result<StepSource, SourceError> {
        let shown = path.display().to_string();
        let raw = std::fs::read(path).map_err(|source| SourceError::Io {
            path: shown.clone(),
            source,
        })?;
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| shown.clone());
        // A zip brings its own references.
        let archive = raw.starts_with(b"PK\x03\x04");
        let mut source = StepSource::from_bytes(&name, raw)?;
        if !archive
            && source.format == CadFormat::Step
            && external_refs::mentions_documents(&source.data)
        {
            let dir = path
                .canonicalize()
                .map_err(|source| SourceError::Io {
                    path: shown.clone(),
                    source,
                })?
                .parent()
                .map(Path::to_path_buf)
                .unwrap_or_default();
            let mut fetch =
                |referrer: &str, relative: &str| fetch_beside(&dir, referrer, relative, check);
            source.references = load_references(&shown, &source.data, &mut fetch)?;
            source.hash = content_hash(&source.data, &source.references);
        }
        Ok(source)
    }

    /// Checks and hashes bytes that came from elsewhere (an upload).
    /// A zip is a multi-file assembly uploaded whole: its one CAD file that no other refers to
    /// is the main file, and the files it refers to come from the archive.
    pub fn from_bytes(name: &str, raw: Vec<u8>) -> Result<StepSource, SourceError> {
        if raw.starts_with(b"PK\x03\x04") {
            return StepSource::from_zip(name, raw);
        }
        StepSource::single(name, raw)
    }

    /// One file's bytes, gzip or not.
    fn single(name: &str, raw: Vec<u8>) -> Result<StepSource, SourceError> {
        let raw_bytes = raw.len() as u64;
        let data = if raw.starts_with(&[0x1f, 0x8b]) {
            let limit = expanded_limit(raw_bytes);
            let mut out = Vec::with_capacity(raw.len() * 4);
            flate2::read::MultiGzDecoder::new(raw.as_slice())
                .take(limit + 1)
                .read_to_end(&mut out)
                .map_err(|source| SourceError::Gzip {
                    path: name.to_owned(),
                    source,
                })?;
            if out.len() as u64 > limit {
                return Err(SourceError::Expands {
                    path: name.to_owned(),
                    limit,
                    ratio: limit / raw_bytes.max(1),
                });
            }
            out
        } else {
            raw
        };
        let Some(format) = detect(&data) else {
            let start: String = String::from_utf8_lossy(&data[..data.len().min(24)]).into_owned();
            return Err(SourceError::NotStep {
                path: name.to_owned(),
                start,
            });
        };
        let hash = *blake3::hash(&data).as_bytes();
        Ok(StepSource {
            name: name.to_owned(),
            format,
            data,
            hash,
            raw_bytes,
            references: Vec::new(),
        })
    }
}

impl StepSource {
    fn from_zip(name: &str, raw: Vec<u8>) -> Result<StepSource, SourceError> {
        let raw_bytes = raw.len() as u64;
        let bad = |detail: String| SourceError::Zip {
            path: name.to_owned(),
            detail,
        };
        let mut archive = zip::ZipArchive::new(std::io::Cursor::new(raw.as_slice()))
            .map_err(|e| bad(e.to_string()))?;
        if archive.len() > external_refs::MAX_REFERENCES + 1 {
            return Err(bad(format!("it holds {} entries", archive.len())));
        }
        // Decompressed, the whole archive is held to the same bound as a gzip file.
        let limit = expanded_limit(raw_bytes);
        let mut total = 0u64;
        let mut cad: std::collections::BTreeMap<String, StepSource> = Default::default();
        for i in 0..archive.len() {
            let mut entry = archive.by_index(i).map_err(|e| bad(e.to_string()))?;
            if entry.is_dir() {
                continue;
            }
            let Some(path) = entry.enclosed_name() else {
                return Err(bad(format!(
                    "entry {:?} has a path that leaves the archive",
                    entry.name()
                )));
            };
            let entry_name = path
                .components()
                .map(|c| c.as_os_str().to_string_lossy())
                .collect::<Vec<_>>()
                .join("/");
            let mut data = Vec::new();
            (&mut entry)
                .take(limit - total + 1)
                .read_to_end(&mut data)
                .map_err(|e| bad(format!("entry {entry_name}: {e}")))?;
            total += data.len() as u64;
            if total > limit {
                return Err(SourceError::Expands {
                    path: name.to_owned(),
                    limit,
                    ratio: limit / raw_bytes.max(1),
                });
            }
            // Decoded once, here: the CAD files by name (a README or a drawing is left out).
            match StepSource::single(&entry_name, data) {
                Ok(file) => {
                    cad.insert(entry_name, file);
                }
                Err(SourceError::NotStep { .. }) => {}
                Err(e) => return Err(e),
            }
        }
        // Which of them another one refers to.
        let mut referenced = std::collections::HashSet::new();
        for (entry_name, file) in &cad {
            if file.format != CadFormat::Step {
                continue;
            }
            let names = external_refs::referenced_names(&file.data).map_err(|e| {
                SourceError::BadReference {
                    path: format!("{name}: {entry_name}"),
                    source: e,
                }
            })?;
            for n in names {
                let target = resolve(&directory_of(entry_name), &n);
                if target != *entry_name {
                    referenced.insert(target);
                }
            }
        }
        let roots: Vec<String> = cad
            .keys()
            .filter(|n| !referenced.contains(*n))
            .cloned()
            .collect();
        if roots.len() != 1 {
            let names: Vec<&str> = roots.iter().map(String::as_str).collect();
            return Err(bad(if names.is_empty() {
                "it holds no STEP, IGES or BREP file that is not part of another".to_owned()
            } else {
                format!(
                    "it holds {} CAD files that no other refers to ({}): one assembly per zip, its main file and the files that file refers to",
                    names.len(),
                    names.join(", ")
                )
            }));
        }
        let main_entry = &roots[0];
        let mut main = cad
            .remove(main_entry)
            .ok_or_else(|| bad(format!("{main_entry} went missing from the archive")))?;
        let main_dir = directory_of(main_entry);
        let main_name = main_entry[main_dir.len()..].to_owned();
        // Each name is fetched once (`load_references` keeps what it found): moved, not copied.
        let mut fetch = |_: &str, relative: &str| Ok(cad.remove(&resolve(&main_dir, relative)));
        main.references = load_references(&main_name, &main.data, &mut fetch)?;
        main.hash = content_hash(&main.data, &main.references);
        main.name = main_name;
        main.raw_bytes = raw_bytes;
        Ok(main)
    }
}

impl StepSource {
    /// The main file and the files it refers to as one zip (deflated), for an upload that
    /// [`StepSource::from_bytes`] reads back with the same content hash.
    pub fn archive(&self) -> std::io::Result<Vec<u8>> {
        use std::io::Write;
        let mut zip = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
        let options = zip::write::SimpleFileOptions::default()
            .compression_method(zip::CompressionMethod::Deflated);
        let files = std::iter::once((self.name.as_str(), self.data.as_slice())).chain(
            self.references
                .iter()
                .map(|r| (r.name.as_str(), r.data.as_slice())),
        );
        for (name, data) in files {
            zip.start_file(name, options)
                .map_err(std::io::Error::other)?;
            zip.write_all(data)?;
        }
        Ok(zip.finish().map_err(std::io::Error::other)?.into_inner())
    }
}

/// A server's say on a referenced file (its canonical path): `Err(reason)` refuses it.
pub type ReferenceCheck = dyn Fn(&Path) -> Result<(), String>;

/// The content hash of a main file with its references: of the main file alone when it has
/// none (so single files keep the keys they always had), else of every file and its name.
fn content_hash(data: &[u8], references: &[Reference]) -> [u8; 32] {
    if references.is_empty() {
        return *blake3::hash(data).as_bytes();
    }
    let mut h = blake3::Hasher::new();
    h.update(&(data.len() as u64).to_le_bytes());
    h.update(data);
    for r in references {
        h.update(&(r.name.len() as u64).to_le_bytes());
        h.update(r.name.as_bytes());
        h.update(&(r.data.len() as u64).to_le_bytes());
        h.update(&r.data);
    }
    *h.finalize().as_bytes()
}

/// Fetches a referenced file, decoded: `Some` when a CAD file of that name is there (a
/// document that is not CAD — a drawing, a PDF — is no part; should the file need it as one,
/// the kernel reports it missing).
type Fetch<'a> = dyn FnMut(&str, &str) -> Result<Option<StepSource>, SourceError> + 'a;

/// The directory part of a name relative to the main file's directory (`parts/nut.stp` →
/// `parts/`, `nut.stp` → ``), against which the names that file gives are resolved.
fn directory_of(name: &str) -> String {
    match name.rsplit_once('/') {
        Some((parent, _)) => format!("{parent}/"),
        None => String::new(),
    }
}

/// A name a file in `directory` gives, relative to the main file's directory, `/`-separated.
fn resolve(directory: &str, name: &str) -> String {
    format!("{directory}{}", name.replace('\\', "/"))
}

/// The files `data` (the main file, named `main`) refers to, and those they refer to, that
/// `fetch` finds (by name relative to the main file's directory). Names not found are left for
/// the kernel to report as missing, with its own idea of which names are references.
fn load_references(
    main: &str,
    data: &[u8],
    fetch: &mut Fetch<'_>,
) -> Result<Vec<Reference>, SourceError> {
    let bad = |path: &str, source| SourceError::BadReference {
        path: path.to_owned(),
        source,
    };
    let mut found: Vec<Reference> = Vec::new();
    // (the referring file's name for messages, its directory relative to the main file's,
    // the names it gives)
    let mut pending = vec![(
        main.to_owned(),
        String::new(),
        external_refs::referenced_names(data).map_err(|e| bad(main, e))?,
    )];
    while let Some((referrer, base, names)) = pending.pop() {
        for name in names {
            let relative = resolve(&base, &name);
            if found.iter().any(|r| r.name == relative) {
                continue;
            }
            let Some(file) = fetch(&referrer, &relative)? else {
                continue;
            };
            if found.len() == external_refs::MAX_REFERENCES {
                return Err(bad(main, external_refs::BadReference::TooMany));
            }
            if file.format == CadFormat::Step && external_refs::mentions_documents(&file.data) {
                let nested =
                    external_refs::referenced_names(&file.data).map_err(|e| bad(&relative, e))?;
                pending.push((relative.clone(), directory_of(&relative), nested));
            }
            found.push(Reference {
                name: relative,
                data: file.data,
            });
        }
    }
    found.sort_by(|a, b| a.name.cmp(&b.name));
    Ok(found)
}

/// A referenced file from the main file's directory `dir`: inside it (a symbolic link out of
/// it is refused) and allowed by `check`.
fn fetch_beside(
    dir: &Path,
    referrer: &str,
    relative: &str,
    check: &ReferenceCheck,
) -> Result<Option<StepSource>, SourceError> {
    let full = dir.join(relative);
    if !full.is_file() {
        return Ok(None);
    }
    let refuse = |reason: String| SourceError::Reference {
        path: referrer.to_owned(),
        name: relative.to_owned(),
        reason,
    };
    let canonical = full.canonicalize().map_err(|e| refuse(e.to_string()))?;
    if !canonical.starts_with(dir) {
        return Err(refuse(format!(
            "it resolves to {}, outside the main file's directory",
            canonical.display()
        )));
    }
    check(&canonical).map_err(refuse)?;
    let raw = std::fs::read(&canonical).map_err(|e| refuse(e.to_string()))?;
    match StepSource::single(relative, raw) {
        Ok(file) => Ok(Some(file)),
        Err(SourceError::NotStep { .. }) => Ok(None),
        Err(e) => Err(e),
    }
}

/// The most a gzip file of `compressed` bytes may expand to: 100 times its size (real CAD files
/// compress 4-10x; plant-1435 is 4.8x), and never less than 64 MiB.
pub fn expanded_limit(compressed: u64) -> u64 {
    compressed.saturating_mul(100).max(64 << 20)
}

/// The format of `data`, by content; None for none of them.
pub fn detect(data: &[u8]) -> Option<CadFormat> {
    if looks_like_step(data) {
        return Some(CadFormat::Step);
    }
    let text = data.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(data);
    let trimmed = text.trim_ascii_start();
    if trimmed.starts_with(b"DBRep_DrawableShape") || trimmed.starts_with(b"CASCADE Topology V") {
        return Some(CadFormat::Brep);
    }
    // IGES: the first record is 80 columns (72 of data, the section letter, a 7-digit sequence
    // number), from the Start section ('S') — or the Global one in files without a start.
    let first = text.split(|&b| b == b'\n').next().unwrap_or_default();
    let first = first.strip_suffix(b"\r").unwrap_or(first);
    let iges = first.len() >= 80
        && matches!(first[72], b'S' | b'G')
        && first[73..80]
            .iter()
            .all(|b| b.is_ascii_digit() || *b == b' ')
        && first[73..80].iter().any(u8::is_ascii_digit);
    iges.then_some(CadFormat::Iges)
}

/// ISO 10303-21 files open with "ISO-10303-21;" after an optional BOM, blanks and comments.
fn looks_like_step(data: &[u8]) -> bool {
    let mut rest = data.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(data);
    loop {
        let trimmed = rest.trim_ascii_start();
        if let Some(after) = trimmed.strip_prefix(b"/*") {
            match after.windows(2).position(|w| w == b"*/") {
                Some(end) => rest = &after[end + 2..],
                None => return false,
            }
        } else {
            return trimmed.starts_with(b"ISO-10303-21;");
        }
    }
}

#[cfg(test)]
mod tests {

    #[test]
    fn outputs_are_named_after_the_input_without_its_extensions() {
        assert_eq!(
            super::file_stem(Path::new("/a/plant-215.step.gz")),
            "plant-215"
        );
        assert_eq!(super::file_stem(Path::new("as1-oc-214.stp")), "as1-oc-214");
        assert_eq!(super::file_stem(Path::new("as1-main.stp.zip")), "as1-main");
        assert_eq!(super::file_stem(Path::new("as1.zip")), "as1");
        assert_eq!(super::file_stem(Path::new("noext")), "noext");
        assert_eq!(super::file_stem(Path::new("v1.2.step")), "v1.2");
    }
    use super::*;
    use std::io::Write;

    #[test]
    fn accepts_step_with_bom_and_comment() {
        let s = StepSource::from_bytes(
            "a.step",
            b"\xEF\xBB\xBF/* hi */\nISO-10303-21;\nHEADER;".to_vec(),
        );
        assert!(s.is_ok());
    }

    #[test]
    fn a_gzip_bomb_is_refused_before_it_fills_memory() {
        use std::io::Write;
        let mut z = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::best());
        z.write_all(b"ISO-10303-21;\n").unwrap();
        let zeros = vec![0u8; 1 << 20];
        for _ in 0..80 {
            z.write_all(&zeros).unwrap();
        }
        let bomb = z.finish().unwrap();
        let err = StepSource::from_bytes("bomb.step.gz", bomb).unwrap_err();
        assert!(matches!(err, SourceError::Expands { .. }), "{err}");
        assert!(err.to_string().contains("bomb.step.gz"), "{err}");
    }

    #[test]
    fn iges_and_brep_are_told_by_their_content() {
        let mut iges = format!("{:<72}S{:>7}\r\n", "a start record", 1).into_bytes();
        iges.extend(format!("{:<72}G{:>7}\n", ",,", 1).as_bytes());
        assert_eq!(super::detect(&iges), Some(super::CadFormat::Iges));
        let brep = b"\nDBRep_DrawableShape\n\nCASCADE Topology V1, (c) Matra-Datavision\n";
        assert_eq!(super::detect(brep), Some(super::CadFormat::Brep));
        assert_eq!(
            super::detect(b"ISO-10303-21;\n"),
            Some(super::CadFormat::Step)
        );
        // Short lines, or no sequence number in columns 74-80, are not IGES.
        assert_eq!(super::detect(b"S      1\n"), None);
        let no_number = format!("{:<72}S{:>7}\n", "x", "abc");
        assert_eq!(super::detect(no_number.as_bytes()), None);
        let source = StepSource::from_bytes("part.igs", iges).unwrap();
        assert_eq!(source.format, super::CadFormat::Iges);
    }

    #[test]
    fn rejects_other_files_naming_them() {
        let err = StepSource::from_bytes("model.obj", b"v 0 0 0\n".to_vec()).unwrap_err();
        assert!(
            err.to_string().contains("model.obj is not a STEP file"),
            "{err}"
        );
    }

    #[test]
    fn gzip_is_transparent_and_hash_is_of_the_content() {
        let text = b"ISO-10303-21;\nHEADER;ENDSEC;".to_vec();
        let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
        gz.write_all(&text).unwrap();
        let zipped = StepSource::from_bytes("a.step.gz", gz.finish().unwrap()).unwrap();
        let plain = StepSource::from_bytes("a.step", text).unwrap();
        assert_eq!(zipped.hash, plain.hash);
        let err = StepSource::from_bytes("b.gz", vec![0x1f, 0x8b, 0, 1, 2]).unwrap_err();
        assert!(matches!(err, SourceError::Gzip { .. }));
    }

    /// A main file naming `parts/nut.stp` (which names `bolt.stp` beside itself) and a
    /// drawing that is no CAD file.
    fn multi_file(dir: &Path) -> std::path::PathBuf {
        let step = |body: &str| {
            format!("ISO-10303-21;\nHEADER;\nENDSEC;\nDATA;\n{body}ENDSEC;\nEND-ISO-10303-21;\n")
        };
        std::fs::create_dir_all(dir.join("parts")).unwrap();
        let main = dir.join("main.stp");
        std::fs::write(
            &main,
            step("#1 = DOCUMENT_FILE('parts/nut.stp','',$,#2,'',$);\n#3 = DOCUMENT_FILE('drawing.pdf','',$,#2,'',$);\n"),
        )
        .unwrap();
        std::fs::write(
            dir.join("parts/nut.stp"),
            step("#1 = EXTERNAL_SOURCE(IDENTIFIER('bolt.stp'));\n"),
        )
        .unwrap();
        std::fs::write(
            dir.join("parts/bolt.stp"),
            step("#1 = PRODUCT('bolt','bolt','',(#2));\n"),
        )
        .unwrap();
        std::fs::write(dir.join("drawing.pdf"), b"%PDF-1.4").unwrap();
        main
    }

    #[test]
    fn a_main_file_brings_the_files_it_refers_to_and_they_count_in_its_hash() {
        let dir = tempfile::tempdir().unwrap();
        let main = multi_file(dir.path());
        let source = StepSource::read(&main).unwrap();
        let names: Vec<&str> = source.references.iter().map(|r| r.name.as_str()).collect();
        assert_eq!(names, ["parts/bolt.stp", "parts/nut.stp"]);
        assert_ne!(source.hash, *blake3::hash(&source.data).as_bytes());
        std::fs::write(
            dir.path().join("parts/bolt.stp"),
            "ISO-10303-21;\nDATA;\n#1 = PRODUCT('b2','b2','',(#2));\nENDSEC;\n",
        )
        .unwrap();
        let changed = StepSource::read(&main).unwrap();
        assert_ne!(
            changed.hash, source.hash,
            "a changed part file changes the key"
        );
        // The same files in a zip (under a folder, beside a file nobody names) are the same
        // source.
        let zipped = StepSource::from_bytes("upload.zip", changed.archive().unwrap()).unwrap();
        assert_eq!(zipped.name, "main.stp");
        assert_eq!(zipped.hash, changed.hash);
        assert_eq!(zipped.references, changed.references);
    }

    #[test]
    fn a_reference_that_leaves_the_directory_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let inside = dir.path().join("inside");
        let main = multi_file(&inside);
        // A symbolic link out of the main file's directory.
        let outside = dir.path().join("secret.stp");
        std::fs::write(&outside, "ISO-10303-21;\nDATA;\nENDSEC;\n").unwrap();
        std::fs::remove_file(inside.join("parts/bolt.stp")).unwrap();
        std::os::unix::fs::symlink(&outside, inside.join("parts/bolt.stp")).unwrap();
        let err = StepSource::read(&main).unwrap_err().to_string();
        assert!(
            err.contains("bolt.stp") && err.contains("outside the main file's directory"),
            "{err}"
        );
        // A check that says no names the file and the reason.
        std::fs::remove_file(inside.join("parts/bolt.stp")).unwrap();
        let err = StepSource::read_checked(&main, &|p| {
            if p.ends_with("nut.stp") {
                Err("not today".into())
            } else {
                Ok(())
            }
        })
        .unwrap_err()
        .to_string();
        assert!(
            err.contains("parts/nut.stp") && err.contains("not today"),
            "{err}"
        );
    }

    #[test]
    fn a_zip_must_hold_one_assembly() {
        let dir = tempfile::tempdir().unwrap();
        let main = multi_file(dir.path());
        let mut two = StepSource::read(&main).unwrap();
        two.references.push(Reference {
            name: "other.stp".into(),
            data: b"ISO-10303-21;\nDATA;\nENDSEC;\n".to_vec(),
        });
        let err = StepSource::from_bytes("two.zip", two.archive().unwrap())
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("two.zip") && err.contains("main.stp") && err.contains("other.stp"),
            "{err}"
        );
        let err = StepSource::from_bytes("cut.zip", b"PK\x03\x04 not really".to_vec()).unwrap_err();
        assert!(matches!(err, SourceError::Zip { .. }), "{err}");
    }
}
