//! Decoding of names from STEP files.
//!
//! ISO 10303-21 says strings are ISO 8859-1 with `\X2\…\X0\` escapes for anything else. Real
//! CAD systems also write raw UTF-8 (SolidWorks) or raw bytes of their Windows code page (CP1251
//! from Russian installations, CP1252 from Western ones) without declaring it. The kernel hands
//! names over as UTF-16 code units where every raw file byte is one unit ≤ 0xFF (it reads with
//! ISO 8859-1, which maps each byte to the same code point) and escapes are already decoded.
//!
//! [`NameDecoder`] decides once per file how to read the raw bytes: runs that are valid UTF-8
//! are UTF-8; otherwise the file's code page is guessed from all of its names together
//! ([`detect_codepage`]) unless the user named one.

use encoding_rs::Encoding;

/// How a file's raw name bytes are decoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Codepage(&'static Encoding);

impl Codepage {
    /// Windows-1251 (Cyrillic).
    pub const CP1251: Codepage = Codepage(encoding_rs::WINDOWS_1251);
    /// Windows-1252 (Western European), a superset of ISO 8859-1's printable range.
    pub const CP1252: Codepage = Codepage(encoding_rs::WINDOWS_1252);
    /// UTF-8, decoded lossily.
    pub const UTF8: Codepage = Codepage(encoding_rs::UTF_8);

    /// Parses a WHATWG encoding label: `cp1251`, `windows-1252`, `latin1`, `utf-8`, `shift_jis`…
    pub fn from_label(label: &str) -> Option<Codepage> {
        Encoding::for_label(label.trim().as_bytes()).map(Codepage)
    }

    /// The canonical name, e.g. "windows-1251".
    pub fn name(self) -> &'static str {
        self.0.name()
    }

    fn decode(self, bytes: &[u8]) -> String {
        self.0.decode_without_bom_handling(bytes).0.into_owned()
    }
}

/// Decodes a file's names with one code page decision for the whole file.
#[derive(Debug, Clone, Copy)]
pub struct NameDecoder {
    forced: Option<Codepage>,
    fallback: Codepage,
    needed: bool,
}

impl NameDecoder {
    /// Builds a decoder from every name of the file; `forced` overrides detection.
    pub fn for_names<'a>(
        names: impl IntoIterator<Item = &'a [u16]>,
        forced: Option<Codepage>,
    ) -> NameDecoder {
        let mut needed = forced.is_some();
        let fallback = match forced {
            Some(codepage) => codepage,
            None => {
                let mut undecodable = Vec::new();
                for name in names {
                    for run in byte_runs(name) {
                        if let Run::Bytes(bytes) = run {
                            if std::str::from_utf8(&bytes).is_err() {
                                undecodable.push(bytes);
                            }
                        }
                    }
                }
                needed = !undecodable.is_empty();
                detect_codepage(undecodable.iter().map(|b| b.as_slice()))
            }
        };
        NameDecoder {
            forced,
            fallback,
            needed,
        }
    }

    /// The code page used for bytes that are not UTF-8.
    pub fn codepage(&self) -> Codepage {
        self.fallback
    }

    /// How the file's names were read, for reports: the forced or detected code page, or
    /// "utf-8" when every name was ASCII, UTF-8 or escaped.
    pub fn describe(&self) -> &'static str {
        if self.needed {
            self.fallback.name()
        } else {
            "utf-8"
        }
    }

    /// Decodes one name; leading and trailing blanks are dropped.
    pub fn decode(&self, name: &[u16]) -> String {
        let mut out = String::new();
        for run in byte_runs(name) {
            match run {
                Run::Bytes(bytes) => match (self.forced, std::str::from_utf8(&bytes)) {
                    (None, Ok(text)) => out.push_str(text),
                    (Some(codepage), _) => out.push_str(&codepage.decode(&bytes)),
                    (None, Err(_)) => out.push_str(&self.fallback.decode(&bytes)),
                },
                Run::Unicode(units) => out.push_str(&String::from_utf16_lossy(&units)),
            }
        }
        out.trim().to_owned()
    }
}

enum Run {
    Bytes(Vec<u8>),
    Unicode(Vec<u16>),
}

fn byte_runs(name: &[u16]) -> Vec<Run> {
    let mut runs: Vec<Run> = Vec::new();
    for &unit in name {
        let is_byte = unit <= 0xFF;
        match runs.last_mut() {
            Some(Run::Bytes(b)) if is_byte => b.push(unit as u8),
            Some(Run::Unicode(u)) if !is_byte => u.push(unit),
            _ if is_byte => runs.push(Run::Bytes(vec![unit as u8])),
            _ => runs.push(Run::Unicode(vec![unit])),
        }
    }
    runs
}

/// Guesses the Windows code page of byte strings that are not UTF-8.
///
/// Cyrillic text in CP1251 is made of words whose every letter is a byte ≥ 0x80, so high bytes
/// come in runs; Western text in CP1252 has accented letters among ASCII ones. When most high
/// bytes have a high neighbour the guess is CP1251, otherwise CP1252. No high bytes at all:
/// CP1252 (which then changes nothing).
pub fn detect_codepage<'a>(samples: impl IntoIterator<Item = &'a [u8]>) -> Codepage {
    let (mut high, mut paired) = (0usize, 0usize);
    for bytes in samples {
        for (i, &b) in bytes.iter().enumerate() {
            if b < 0x80 {
                continue;
            }
            high += 1;
            let before = i > 0 && bytes[i - 1] >= 0x80;
            let after = bytes.get(i + 1).is_some_and(|&n| n >= 0x80);
            if before || after {
                paired += 1;
            }
        }
    }
    if high > 0 && paired * 2 >= high {
        Codepage::CP1251
    } else {
        Codepage::CP1252
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn units(bytes: &[u8]) -> Vec<u16> {
        bytes.iter().map(|&b| b as u16).collect()
    }

    #[test]
    fn raw_utf8_is_utf8() {
        let name = units("Корпус клапана".as_bytes());
        let d = NameDecoder::for_names([name.as_slice()], None);
        assert_eq!(d.decode(&name), "Корпус клапана");
    }

    #[test]
    fn raw_cp1251_is_detected() {
        let (bytes, _, _) = encoding_rs::WINDOWS_1251.encode("Кронштейн левый");
        let name = units(&bytes);
        let d = NameDecoder::for_names([name.as_slice()], None);
        assert_eq!(d.codepage(), Codepage::CP1251);
        assert_eq!(d.decode(&name), "Кронштейн левый");
    }

    #[test]
    fn raw_cp1252_is_detected() {
        let (bytes, _, _) = encoding_rs::WINDOWS_1252.encode("Bügel für Motor");
        let name = units(&bytes);
        let d = NameDecoder::for_names([name.as_slice()], None);
        assert_eq!(d.codepage(), Codepage::CP1252);
        assert_eq!(d.decode(&name), "Bügel für Motor");
    }

    #[test]
    fn escapes_decoded_by_the_kernel_pass_through() {
        // "\X2\041A043E0440043F0443044100\X0\ 1" arrives as real code points.
        let mut name: Vec<u16> = "Корпус".encode_utf16().collect();
        name.extend(" 1".encode_utf16());
        let d = NameDecoder::for_names([name.as_slice()], None);
        assert_eq!(d.decode(&name), "Корпус 1");
    }

    #[test]
    fn forced_codepage_wins() {
        let (bytes, _, _) = encoding_rs::WINDOWS_1251.encode("Вал");
        let name = units(&bytes);
        let d = NameDecoder::for_names([name.as_slice()], Codepage::from_label("cp1252"));
        assert_eq!(d.decode(&name), "Âàë");
        let d = NameDecoder::for_names([name.as_slice()], Codepage::from_label("windows-1251"));
        assert_eq!(d.decode(&name), "Вал");
    }

    #[test]
    fn ascii_and_blanks() {
        let name = units(b"  Screw M8  ");
        let d = NameDecoder::for_names([name.as_slice()], None);
        assert_eq!(d.decode(&name), "Screw M8");
        assert!(Codepage::from_label("no-such-codepage").is_none());
    }
}

#[cfg(test)]
mod properties {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// Names as the STEP reader hands them over (any UTF-16 units: bytes, escapes decoded
        /// by the kernel, lone surrogates) decode to some text, with any forced code page.
        #[test]
        fn any_name_decodes(names in proptest::collection::vec(proptest::collection::vec(any::<u16>(), 0..40), 1..6), forced in proptest::option::of(prop_oneof![Just("cp1251"), Just("cp1252"), Just("shift_jis"), Just("utf-8")])) {
            let forced = forced.and_then(Codepage::from_label);
            let decoder = NameDecoder::for_names(names.iter().map(|n| n.as_slice()), forced);
            for name in &names {
                let text = decoder.decode(name);
                prop_assert_eq!(text.trim(), text.as_str());
            }
            let _ = decoder.describe();
        }

        /// UTF-8 text (as bytes, one per unit) comes back as itself whatever else the file holds.
        #[test]
        fn utf8_names_come_back_unchanged(text in "\\PC{0,30}", other in proptest::collection::vec(any::<u8>(), 0..20)) {
            let as_units = |b: &[u8]| b.iter().map(|&b| u16::from(b)).collect::<Vec<u16>>();
            let (name, noise) = (as_units(text.as_bytes()), as_units(&other));
            let decoder = NameDecoder::for_names([name.as_slice(), noise.as_slice()], None);
            prop_assert_eq!(decoder.decode(&name), text.trim());
        }

        /// The detector takes any bytes.
        #[test]
        fn any_bytes_get_a_codepage(samples in proptest::collection::vec(proptest::collection::vec(any::<u8>(), 0..64), 0..8)) {
            let _ = detect_codepage(samples.iter().map(|s| s.as_slice())).name();
        }
    }
}
