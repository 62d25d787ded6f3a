//! A Part 21 file's parts, found from its index: the product definitions that have a shape and
//! no components, and for each the records a STEP translator needs to read that part alone —
//! so each part can be translated by itself, in parallel with the others.
//!
//! A part's records are the closure under references of its shape definition (the
//! SHAPE_DEFINITION_REPRESENTATION, which reaches the product, its definition and the
//! representation's context), of the representations that plain
//! SHAPE_REPRESENTATION_RELATIONSHIPs join to that one (the B-rep beside the placement), of the
//! styled items that point into them, and of the presentation records that list those styled
//! items or layers, rewritten to list only this part's. Records that place one product in
//! another (the relationships with a transformation, the usage occurrences) are the assembly's
//! and are never part of a part.

use super::index::{first_type_name, past_string, type_names, Index, Marks};
use rustc_hash::{FxHashMap as HashMap, FxHashSet as HashSet};

/// Why a file's parts cannot be read one by one: it then goes through the single reader.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Unsplittable {
    /// No product definition with a shape.
    #[error("the file has no product with a shape")]
    NoProducts,
    /// It refers to other files.
    #[error("it refers to other files (DOCUMENT_FILE #{0})")]
    ExternalReferences(u64),
    /// Faces given as triangles (AP242 tessellated geometry): not split yet.
    #[error("it holds tessellated geometry ({0} #{1})")]
    Tessellated(String, u64),
    /// An assembly that has a shape of its own beside its components.
    #[error("product definition #{0} has components and a shape of its own")]
    AssemblyWithShape(u64),
    /// One representation in the shape of two parts.
    #[error("representation #{rep} is in the shape of product definitions #{first} and #{second}")]
    SharedRepresentation {
        /// The representation.
        rep: u64,
        /// The parts'.
        first: u64,
        /// See `first`.
        second: u64,
    },
}

/// One part: its product definition and the records that read it alone.
#[derive(Debug, Clone, PartialEq)]
pub struct Part {
    /// Its PRODUCT_DEFINITION.
    pub definition: u64,
    /// Its records, in file order.
    pub records: Vec<u64>,
    /// Presentation records listing some of its items (styled items, layer members), to be
    /// written with only those: (record, the listed ids to keep).
    pub lists: Vec<(u64, Vec<u64>)>,
}

/// Record types by the name of their (first) type.
const PRODUCT_DEFINITION: &[u8] = b"PRODUCT_DEFINITION";
const PRODUCT_DEFINITION_SHAPE: &[u8] = b"PRODUCT_DEFINITION_SHAPE";
const SHAPE_DEFINITION_REPRESENTATION: &[u8] = b"SHAPE_DEFINITION_REPRESENTATION";
const SHAPE_REPRESENTATION_RELATIONSHIP: &[u8] = b"SHAPE_REPRESENTATION_RELATIONSHIP";
const NAUO: &[u8] = b"NEXT_ASSEMBLY_USAGE_OCCURRENCE";
const STYLED_ITEMS: [&[u8]; 2] = [b"STYLED_ITEM", b"OVER_RIDING_STYLED_ITEM"];
/// Records that list styled items or layer members.
const LISTS: [&[u8]; 3] = [
    b"MECHANICAL_DESIGN_GEOMETRIC_PRESENTATION_REPRESENTATION",
    b"DRAUGHTING_MODEL",
    b"PRESENTATION_LAYER_ASSIGNMENT",
];
const TESSELLATED: [&[u8]; 3] = [
    b"TESSELLATED_SHAPE_REPRESENTATION",
    b"TRIANGULATED_FACE",
    b"COMPLEX_TRIANGULATED_FACE",
];
/// What an assembly's own shape representation holds when it has no shape: its placements.
const PLACEMENT: &[u8] = b"AXIS2_PLACEMENT_3D";

/// The parts of the file `data` indexed as `index`, in file order of their definitions.
pub fn parts(data: &[u8], index: &Index) -> Result<Vec<Part>, Unsplittable> {
    let mut definitions = Vec::new();
    let mut shape_of: HashMap<u64, u64> = HashMap::default(); // PDS -> what it defines
    let mut sdrs: Vec<(u64, u64, u64)> = Vec::new(); // (SDR, PDS, representation)
    let mut joined: HashMap<u64, Vec<(u64, u64)>> = HashMap::default(); // rep -> (SRR, other rep)
    let mut components: HashSet<u64> = HashSet::default(); // assemblies (relating PDs)
    let mut styled = Vec::new();
    let mut lists = Vec::new();
    // Records about a definition: shape aspects (of its shape), property definitions (of it,
    // its shape or an aspect), and the representations of those (their SDRs and PDRs).
    let mut about: HashMap<u64, Vec<u64>> = HashMap::default();
    for record in &index.records {
        let refs = index.refs_of(record);
        let first = first_type_name(data, record.body);
        if first.is_empty() || is_complex(data, record) && type_names(data, record.body).len() > 1 {
            // Complex records: the relationships with a transformation are the assembly's.
            continue;
        }
        match first {
            PRODUCT_DEFINITION => definitions.push(record.id),
            PRODUCT_DEFINITION_SHAPE => {
                if let Some(&defined) = refs.last() {
                    shape_of.insert(record.id, defined);
                }
            }
            SHAPE_DEFINITION_REPRESENTATION => {
                if let [pds, rep] = refs[..] {
                    sdrs.push((record.id, pds, rep));
                    about.entry(pds).or_default().push(record.id);
                }
            }
            SHAPE_REPRESENTATION_RELATIONSHIP => {
                if let [a, b] = refs[..] {
                    joined.entry(a).or_default().push((record.id, b));
                    joined.entry(b).or_default().push((record.id, a));
                }
            }
            NAUO => {
                if let [relating, _related, ..] = refs[..] {
                    components.insert(relating);
                }
            }
            b"DOCUMENT_FILE" => return Err(Unsplittable::ExternalReferences(record.id)),
            name if TESSELLATED.contains(&name) => {
                let name = String::from_utf8_lossy(name).into_owned();
                return Err(Unsplittable::Tessellated(name, record.id));
            }
            b"SHAPE_ASPECT" | b"PROPERTY_DEFINITION" | b"PROPERTY_DEFINITION_REPRESENTATION" => {
                // What it is about: a shape aspect's shape is its first reference, a property
                // definition's definition its last, a representation's definition its first.
                let of = if first == b"PROPERTY_DEFINITION" {
                    refs.last()
                } else {
                    refs.first()
                };
                if let Some(&of) = of {
                    about.entry(of).or_default().push(record.id);
                }
            }
            b"MAKE_FROM_USAGE_OPTION" => {
                // The material a part is made from (a shape-less product of its own): the
                // option and the material's definition come with the part, so that its
                // properties do too (they are about the material's definition).
                if let [relating, related, ..] = refs[..] {
                    about
                        .entry(relating)
                        .or_default()
                        .extend([record.id, related]);
                }
            }
            name if STYLED_ITEMS.contains(&name) => styled.push(record.id),
            name if LISTS.contains(&name) => lists.push(record.id),
            _ => {}
        }
    }
    // Each definition's shape definitions and representations.
    let mut shapes: HashMap<u64, Vec<(u64, u64)>> = HashMap::default();
    for &(sdr, pds, rep) in &sdrs {
        if let Some(&definition) = shape_of.get(&pds) {
            shapes.entry(definition).or_default().push((sdr, rep));
        }
    }
    let type_of = |id: u64| index.get(id).map(|r| first_type_name(data, r.body));
    // Reverse maps, so that each part costs what it holds, not what the file holds: the
    // shape definitions of each definition, the styled items referencing each record, the
    // lists naming it.
    let mut pds_of: HashMap<u64, Vec<u64>> = HashMap::default();
    for (&pds, &definition) in &shape_of {
        pds_of.entry(definition).or_default().push(pds);
    }
    let by_reference = |records: &[u64]| {
        let mut map: HashMap<u64, Vec<u64>> = HashMap::default();
        for &id in records {
            for &r in index.get(id).map_or(&[][..], |r| index.refs_of(r)) {
                map.entry(r).or_default().push(id);
            }
        }
        map
    };
    let (styling, listing) = (by_reference(&styled), by_reference(&lists));
    let styled: HashSet<u64> = styled.into_iter().collect();
    let mut owner: HashMap<u64, u64> = HashMap::default();
    let mut parts = Vec::new();
    let mut marks = Marks::new(index);
    for &definition in &definitions {
        let Some(own) = shapes.get(&definition) else {
            continue;
        };
        if components.contains(&definition) {
            // An assembly: its representation must hold nothing but placements.
            for &(_, rep) in own {
                // Its items, then its context.
                let refs = index.get(rep).map_or(&[][..], |r| index.refs_of(r));
                let items = &refs[..refs.len().saturating_sub(1)];
                let geometric = items.iter().any(|&i| type_of(i) != Some(PLACEMENT));
                if geometric || joined.contains_key(&rep) {
                    return Err(Unsplittable::AssemblyWithShape(definition));
                }
            }
            continue;
        }
        // The representations joined to its own, transitively.
        let mut reps: Vec<u64> = own.iter().map(|&(_, rep)| rep).collect();
        let mut roots: Vec<u64> = own.iter().map(|&(sdr, _)| sdr).collect();
        let mut k = 0;
        while k < reps.len() {
            for &(srr, other) in joined.get(&reps[k]).map_or(&[][..], Vec::as_slice) {
                if !roots.contains(&srr) {
                    roots.push(srr);
                }
                if !reps.contains(&other) {
                    reps.push(other);
                }
            }
            k += 1;
        }
        for &rep in &reps {
            if let Some(first) = owner.insert(rep, definition) {
                if first != definition {
                    return Err(Unsplittable::SharedRepresentation {
                        rep,
                        first,
                        second: definition,
                    });
                }
            }
        }
        // What the file says about the part, transitively: its shape's aspects (bodies, as
        // Creo writes them, which OCCT makes parts of), properties (validation properties,
        // attributes) and their representations, the material it is made from.
        let mut subjects = vec![definition];
        subjects.extend(pds_of.get(&definition).into_iter().flatten());
        let mut k = 0;
        while k < subjects.len() {
            for &r in about.get(&subjects[k]).map_or(&[][..], Vec::as_slice) {
                if !subjects.contains(&r) {
                    subjects.push(r);
                }
            }
            k += 1;
        }
        roots.extend(&subjects);
        marks.clear();
        index.mark_closure(roots.iter().copied(), &mut marks);

        // Styled items of its geometry (their styles are their own closure).
        let mut own_styled: Vec<u64> = marks
            .positions()
            .iter()
            .filter_map(|&p| styling.get(&index.at(p).id))
            .flatten()
            .copied()
            .collect();
        own_styled.sort_unstable();
        own_styled.dedup();
        index.mark_closure(own_styled, &mut marks);
        // Lists of styled items or layer members, cut down to this part's.
        let mut kept: HashMap<u64, Vec<u64>> = HashMap::default();
        for &position in marks.positions() {
            let id = index.at(position).id;
            // A member is a styled item or a geometric item, not a list's context.
            if !styled.contains(&id) && !is_item(type_of(id)) {
                continue;
            }
            for &list in listing.get(&id).into_iter().flatten() {
                kept.entry(list).or_default().push(id);
            }
        }
        let mut part_lists: Vec<(u64, Vec<u64>)> = kept.into_iter().collect();
        part_lists.sort_unstable();
        for (list, _) in &part_lists {
            // The list's own context (a presentation representation's, its last reference)
            // comes along.
            let refs = index.get(*list).map_or(&[][..], |r| index.refs_of(r));
            if let Some(&context) = refs.last().filter(|&&c| !is_item(type_of(c))) {
                index.mark_closure([context], &mut marks);
            }
            if let Some(position) = index.position(*list) {
                marks.mark(position as u32);
            }
        }
        // In file order.
        let mut placed: Vec<u32> = marks.positions().to_vec();
        placed.sort_unstable();
        let records: Vec<u64> = placed.into_iter().map(|p| index.at(p).id).collect();
        parts.push(Part {
            definition,
            records,
            lists: part_lists,
        });
    }
    if parts.is_empty() {
        return Err(Unsplittable::NoProducts);
    }
    Ok(parts)
}

/// Whether a record is complex (`(A(...) B(...))`) with more than one type.
fn is_complex(data: &[u8], record: &super::index::Record) -> bool {
    data.get(record.body) == Some(&b'(')
}

/// Whether a record of this type is geometry a list may name (a layer's members): such
/// records are kept only when the part has them.
fn is_item(name: Option<&[u8]>) -> bool {
    name.is_some_and(|n| !n.ends_with(b"_CONTEXT"))
}

/// The Part 21 text of `part` alone: the file's header, its records (its lists rewritten to
/// name only its members), and the end.
pub fn document(data: &[u8], index: &Index, part: &Part) -> Vec<u8> {
    let mut out = data[index.preamble.clone()].to_vec();
    out.push(b'\n');
    for &id in &part.records {
        let Some(record) = index.get(id) else {
            continue;
        };
        let text = &data[record.text.clone()];
        match part.lists.iter().find(|(list, _)| *list == id) {
            Some((_, kept)) => out.extend(keep_listed(text, kept)),
            None => out.extend_from_slice(text),
        }
        out.push(b'\n');
    }
    out.extend_from_slice(b"ENDSEC;\nEND-ISO-10303-21;\n");
    out
}

/// `text` (one record) with the references inside its inner lists (depth 2 and deeper) that
/// are not in `kept` taken out, with their commas.
fn keep_listed(text: &[u8], kept: &[u64]) -> Vec<u8> {
    let mut out = Vec::with_capacity(text.len());
    let mut depth = 0usize;
    let mut at = 0;
    // Whether the list being written has an element yet.
    let mut first_in_list = Vec::new();
    while at < text.len() {
        let b = text[at];
        match b {
            b'\'' => {
                let end = past_string(text, at).unwrap_or(text.len());
                out.extend_from_slice(&text[at..end]);
                at = end;
            }
            b'(' => {
                depth += 1;
                out.push(b);
                first_in_list.push(true);
                at += 1;
            }
            b')' => {
                depth = depth.saturating_sub(1);
                out.push(b);
                first_in_list.pop();
                at += 1;
            }
            b',' if depth >= 2 => at += 1,
            c if depth >= 2 && c.is_ascii_whitespace() => at += 1,
            b'#' if depth >= 2 => {
                let len = text[at + 1..]
                    .iter()
                    .take_while(|c| c.is_ascii_digit())
                    .count();
                let id: Option<u64> = std::str::from_utf8(&text[at + 1..at + 1 + len])
                    .ok()
                    .and_then(|s| s.parse().ok());
                if id.is_some_and(|id| kept.contains(&id)) {
                    if let Some(first) = first_in_list.last_mut() {
                        if !*first {
                            out.push(b',');
                        }
                        *first = false;
                    }
                    out.extend_from_slice(&text[at..at + 1 + len]);
                }
                at += 1 + len;
            }
            _ => {
                if depth >= 2 {
                    // Anything else in an inner list is kept as it is.
                    if let Some(first) = first_in_list.last_mut() {
                        if !*first {
                            out.push(b',');
                        }
                        *first = false;
                    }
                    let end = text[at..]
                        .iter()
                        .position(|&c| c == b',' || c == b')')
                        .map_or(text.len(), |p| at + p);
                    out.extend_from_slice(&text[at..end]);
                    at = end;
                } else {
                    out.push(b);
                    at += 1;
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_list_keeps_the_members_asked_for_and_everything_else() {
        let text = b"#9=PRESENTATION_LAYER_ASSIGNMENT('a, (b)','it''s',(#1,#2 , #3,#4));";
        assert_eq!(
            keep_listed(text, &[2, 4]),
            b"#9=PRESENTATION_LAYER_ASSIGNMENT('a, (b)','it''s',(#2,#4));"
        );
        let text = b"#5=MECHANICAL_DESIGN_GEOMETRIC_PRESENTATION_REPRESENTATION('',(#7,#8),#6);";
        assert_eq!(
            keep_listed(text, &[8]),
            b"#5=MECHANICAL_DESIGN_GEOMETRIC_PRESENTATION_REPRESENTATION('',(#8),#6);"
        );
    }

    #[test]
    fn two_parts_of_one_assembly_each_get_their_own_records() {
        let file = b"ISO-10303-21;\nHEADER;\nENDSEC;\nDATA;\n\
            #1=PRODUCT_DEFINITION('a','',#20,#30);\n\
            #2=PRODUCT_DEFINITION('b','',#21,#30);\n\
            #3=PRODUCT_DEFINITION('top','',#22,#30);\n\
            #4=NEXT_ASSEMBLY_USAGE_OCCURRENCE('1','','',#3,#1,$);\n\
            #5=NEXT_ASSEMBLY_USAGE_OCCURRENCE('2','','',#3,#2,$);\n\
            #10=PRODUCT_DEFINITION_SHAPE('','',#1);\n\
            #11=PRODUCT_DEFINITION_SHAPE('','',#2);\n\
            #12=PRODUCT_DEFINITION_SHAPE('','',#3);\n\
            #13=SHAPE_DEFINITION_REPRESENTATION(#10,#40);\n\
            #14=SHAPE_DEFINITION_REPRESENTATION(#11,#41);\n\
            #15=SHAPE_DEFINITION_REPRESENTATION(#12,#42);\n\
            #20=PRODUCT_DEFINITION_FORMATION('','',#25);\n\
            #21=PRODUCT_DEFINITION_FORMATION('','',#26);\n\
            #22=PRODUCT_DEFINITION_FORMATION('','',#27);\n\
            #25=PRODUCT('a','a','',(#31));\n#26=PRODUCT('b','b','',(#31));\n\
            #27=PRODUCT('top','top','',(#31));\n\
            #30=PRODUCT_DEFINITION_CONTEXT('',#32,'design');\n\
            #31=PRODUCT_CONTEXT('',#32,'');\n#32=APPLICATION_CONTEXT('');\n\
            #40=SHAPE_REPRESENTATION('',(#50),#60);\n\
            #41=SHAPE_REPRESENTATION('',(#51),#60);\n\
            #42=SHAPE_REPRESENTATION('',(#52),#60);\n\
            #50=MANIFOLD_SOLID_BREP('',#70);\n#51=MANIFOLD_SOLID_BREP('',#71);\n\
            #52=AXIS2_PLACEMENT_3D('',#80,$,$);\n\
            #53=STYLED_ITEM('',(#90),#51);\n\
            #54=MECHANICAL_DESIGN_GEOMETRIC_PRESENTATION_REPRESENTATION('',(#53),#60);\n\
            #60=GEOMETRIC_REPRESENTATION_CONTEXT(3);\n\
            #70=CLOSED_SHELL('',());\n#71=CLOSED_SHELL('',());\n\
            #80=CARTESIAN_POINT('',(0.,0.,0.));\n#90=PRESENTATION_STYLE_ASSIGNMENT(());\n\
            ENDSEC;\nEND-ISO-10303-21;\n";
        let index = Index::scan(file).unwrap();
        let parts = parts(file, &index).unwrap();
        let records: Vec<(u64, Vec<u64>)> = parts
            .iter()
            .map(|p| (p.definition, p.records.clone()))
            .collect();
        assert_eq!(
            records,
            [
                (1, vec![1, 10, 13, 20, 25, 30, 31, 32, 40, 50, 60, 70]),
                (
                    2,
                    vec![
                        2,
                        11,
                        14,
                        21,
                        26,
                        30,
                        31,
                        32,
                        40 + 1,
                        51,
                        53,
                        54,
                        60,
                        71,
                        90
                    ]
                ),
            ]
        );
        assert_eq!(parts[1].lists, [(54, vec![53])]);
        let document = String::from_utf8(document(file, &index, &parts[1])).unwrap();
        assert!(document.starts_with("ISO-10303-21;\nHEADER;\nENDSEC;\nDATA;\n#2="));
        assert!(document.ends_with("ENDSEC;\nEND-ISO-10303-21;\n"));
        assert!(!document.contains("NEXT_ASSEMBLY_USAGE_OCCURRENCE"));
    }
}
