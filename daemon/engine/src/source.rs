//! Reading a CAD source — STEP, IGES or OCCT's BREP, plain or gzip-compressed — recognised by
//! its content (not its extension), checked and content-hashed before any kernel sees it.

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
    /// The file is none of the formats read.
    #[error("{path} is not a STEP file (nor IGES or BREP): it does not start with \"ISO-10303-21;\", an IGES start record or a BREP header (starts with {start:?})")]
    NotStep {
        /// The file.
        path: String,
        /// Its first characters, for the message.
        start: String,
    },
}

/// `model.step.gz` → `model`: the name a file's outputs take (without `.gz` and without its
/// extension).
pub fn file_stem(path: &Path) -> String {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let name = name
        .strip_suffix(".gz")
        .or_else(|| name.strip_suffix(".GZ"))
        .unwrap_or(&name);
    match name.rsplit_once('.') {
        Some((stem, _)) if !stem.is_empty() => stem.to_owned(),
        _ => name.to_owned(),
    }
}

impl StepSource {
    /// Reads `path`, decompressing gzip (by magic number, whatever the extension).
    pub fn read(path: &Path) -> Result<StepSource, SourceError> {
        let shown = path.display().to_string();
        let raw = std::fs::read(path).map_err(|source| SourceError::Io {
            path: shown.clone(),
            source,
        })?;
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| shown.clone());
        StepSource::from_bytes(&name, raw)
    }

    /// Checks and hashes bytes that came from elsewhere (an upload).
    pub fn from_bytes(name: &str, raw: Vec<u8>) -> Result<StepSource, SourceError> {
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
        })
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
}
