//! The files a multi-file STEP assembly refers to, found in its Part 21 text.
//!
//! CATIA V5 and the CAx-IF rounds write an assembly as a main file whose parts are external
//! documents: `DOCUMENT_FILE('as1-nut.stp',…)`, tied to a product by an
//! `APPLIED_EXTERNAL_IDENTIFICATION_ASSIGNMENT('as1-nut.stp',…)` or an
//! `EXTERNAL_SOURCE(IDENTIFIER('as1-nut.stp'))`. OCCT's reader resolves those names against the
//! main file's directory and opens them itself; cadmesh reads them first (so that they count in
//! the cache key and travel to a worker with the main file) and lets OCCT find them in a private
//! directory. A name that points above its directory or is absolute is refused here, before OCCT
//! could open a file nobody chose.

use memchr::memmem;

/// Entity types whose strings may name an external document (OCCT's `STEPConstruct_ExternRefs`
/// takes the name from any of them).
const NAMING_TYPES: &[&[u8]] = &[
    b"DOCUMENT_FILE",
    b"APPLIED_EXTERNAL_IDENTIFICATION_ASSIGNMENT",
    b"EXTERNAL_SOURCE",
    b"DOCUMENT",
];

/// The most references one file may name: a real main file names one per distinct part.
pub const MAX_REFERENCES: usize = 10_000;

/// A reference name cadmesh will not resolve.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BadReference {
    /// The name leaves the main file's directory.
    #[error("entity #{entity} refers to the external file {name:?}, which is outside the main file's directory (an absolute path or one through \"..\"): refused")]
    Outside {
        /// The entity that names it.
        entity: u64,
        /// The name as written.
        name: String,
    },
    /// More names than any real assembly has.
    #[error("it names more than {MAX_REFERENCES} external files")]
    TooMany,
}

/// The file names `data` (Part 21 text) refers to as external documents, relative to its own
/// directory, in the order first named, without duplicates. Strings that cannot be file names
/// (empty, `#12`-style ids, no extension) are skipped.
pub fn referenced_names(data: &[u8]) -> Result<Vec<String>, BadReference> {
    let mut names: Vec<String> = Vec::new();
    for ty in NAMING_TYPES {
        for at in memmem::find_iter(data, ty) {
            let Some(entity) = record_start(data, at) else {
                continue;
            };
            let rest = &data[at + ty.len()..];
            if rest.first() != Some(&b'(') {
                continue; // a longer type name that starts with this one
            }
            for name in strings(record(rest)) {
                if !looks_like_file(&name) {
                    continue;
                }
                if !stays_inside(&name) {
                    return Err(BadReference::Outside { entity, name });
                }
                if !names.contains(&name) {
                    if names.len() == MAX_REFERENCES {
                        return Err(BadReference::TooMany);
                    }
                    names.push(name);
                }
            }
        }
    }
    Ok(names)
}

/// Whether the file names external documents at all (a cheap test before a full scan).
pub fn mentions_documents(data: &[u8]) -> bool {
    memmem::find(data, b"DOCUMENT_FILE").is_some()
        || memmem::find(data, b"EXTERNAL_SOURCE").is_some()
}

/// [`mentions_documents`] for the file at `path` (gzip or not), read in pieces: a client asks
/// before uploading a file it need not hold in memory.
pub fn file_mentions_documents(path: &std::path::Path) -> std::io::Result<bool> {
    use std::io::Read;
    let mut file = std::io::BufReader::new(std::fs::File::open(path)?);
    let gzip = std::io::BufRead::fill_buf(&mut file)?.starts_with(&[0x1f, 0x8b]);
    let mut reader: Box<dyn Read> = if gzip {
        Box::new(flate2::read::MultiGzDecoder::new(file))
    } else {
        Box::new(file)
    };
    // Each piece keeps the tail of the one before, so a name split between them is found.
    const TAIL: usize = 64;
    let mut piece = vec![0u8; 1 << 20];
    let mut kept = 0;
    loop {
        let n = reader.read(&mut piece[kept..])?;
        if n == 0 {
            return Ok(false);
        }
        let filled = kept + n;
        if mentions_documents(&piece[..filled]) {
            return Ok(true);
        }
        kept = TAIL.min(filled);
        piece.copy_within(filled - kept..filled, 0);
    }
}

/// The entity number of the record whose type starts at `at`: `#12 = TYPE(` or `#12=TYPE(`,
/// or None when the type name is not a record's (inside a string, part of a complex entity).
fn record_start(data: &[u8], at: usize) -> Option<u64> {
    let before = &data[..at];
    let before = before.trim_ascii_end().strip_suffix(b"=")?.trim_ascii_end();
    let digits = before
        .iter()
        .rev()
        .take_while(|b| b.is_ascii_digit())
        .count();
    let number = &before[before.len() - digits..];
    let hash = before[..before.len() - digits].last()?;
    if digits == 0 || *hash != b'#' {
        return None;
    }
    std::str::from_utf8(number).ok()?.parse().ok()
}

/// The record's parameter text, up to its closing `;` outside strings.
fn record(rest: &[u8]) -> &[u8] {
    let mut in_string = false;
    for (i, &b) in rest.iter().enumerate() {
        match b {
            b'\'' => in_string = !in_string,
            b';' if !in_string => return &rest[..i],
            _ => {}
        }
    }
    rest
}

/// The string literals of a record (`''` is a quote inside one).
fn strings(record: &[u8]) -> Vec<String> {
    let mut out = Vec::new();
    let mut i = 0;
    while let Some(open) = memchr::memchr(b'\'', &record[i..]) {
        let mut j = i + open + 1;
        let mut text = Vec::new();
        loop {
            let Some(quote) = memchr::memchr(b'\'', &record[j..]) else {
                return out; // cut short
            };
            text.extend_from_slice(&record[j..j + quote]);
            if record.get(j + quote + 1) == Some(&b'\'') {
                text.push(b'\'');
                j += quote + 2;
            } else {
                j += quote + 1;
                break;
            }
        }
        out.push(String::from_utf8_lossy(&text).into_owned());
        i = j;
    }
    out
}

/// Whether a document name can be a file's: not empty, not an entity id, with an extension
/// (`Main:lbracket:::0`, a construction-history file's document, is not).
pub fn looks_like_file(name: &str) -> bool {
    let base = name.rsplit(['/', '\\']).next().unwrap_or(name);
    !name.is_empty()
        && !name.starts_with('#')
        && base
            .rsplit_once('.')
            .is_some_and(|(stem, ext)| !stem.is_empty() && !ext.is_empty())
}

/// Relative, and never through `..`.
fn stays_inside(name: &str) -> bool {
    let absolute = name.starts_with(['/', '\\']) || name.as_bytes().get(1) == Some(&b':');
    !absolute && !name.split(['/', '\\']).any(|part| part == "..")
}

#[cfg(test)]
mod tests {
    use super::*;

    const MAIN: &str = "ISO-10303-21;\nDATA;\n\
        #10 = PRODUCT('nut','nut','',(#1));\n\
        #259 = DOCUMENT_FILE('as1-nut.stp','',$,#260,'',$);\n\
        #260 = DOCUMENT_TYPE('');\n\
        #262 = DOCUMENT('','',$,#252);\n\
        #289 = APPLIED_EXTERNAL_IDENTIFICATION_ASSIGNMENT('as1-nut.stp',#290,\n  #291,(#1));\n\
        #291 = EXTERNAL_SOURCE(IDENTIFIER('parts/as1-rod.stp'));\n\
        #300 = DOCUMENT_REPRESENTATION_TYPE('digital',#259);\n\
        #301 = PRODUCT('a','DOCUMENT_FILE(''x.stp'')','',(#1));\n\
        ENDSEC;\n";

    #[test]
    fn names_are_found_once_each_and_ids_and_blanks_skipped() {
        assert!(mentions_documents(MAIN.as_bytes()));
        assert_eq!(
            referenced_names(MAIN.as_bytes()).unwrap(),
            vec!["as1-nut.stp".to_owned(), "parts/as1-rod.stp".to_owned()]
        );
        let plain = "ISO-10303-21;\nDATA;\n#1 = PRODUCT('a','b','',(#2));\nENDSEC;\n";
        assert!(!mentions_documents(plain.as_bytes()));
        assert!(referenced_names(plain.as_bytes()).unwrap().is_empty());
    }

    #[test]
    fn names_that_leave_the_directory_are_refused_naming_the_entity() {
        for (name, entity) in [("../../etc/x.stp", 7), ("/etc/x.stp", 7), ("C:\\x.stp", 7)] {
            let text = format!("DATA;\n#7 = DOCUMENT_FILE('{name}','',$,#8,'',$);\n");
            assert_eq!(
                referenced_names(text.as_bytes()),
                Err(BadReference::Outside {
                    entity,
                    name: name.to_owned()
                })
            );
        }
        let fine = "DATA;\n#7 = DOCUMENT_FILE('sub/..x.stp','',$,#8,'',$);\n";
        assert_eq!(referenced_names(fine.as_bytes()).unwrap(), ["sub/..x.stp"]);
    }

    #[test]
    fn a_file_is_scanned_in_pieces_gzip_or_not() {
        use std::io::Write;
        let dir = tempfile::tempdir().unwrap();
        // A name across the first piece's end, after 1 MiB of other records.
        let mut text = "ISO-10303-21;\nDATA;\n".to_owned();
        while text.len() < (1 << 20) - 6 {
            text.push_str("#1 = PRODUCT('a','b','',(#2));\n");
        }
        text.truncate((1 << 20) - 6);
        text.push_str("#7 = DOCUMENT_FILE('x.stp','',$,#8,'',$);\nENDSEC;\n");
        let plain = dir.path().join("main.stp");
        std::fs::write(&plain, &text).unwrap();
        assert!(file_mentions_documents(&plain).unwrap());
        let gz = dir.path().join("main.stp.gz");
        let mut enc = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
        enc.write_all(text.as_bytes()).unwrap();
        std::fs::write(&gz, enc.finish().unwrap()).unwrap();
        assert!(file_mentions_documents(&gz).unwrap());
        let single = dir.path().join("single.stp");
        std::fs::write(
            &single,
            "ISO-10303-21;\nDATA;\n#1 = PRODUCT('a','b','',(#2));\n",
        )
        .unwrap();
        assert!(!file_mentions_documents(&single).unwrap());
        assert!(file_mentions_documents(&dir.path().join("missing.stp")).is_err());
    }
}
