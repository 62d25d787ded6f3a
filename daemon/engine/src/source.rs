//! Reading a STEP source: plain or gzip-compressed, checked and content-hashed before any
//! kernel sees it.

use std::io::Read;
use std::path::Path;

/// A STEP file's bytes, decompressed, with its content hash.
#[derive(Debug, Clone)]
pub struct StepSource {
    /// The file name (for messages and as the scene's display name).
    pub name: String,
    /// The STEP text (ISO 10303-21), decompressed.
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
    /// The file is not ISO 10303-21.
    #[error("{path} is not a STEP file: it does not start with \"ISO-10303-21;\" (starts with {start:?})")]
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
            let mut out = Vec::with_capacity(raw.len() * 4);
            flate2::read::MultiGzDecoder::new(raw.as_slice())
                .read_to_end(&mut out)
                .map_err(|source| SourceError::Gzip {
                    path: name.to_owned(),
                    source,
                })?;
            out
        } else {
            raw
        };
        if !looks_like_step(&data) {
            let start: String = String::from_utf8_lossy(&data[..data.len().min(24)]).into_owned();
            return Err(SourceError::NotStep {
                path: name.to_owned(),
                start,
            });
        }
        let hash = *blake3::hash(&data).as_bytes();
        Ok(StepSource {
            name: name.to_owned(),
            data,
            hash,
            raw_bytes,
        })
    }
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
