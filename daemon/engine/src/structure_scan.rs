//! A look at a STEP file's structure before OCCT translates it.
//!
//! OCCT's translator follows references by recursion, with no guard against a cycle: an
//! assembly that contains itself, or an entity that refers to itself (no CAD system writes
//! either; a damaged or hostile file can), recurses until the stack is gone, and the worker
//! dies with nothing to say — after touching all of the read's 1 GiB stack, a second or more,
//! so that whether it dies first or its time runs out first depends on the machine's load.
//! Scanning the Part 21 text finds both: the assembly links by a pass of `memchr` over the
//! bytes (milliseconds for a plant of 40 MB), self-references by the record scanner, in the
//! memory of one record per core (0.09 s on a plant of 62 MB on two cores, under 1 % of its
//! import). An assembly cycle is an error that names its entities; a self-reference is unset
//! before OCCT reads the file, with a warning that names it (OCCT reads many such files well
//! when it does not follow the reference, and they should go on importing).

use crate::part21::index::{
    data_section, first_type_name, in_stretches, stretches_for, walk, ScanError, Stretch,
};
use memchr::memmem;
use std::collections::HashMap;

/// The entity type whose records link an assembly (relating) to a component (related).
const NAUO: &[u8] = b"NEXT_ASSEMBLY_USAGE_OCCURRENCE";

/// An assembly that contains itself: the product definitions around the cycle, starting and
/// ending with the same one.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("its assembly structure is a cycle: product definition {} (an assembly that contains itself, which no CAD system writes)", .0.iter().map(|id| format!("#{id}")).collect::<Vec<_>>().join(" contains "))]
pub struct AssemblyCycle(pub Vec<u64>);

/// An entity among whose attributes is the entity itself.
#[derive(Debug, Clone, PartialEq)]
pub struct SelfReference {
    /// The entity.
    pub id: u64,
    /// Its (first) type name.
    pub type_name: String,
    /// Where each `#id` of it that names itself starts.
    pub at: Vec<usize>,
}

impl std::fmt::Display for SelfReference {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "entity #{} ({}) refers to itself, which no STEP schema allows: the reference is read as unset ($)",
            self.id, self.type_name
        )
    }
}

/// Every entity of `data` (Part 21 text) that refers to itself, in file order; a large file
/// in stretches at once ([`in_stretches`]). A file the record scanner cannot walk is walked as
/// far as it can (OCCT judges the rest).
pub fn self_references(data: &[u8]) -> Vec<SelfReference> {
    let Some(start) = data_section(data) else {
        return Vec::new();
    };
    let found = in_stretches(data, start, stretches_for(data), |data, from, until| {
        Ok(self_references_in(data, from, until))
    });
    found
        .map(|stretches| stretches.into_iter().flat_map(|s| s.found).collect())
        .unwrap_or_default()
}

/// The self-references of one stretch, and where its walk stopped (the end of the file when
/// the scanner could go no further).
struct Found {
    found: Vec<SelfReference>,
    stopped: usize,
}

impl Stretch for Found {
    fn stopped(&self) -> usize {
        self.stopped
    }
}

fn self_references_in(data: &[u8], from: usize, until: usize) -> Found {
    let mut found = Vec::new();
    let mut refs: Vec<(u64, usize)> = Vec::new();
    let walked = walk(data, from, until, &mut refs, |record, refs| {
        let at: Vec<usize> = refs[record.refs]
            .iter()
            .filter(|&&(id, _)| id == record.id)
            .map(|&(_, at)| at)
            .collect();
        if !at.is_empty() {
            found.push(SelfReference {
                id: record.id,
                type_name: String::from_utf8_lossy(first_type_name(data, record.body)).into_owned(),
                at,
            });
        }
        refs.clear();
        Ok::<(), ScanError>(())
    });
    Found {
        found,
        stopped: walked.unwrap_or(data.len()),
    }
}

/// `data` with each reference of `found` replaced by `$` (unset), so that OCCT reads the
/// entity as one with a missing attribute (which it reports, or reads past) instead of
/// recursing into it.
pub fn unset(data: &[u8], found: &[SelfReference]) -> Vec<u8> {
    let mut out = Vec::with_capacity(data.len());
    let mut copied = 0;
    for r in found {
        let digits = r.id.to_string().len();
        for &at in &r.at {
            out.extend_from_slice(&data[copied..at]);
            out.push(b'$');
            copied = at + 1 + digits;
        }
    }
    out.extend_from_slice(&data[copied..]);
    out
}

/// Checks `data` (Part 21 text) for an assembly that contains itself.
pub fn check(data: &[u8]) -> Result<(), AssemblyCycle> {
    let mut children: HashMap<u64, Vec<u64>> = HashMap::new();
    for at in memmem::find_iter(data, NAUO) {
        let args = &data[at + NAUO.len()..];
        if let Some((parent, child)) = links(args) {
            children.entry(parent).or_default().push(child);
        }
    }
    match find_cycle(&children) {
        Some(cycle) => Err(AssemblyCycle(cycle)),
        None => Ok(()),
    }
}

/// The relating and related product definitions of one NAUO record, from the text after its
/// type name: `('id','name','description',#relating,#related,…)`. None for anything else
/// (the name inside a string, a record cut short).
fn links(args: &[u8]) -> Option<(u64, u64)> {
    let mut rest = skip_blanks(args).strip_prefix(b"(")?;
    // id, name, description: strings or `$`.
    for _ in 0..3 {
        rest = skip_blanks(skip_value(skip_blanks(rest))?);
        rest = rest.strip_prefix(b",")?;
    }
    let (parent, rest) = reference(skip_blanks(rest))?;
    let rest = skip_blanks(rest).strip_prefix(b",")?;
    let (child, _) = reference(skip_blanks(rest))?;
    Some((parent, child))
}

fn skip_blanks(text: &[u8]) -> &[u8] {
    let start = text
        .iter()
        .position(|b| !b.is_ascii_whitespace())
        .unwrap_or(text.len());
    &text[start..]
}

/// Past one simple value: a quoted string (`''` is a quote inside it) or `$`.
fn skip_value(text: &[u8]) -> Option<&[u8]> {
    match text.first()? {
        b'$' => Some(&text[1..]),
        b'\'' => {
            let mut i = 1;
            loop {
                let quote = i + memchr::memchr(b'\'', &text[i..])?;
                if text.get(quote + 1) == Some(&b'\'') {
                    i = quote + 2;
                } else {
                    return Some(&text[quote + 1..]);
                }
            }
        }
        _ => None,
    }
}

/// `#123` and what follows it.
fn reference(text: &[u8]) -> Option<(u64, &[u8])> {
    let digits = text.strip_prefix(b"#")?;
    let len = digits.iter().take_while(|b| b.is_ascii_digit()).count();
    let id = std::str::from_utf8(&digits[..len]).ok()?.parse().ok()?;
    Some((id, &digits[len..]))
}

/// A cycle in the graph `children`, by depth-first search without recursion (the structure
/// may be 100,000 levels deep).
fn find_cycle(children: &HashMap<u64, Vec<u64>>) -> Option<Vec<u64>> {
    #[derive(Clone, Copy, PartialEq)]
    enum Mark {
        OnPath,
        Done,
    }
    let mut marks: HashMap<u64, Mark> = HashMap::new();
    let mut roots: Vec<u64> = children.keys().copied().collect();
    roots.sort_unstable();
    for root in roots {
        if marks.contains_key(&root) {
            continue;
        }
        // The path from the root: (node, index of its next child to visit).
        let mut path: Vec<(u64, usize)> = vec![(root, 0)];
        marks.insert(root, Mark::OnPath);
        while let Some(top) = path.last_mut() {
            let (node, next) = *top;
            let kids = children.get(&node).map_or(&[][..], Vec::as_slice);
            if let Some(&child) = kids.get(next) {
                top.1 += 1;
                match marks.get(&child) {
                    Some(Mark::OnPath) => {
                        let from = path.iter().position(|&(n, _)| n == child)?;
                        let mut cycle: Vec<u64> = path[from..].iter().map(|&(n, _)| n).collect();
                        cycle.push(child);
                        return Some(cycle);
                    }
                    Some(Mark::Done) => {}
                    None => {
                        marks.insert(child, Mark::OnPath);
                        path.push((child, 0));
                    }
                }
            } else {
                marks.insert(node, Mark::Done);
                path.pop();
            }
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    fn nauo(parent: u64, child: u64) -> String {
        format!("#9{parent}{child} = NEXT_ASSEMBLY_USAGE_OCCURRENCE('1','it''s, (odd)',$,#{parent},#{child},$);\n")
    }

    #[test]
    fn trees_and_shared_parts_pass() {
        let text = [nauo(1, 2), nauo(1, 3), nauo(2, 4), nauo(3, 4)].concat();
        assert_eq!(check(text.as_bytes()), Ok(()));
        assert_eq!(check(b"no assemblies at all"), Ok(()));
        // The type's name inside a string is not a record.
        assert_eq!(
            check(b"#1 = PRODUCT('NEXT_ASSEMBLY_USAGE_OCCURRENCE','',$,#2,#2,$);"),
            Ok(())
        );
    }

    #[test]
    fn a_cycle_is_named_by_its_entities() {
        let text = [nauo(5, 1), nauo(1, 2), nauo(2, 3), nauo(3, 1)].concat();
        let cycle = check(text.as_bytes()).unwrap_err();
        assert_eq!(cycle.0, vec![1, 2, 3, 1]);
        assert!(cycle
            .to_string()
            .contains("#1 contains #2 contains #3 contains #1"));
        assert_eq!(
            check(nauo(7, 7).as_bytes()).unwrap_err().0,
            vec![7, 7],
            "a part inside itself"
        );
    }

    #[test]
    fn a_chain_100000_deep_is_walked_without_recursion() {
        let text: String = (1..100_000u64).map(|n| nauo(n, n + 1)).collect();
        assert_eq!(check(text.as_bytes()), Ok(()));
    }

    fn step(records: &str) -> String {
        format!("ISO-10303-21;\nHEADER;\nENDSEC;\nDATA;\n{records}ENDSEC;\nEND-ISO-10303-21;\n")
    }

    #[test]
    fn an_entity_that_refers_to_itself_is_found_and_its_reference_unset() {
        let file = step(
            "#1 = EDGE_CURVE('',#2,#2,#3,.T.);\n#2 = VERTEX_POINT('',#4);\n\
             #3 = ORIENTED_EDGE('#3 in a string',*,*,#3,.F.);\n#33 = A((#33,#3),#33);\n",
        );
        let found = self_references(file.as_bytes());
        let ids: Vec<(u64, &str, usize)> = found
            .iter()
            .map(|r| (r.id, r.type_name.as_str(), r.at.len()))
            .collect();
        assert_eq!(ids, [(3, "ORIENTED_EDGE", 1), (33, "A", 2)]);
        assert!(found[0]
            .to_string()
            .contains("entity #3 (ORIENTED_EDGE) refers to itself"));
        let repaired = String::from_utf8(unset(file.as_bytes(), &found)).unwrap();
        assert!(repaired.contains("#3 = ORIENTED_EDGE('#3 in a string',*,*,$,.F.);"));
        assert!(repaired.contains("#33 = A(($,#3),$);"));
        assert!(repaired.contains("#1 = EDGE_CURVE('',#2,#2,#3,.T.);"));
        assert!(self_references(repaired.as_bytes()).is_empty());
        // A reference to another entity, or to itself only inside a string, is no
        // self-reference; a file the scanner cannot walk is walked as far as it goes.
        let fine =
            step("#1 = ORIENTED_EDGE('#1',*,*,#2,.F.);\n#2 = EDGE_CURVE('',#3,#3,#4,.T.);\n");
        assert!(self_references(fine.as_bytes()).is_empty());
        let cut = b"ISO-10303-21;\nDATA;\n#1 = A(#1);\n#2 = B(#2";
        assert_eq!(self_references(cut).len(), 1);
    }
}
