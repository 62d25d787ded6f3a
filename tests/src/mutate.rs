//! Hostile variants of real STEP files, seeded and reproducible: the mutation campaign's
//! inputs (`tests/tests/hostile.rs`, and thousands of them with `scripts/fuzz.sh`).

use fastrand::Rng;

/// One hostile input: what was done, to which file, and the bytes.
pub struct Case {
    pub label: String,
    pub name: String,
    pub data: Vec<u8>,
}

/// The byte ranges of the entity records (`#N=...;` lines) of a Part 21 text.
fn records(data: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut start = 0;
    for (i, &b) in data.iter().enumerate() {
        if b == b'\n' {
            if data[start..i].trim_ascii_start().starts_with(b"#") {
                out.push((start, i + 1));
            }
            start = i + 1;
        }
    }
    out
}

/// Byte offsets of `#123`-style references inside records (not the ids that start them).
fn references(data: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    for (start, end) in records(data) {
        let line = &data[start..end];
        let Some(eq) = line.iter().position(|&b| b == b'=') else {
            continue;
        };
        let mut i = eq;
        while i < line.len() {
            if line[i] == b'#' {
                let digits = line[i + 1..]
                    .iter()
                    .take_while(|b| b.is_ascii_digit())
                    .count();
                if digits > 0 {
                    out.push((start + i, start + i + 1 + digits));
                }
                i += 1 + digits;
            } else {
                i += 1;
            }
        }
    }
    out
}

/// Offsets of real numbers (`1.5`, `-2.E-3`) inside records.
fn numbers(data: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    for (start, end) in records(data) {
        let line = &data[start..end];
        let mut i = 0;
        while i < line.len() {
            let begins = (line[i].is_ascii_digit() || line[i] == b'-')
                && i > 0
                && matches!(line[i - 1], b'(' | b',');
            if begins {
                let len = line[i..]
                    .iter()
                    .take_while(|b| b.is_ascii_digit() || matches!(b, b'.' | b'-' | b'E' | b'+'))
                    .count();
                if line[i..i + len].contains(&b'.') {
                    out.push((start + i, start + i + len));
                }
                i += len.max(1);
            } else {
                i += 1;
            }
        }
    }
    out
}

fn splice(data: &[u8], (a, b): (usize, usize), with: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(data.len() + with.len());
    out.extend_from_slice(&data[..a]);
    out.extend_from_slice(with);
    out.extend_from_slice(&data[b..]);
    out
}

fn pick<T: Copy>(rng: &mut Rng, items: &[T]) -> Option<T> {
    (!items.is_empty()).then(|| items[rng.usize(..items.len())])
}

/// `per_kind` variants of each kind of damage of `data` (named `name`), drawn from `rng`.
pub fn mutations(rng: &mut Rng, name: &str, data: &[u8], per_kind: usize) -> Vec<Case> {
    let mut out = Vec::new();
    let mut add = |label: String, bytes: Option<Vec<u8>>| {
        if let Some(data) = bytes {
            out.push(Case {
                label,
                name: name.to_owned(),
                data,
            });
        }
    };
    let recs = records(data);
    let refs = references(data);
    let nums = numbers(data);
    for _ in 0..per_kind {
        let at = rng.usize(1..data.len().max(2));
        add(
            format!("truncated at {at}"),
            Some(data[..at.min(data.len())].to_vec()),
        );
        let mut flipped = data.to_vec();
        let flips = rng.usize(1..20);
        for _ in 0..flips {
            let i = rng.usize(..flipped.len());
            flipped[i] ^= 1 << rng.u8(..8);
        }
        add(format!("{flips} bits flipped"), Some(flipped));
        add(
            "an entity line duplicated".into(),
            pick(rng, &recs).map(|(a, b)| splice(data, (b, b), &data[a..b])),
        );
        add(
            "an entity line deleted".into(),
            pick(rng, &recs).map(|r| splice(data, r, b"")),
        );
        add(
            "a reference to a missing entity".into(),
            pick(rng, &refs).map(|r| splice(data, r, b"#999999999")),
        );
        add(
            "a reference to the entity itself".into(),
            pick(rng, &recs).and_then(|(a, b)| {
                let line = &data[a..b];
                let id_end = line.iter().position(|&c| c == b'=')?;
                let id = line[..id_end].trim_ascii().to_vec();
                let r = refs
                    .iter()
                    .copied()
                    .find(|&(s, _)| s > a + id_end && s < b)?;
                Some(splice(data, r, &id))
            }),
        );
        let absurd: &[u8] = match rng.u8(..4) {
            0 => b"1.E308",
            1 => b"NaN",
            2 => b"-1.E-320",
            _ => b"-99999999999999999999.",
        };
        add(
            format!("a number made {}", String::from_utf8_lossy(absurd)),
            pick(rng, &nums).map(|r| splice(data, r, absurd)),
        );
    }
    // A name of 1 MB, parentheses nested 10,000 deep, inside the first product record.
    let first_string = data
        .windows(2)
        .position(|w| w == b"('")
        .map(|p| (p + 1, p + 1));
    add(
        "a 1 MB name".into(),
        first_string.map(|r| {
            let mut name = b"'".to_vec();
            name.extend(std::iter::repeat_n(b'A', 1 << 20));
            name.extend(b"',");
            splice(data, r, &name)
        }),
    );
    add(
        "parentheses nested 10,000 deep".into(),
        pick(rng, &recs).map(|(_, b)| {
            let mut deep = b"#999998=PRODUCT(".to_vec();
            deep.extend(std::iter::repeat_n(b'(', 10_000));
            deep.extend(std::iter::repeat_n(b')', 10_000));
            deep.extend(b");\n");
            splice(data, (b, b), &deep)
        }),
    );
    out
}

/// Inputs that are hostile whatever the file: empty, binary behind a STEP header, a gzip
/// bomb (`expanded` bytes of zeros behind a STEP header, compressed).
pub fn specials(expanded: usize) -> Vec<Case> {
    use std::io::Write;
    let mut binary = b"ISO-10303-21;\nHEADER;\n".to_vec();
    let mut rng = Rng::with_seed(7);
    binary.extend((0..64 * 1024).map(|_| rng.u8(..)));
    let mut bomb = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::best());
    let _ = bomb.write_all(b"ISO-10303-21;\nHEADER;\n");
    let zeros = vec![0u8; 1 << 20];
    for _ in 0..expanded / zeros.len() {
        let _ = bomb.write_all(&zeros);
    }
    let bomb = bomb.finish().unwrap_or_default();
    vec![
        Case {
            label: "an empty file".into(),
            name: "empty.step".into(),
            data: Vec::new(),
        },
        Case {
            label: "binary behind a STEP header".into(),
            name: "binary.step".into(),
            data: binary,
        },
        Case {
            label: format!("a gzip bomb ({} MB of zeros)", expanded >> 20),
            name: "bomb.step.gz".into(),
            data: bomb,
        },
    ]
}

/// The generated single-part file the structure cases build on, and what they need of it: its
/// product definition, shape representation, an axis placement and its geometric context.
const LEAF: (&str, u32, u32, u32, u32) = ("plate_with_holes.step", 5, 10, 11, 849);

/// Appends to `leaf` (a Part 21 text, `LEAF`) assemblies from `links`: each `(parent, child)`
/// is an occurrence of assembly `child` (0 = the leaf part, n = the n-th new assembly) in
/// assembly `parent`, placed with the identity. New entities are numbered from 1,000,000.
fn with_assemblies(leaf: &str, assemblies: u32, links: &[(u32, u32)]) -> Vec<u8> {
    let (_, leaf_pd, leaf_sr, axis, context) = LEAF;
    let data_end = leaf.rfind("ENDSEC;").expect("a DATA section");
    let mut out = leaf[..data_end].to_owned();
    let mut next = 1_000_000u32;
    let mut id = || {
        next += 1;
        next
    };
    // (product definition, shape representation) of each assembly; index 0 is the leaf.
    let mut defs = vec![(leaf_pd, leaf_sr)];
    for n in 1..=assemblies {
        let (product, formation, pd, pds, sr, sdr) = (id(), id(), id(), id(), id(), id());
        out += &format!(
            "#{product} = PRODUCT('level {n}','level {n}','',(#{pc}));\n\
             #{pc} = PRODUCT_CONTEXT('',#2,'mechanical');\n\
             #{formation} = PRODUCT_DEFINITION_FORMATION('','',#{product});\n\
             #{pd} = PRODUCT_DEFINITION('design','',#{formation},#{pdc});\n\
             #{pdc} = PRODUCT_DEFINITION_CONTEXT('part definition',#2,'design');\n\
             #{pds} = PRODUCT_DEFINITION_SHAPE('','',#{pd});\n\
             #{sr} = SHAPE_REPRESENTATION('',(#{axis}),#{context});\n\
             #{sdr} = SHAPE_DEFINITION_REPRESENTATION(#{pds},#{sr});\n",
            pc = id(),
            pdc = id(),
        );
        defs.push((pd, sr));
    }
    for (i, &(parent, child)) in links.iter().enumerate() {
        let ((parent_pd, parent_sr), (child_pd, child_sr)) =
            (defs[parent as usize], defs[child as usize]);
        let (nauo, placement, relation, transform, cdsr) = (id(), id(), id(), id(), id());
        out += &format!(
            "#{nauo} = NEXT_ASSEMBLY_USAGE_OCCURRENCE('{i}','occurrence {i}','',#{parent_pd},#{child_pd},$);\n\
             #{placement} = PRODUCT_DEFINITION_SHAPE('Placement','',#{nauo});\n\
             #{transform} = ITEM_DEFINED_TRANSFORMATION('','',#{axis},#{axis});\n\
             #{relation} = ( REPRESENTATION_RELATIONSHIP('','',#{child_sr},#{parent_sr}) \
             REPRESENTATION_RELATIONSHIP_WITH_TRANSFORMATION(#{transform}) SHAPE_REPRESENTATION_RELATIONSHIP() );\n\
             #{cdsr} = CONTEXT_DEPENDENT_SHAPE_REPRESENTATION(#{relation},#{placement});\n"
        );
    }
    out += &leaf[data_end..];
    out.into_bytes()
}

/// Assembly structures no CAD system should write: `levels` assemblies each holding the next
/// (the deepest holds the part), and two assemblies holding each other (a cycle), alone and
/// under a root. `leaf` is the text of [`LEAF`]'s file.
pub fn structures(leaf: &str, levels: u32) -> Vec<Case> {
    let nested: Vec<(u32, u32)> = (1..=levels).map(|n| (n, n - 1)).collect();
    vec![
        Case {
            label: format!("an assembly {levels} levels deep"),
            name: "nested.step".into(),
            data: with_assemblies(leaf, levels, &nested),
        },
        Case {
            label: "two assemblies holding each other".into(),
            name: "cycle.step".into(),
            data: with_assemblies(leaf, 2, &[(1, 0), (1, 2), (2, 1)]),
        },
        Case {
            label: "a cycle under a root assembly".into(),
            name: "rooted-cycle.step".into(),
            data: with_assemblies(leaf, 3, &[(3, 1), (1, 0), (1, 2), (2, 1)]),
        },
    ]
}

/// The file [`structures`] builds on.
pub fn structures_leaf() -> &'static str {
    LEAF.0
}
