//! The parameters of one record, parsed: what the assembly reader needs of the few records it
//! reads whole (products, usage occurrences, placements, units), not a general STEP model.

use super::index::{identifier, past_string, skip_blanks_and_comments};

/// One parameter of a record.
#[derive(Debug, Clone, PartialEq)]
pub enum Value<'a> {
    /// `$`: no value.
    Null,
    /// `*`: derived.
    Derived,
    /// An integer or a real.
    Number(f64),
    /// A string's raw text between its quotes (escapes not yet decoded: [`decode_string`]).
    Str(&'a [u8]),
    /// `.NAME.`
    Enum(&'a [u8]),
    /// `#id`
    Ref(u64),
    /// `( … )`
    List(Vec<Value<'a>>),
    /// `TYPE( … )` as a parameter (a select's typed value, e.g. `LENGTH_MEASURE(25.4)`).
    Typed(&'a [u8], Vec<Value<'a>>),
    /// A binary literal, or anything else this reader does not use.
    Other,
}

impl<'a> Value<'a> {
    /// The referenced id, if this is a reference.
    pub fn as_ref(&self) -> Option<u64> {
        match self {
            Value::Ref(id) => Some(*id),
            _ => None,
        }
    }

    /// The number, if this is one (or a typed number, as `LENGTH_MEASURE(25.4)`).
    pub fn as_number(&self) -> Option<f64> {
        match self {
            Value::Number(v) => Some(*v),
            Value::Typed(_, args) => args.first().and_then(Value::as_number),
            _ => None,
        }
    }

    /// The elements, if this is a list.
    pub fn as_list(&self) -> Option<&[Value<'a>]> {
        match self {
            Value::List(items) => Some(items),
            _ => None,
        }
    }

    /// The string's raw text, if this is a string.
    pub fn as_str(&self) -> Option<&'a [u8]> {
        match self {
            Value::Str(s) => Some(s),
            _ => None,
        }
    }
}

/// The parts of a record's value: one `(TYPE, parameters)` for a simple record, one per type
/// for a complex one. `body` is where the value starts (see [`super::index::Record::body`]).
/// `None` if the text does not parse.
pub fn parts(data: &[u8], body: usize) -> Option<Vec<(&[u8], Vec<Value<'_>>)>> {
    let mut out = Vec::new();
    if data.get(body) == Some(&b'(') {
        let mut at = body + 1;
        loop {
            at = skip_blanks_and_comments(data, at);
            if data.get(at)? == &b')' {
                return Some(out);
            }
            let (name, args, end) = typed(data, at)?;
            out.push((name, args));
            at = end;
        }
    }
    let (name, args, _) = typed(data, body)?;
    out.push((name, args));
    Some(out)
}

/// The parameters of the part named `name` of a record (the record itself when simple).
pub fn part<'a>(data: &'a [u8], body: usize, name: &[u8]) -> Option<Vec<Value<'a>>> {
    parts(data, body)?
        .into_iter()
        .find(|(n, _)| *n == name)
        .map(|(_, args)| args)
}

/// `TYPE( … )` at `at`: its name, parameters and the offset past its `)`.
fn typed(data: &[u8], at: usize) -> Option<(&[u8], Vec<Value<'_>>, usize)> {
    typed_at(data, at, 0)
}

fn typed_at(data: &[u8], at: usize, depth: usize) -> Option<(&[u8], Vec<Value<'_>>, usize)> {
    let name = identifier(data, at);
    if name.is_empty() {
        return None;
    }
    let open = skip_blanks_and_comments(data, at + name.len());
    if data.get(open)? != &b'(' {
        return None;
    }
    let (args, end) = list_at(data, open, depth)?;
    Some((name, args, end))
}

/// Deepest nesting of lists and typed values read: the records this reader reads nest 3 deep;
/// a hostile one nested thousands deep must not take the stack.
const MAX_DEPTH: usize = 32;

/// The list opening at `at` (a `(`), `depth` lists deep: its elements and the offset past
/// its `)`.
fn list_at(data: &[u8], at: usize, depth: usize) -> Option<(Vec<Value<'_>>, usize)> {
    if depth > MAX_DEPTH {
        return None;
    }
    let mut items = Vec::new();
    let mut at = skip_blanks_and_comments(data, at + 1);
    if data.get(at)? == &b')' {
        return Some((items, at + 1));
    }
    loop {
        let (value, end) = value(data, at, depth)?;
        items.push(value);
        at = skip_blanks_and_comments(data, end);
        match data.get(at)? {
            b',' => at = skip_blanks_and_comments(data, at + 1),
            b')' => return Some((items, at + 1)),
            _ => return None,
        }
    }
}

/// The value at `at` (inside lists `depth` deep) and the offset past it.
fn value(data: &[u8], at: usize, depth: usize) -> Option<(Value<'_>, usize)> {
    let c = *data.get(at)?;
    match c {
        b'$' => Some((Value::Null, at + 1)),
        b'*' => Some((Value::Derived, at + 1)),
        b'\'' => {
            let end = past_string(data, at)?;
            Some((Value::Str(&data[at + 1..end - 1]), end))
        }
        b'"' => {
            let end = at + 1 + memchr::memchr(b'"', &data[at + 1..])?;
            Some((Value::Other, end + 1))
        }
        b'.' => {
            let end = at + 1 + memchr::memchr(b'.', &data[at + 1..])?;
            Some((Value::Enum(&data[at + 1..end]), end + 1))
        }
        b'#' => {
            let digits = data[at + 1..]
                .iter()
                .take_while(|b| b.is_ascii_digit())
                .count();
            let id = std::str::from_utf8(&data[at + 1..at + 1 + digits])
                .ok()?
                .parse()
                .ok()?;
            Some((Value::Ref(id), at + 1 + digits))
        }
        b'(' => {
            let (items, end) = list_at(data, at, depth + 1)?;
            Some((Value::List(items), end))
        }
        c if c == b'-' || c == b'+' || c.is_ascii_digit() => {
            let len = data[at..]
                .iter()
                .take_while(|b| b.is_ascii_digit() || b"+-.eE".contains(b))
                .count();
            let text = std::str::from_utf8(&data[at..at + len]).ok()?;
            // Part 21 allows "1." and "1.E3"; Rust's parser takes both.
            Some((Value::Number(text.parse().ok()?), at + len))
        }
        c if c.is_ascii_alphabetic() => {
            let (name, args, end) = typed_at(data, at, depth + 1)?;
            Some((Value::Typed(name, args), end))
        }
        _ => None,
    }
}

/// A string's text (between its quotes) as OCCT's STEP reader decodes it (what
/// [`crate::kernel::ImportedNode::name`] holds): every raw byte one code unit, `''` one quote,
/// `\\` one backslash, `\X\hh` the byte hh, `\S\c` c + 128, `\X2\…\X0\` UTF-16 units and
/// `\X4\…\X0\` UTF-32 characters, `\N\` and `\T\` a newline and a tab, `\P…\` nothing; line
/// breaks inside the string dropped.
pub fn decode_string(raw: &[u8]) -> Vec<u16> {
    let mut out = Vec::with_capacity(raw.len());
    let hex = |b: u8| (b as char).to_digit(16);
    let mut i = 0;
    while i < raw.len() {
        let c = raw[i];
        let at = |k: usize| raw.get(i + k).copied();
        if c == b'\'' && at(1) == Some(b'\'') || c == b'\\' && at(1) == Some(b'\\') {
            out.push(c as u16);
            i += 2;
            continue;
        }
        if c == b'\r' || c == b'\n' {
            i += 1;
            continue;
        }
        if c == b'\\' {
            match (at(1), at(2), at(3)) {
                (Some(b'X'), Some(b'\\'), _) => {
                    if let (Some(h), Some(l)) = (at(3).and_then(hex), at(4).and_then(hex)) {
                        out.push((h * 16 + l) as u16);
                        i += 5;
                        continue;
                    }
                }
                (Some(b'S'), Some(b'\\'), Some(ch)) => {
                    out.push((ch | 0x80) as u16);
                    i += 4;
                    continue;
                }
                (Some(b'P'), Some(_), Some(b'\\')) => {
                    i += 4;
                    continue;
                }
                (Some(b'N'), Some(b'\\'), _) => {
                    out.push(b'\n' as u16);
                    i += 3;
                    continue;
                }
                (Some(b'T'), Some(b'\\'), _) => {
                    out.push(b'\t' as u16);
                    i += 3;
                    continue;
                }
                (Some(b'X'), Some(width @ (b'2' | b'4')), Some(b'\\')) => {
                    let start = i + 4;
                    let end = memchr::memmem::find(&raw[start..], b"\\X0\\")
                        .map_or(raw.len(), |p| start + p);
                    let digits = &raw[start..end];
                    let step = if width == b'2' { 4 } else { 8 };
                    if !digits.len().is_multiple_of(step) {
                        out.push(b'?' as u16);
                    } else {
                        for chunk in digits.chunks(step) {
                            let v = chunk
                                .iter()
                                .try_fold(0u32, |v, &d| Some(v * 16 + hex(d)?))
                                .unwrap_or(b'?' as u32);
                            if step == 4 {
                                out.push(v as u16);
                            } else {
                                let ch = char::from_u32(v).unwrap_or('?');
                                let mut units = [0u16; 2];
                                out.extend_from_slice(ch.encode_utf16(&mut units));
                            }
                        }
                    }
                    i = (end + 4).min(raw.len());
                    continue;
                }
                _ => {}
            }
        }
        out.push(c as u16);
        i += 1;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_complex_record_gives_each_of_its_parts() {
        let text = b"( LENGTH_UNIT() NAMED_UNIT(*) SI_UNIT(.MILLI.,.METRE.) )";
        let parts = parts(text, 0).unwrap();
        let names: Vec<&[u8]> = parts.iter().map(|(n, _)| *n).collect();
        assert_eq!(names, [&b"LENGTH_UNIT"[..], b"NAMED_UNIT", b"SI_UNIT"]);
        assert_eq!(parts[1].1, [Value::Derived]);
        assert_eq!(parts[2].1, [Value::Enum(b"MILLI"), Value::Enum(b"METRE")]);
    }

    #[test]
    fn a_simple_record_gives_its_strings_numbers_lists_and_typed_values() {
        let text = b"LENGTH_MEASURE_WITH_UNIT(LENGTH_MEASURE(25.4),#7), 'it''s', (1.,-2.5E1,3), $";
        let (name, args, _) = typed(text, 0).unwrap();
        assert_eq!(name, b"LENGTH_MEASURE_WITH_UNIT");
        assert_eq!(args[0].as_number(), Some(25.4));
        assert_eq!(args[1], Value::Ref(7));
        let text = b"CARTESIAN_POINT('it''s',(1.,-2.5E1,3),$)";
        let args = part(text, 0, b"CARTESIAN_POINT").unwrap();
        assert_eq!(args[0], Value::Str(b"it''s"));
        let xyz: Vec<f64> = args[1]
            .as_list()
            .unwrap()
            .iter()
            .filter_map(Value::as_number)
            .collect();
        assert_eq!(xyz, [1.0, -25.0, 3.0]);
        assert_eq!(args[2], Value::Null);
    }

    #[test]
    fn a_record_nested_past_reason_does_not_parse() {
        let deep = format!("A({}1{})", "(".repeat(100_000), ")".repeat(100_000));
        assert!(parts(deep.as_bytes(), 0).is_none());
        let fine = format!("A({}1{})", "(".repeat(8), ")".repeat(8));
        assert!(parts(fine.as_bytes(), 0).is_some());
    }

    #[test]
    fn strings_decode_as_occt_reads_them() {
        let units = |s: &str| s.encode_utf16().collect::<Vec<u16>>();
        assert_eq!(decode_string(b"it''s a \\\\ b"), units("it's a \\ b"));
        assert_eq!(
            decode_string(b"\\X2\\041F0440\\X0\\x"),
            units("Пр")
                .into_iter()
                .chain(units("x"))
                .collect::<Vec<_>>()
        );
        assert_eq!(decode_string(b"\\X\\E9t\\S\\e"), units("ét\u{e5}"));
        assert_eq!(decode_string(b"\\X4\\0001F600\\X0\\"), units("\u{1F600}"));
        // Raw bytes stay one unit each, for the name decoder to read as UTF-8 or a code page.
        assert_eq!(decode_string("é".as_bytes()), [0xC3, 0xA9]);
        assert_eq!(decode_string(b"a\r\nb"), units("ab"));
    }
}
