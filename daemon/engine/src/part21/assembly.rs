//! A Part 21 file's assembly tree, read in Rust as OCCT's STEP translator reads it: the root
//! product definitions, each occurrence (NEXT_ASSEMBLY_USAGE_OCCURRENCE) with its name and its
//! placement (the CONTEXT_DEPENDENT_SHAPE_REPRESENTATION's transformation), expanded depth
//! first. With the parts read one by one ([`super::products`]), it is the whole file's
//! [`crate::kernel::ImportedDocument`] without translating the file as one.
//!
//! What OCCT does, mirrored here (STEPControl_Reader, STEPControl_ActorRead, STEPCAFControl's
//! ReadNames): roots are the product definitions no occurrence uses, in file order; an
//! assembly's components are its occurrences in file order; an occurrence without a shape
//! relationship is left out; a placement is `Origin⁻¹ · Target` of the two axis placements,
//! inverted when the relationship names the parent first, each axis in its own
//! representation's length unit; an occurrence is named by its description, else its name,
//! else its id; a product by its name, else its id.

use super::index::{first_type_name, Index};
use super::metadata::{product_data, About, ProductData};
use super::values::{self, decode_string, Value};
use rustc_hash::FxHashMap as HashMap;

/// Why the tree cannot be read in Rust; the file then goes through the single reader.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TreeError {
    /// A record the tree needs does not parse as its type says.
    #[error("entity #{0} ({1}) does not read as expected")]
    Malformed(u64, String),
    /// A placement given by a transformation operator rather than two axis placements.
    #[error("occurrence #{0} is placed by a transformation operator, not read yet")]
    OperatorPlacement(u64),
    /// An assembly that contains itself.
    #[error("product definition #{0} contains itself")]
    Cycle(u64),
    /// A representation with no length unit the tree can read.
    #[error("representation #{0} has no length unit")]
    NoUnit(u64),
    /// An expanded tree past [`MAX_NODES`].
    #[error("its assembly tree expands to more than {0} nodes")]
    TooManyNodes(usize),
}

/// One node of the expanded tree.
#[derive(Debug, Clone, PartialEq)]
pub struct TreeNode {
    /// Index of the parent; parents come first.
    pub parent: Option<usize>,
    /// The PRODUCT_DEFINITION it places.
    pub definition: u64,
    /// Whether that definition has components (else it is a part, or has no shape).
    pub assembly: bool,
    /// The occurrence's name; empty for a root.
    pub instance_name: Vec<u16>,
    /// Placement in the parent: 3x4 row-major, translation in metres.
    pub transform: [f64; 12],
    /// What the product says about itself: its name as OCCT decodes it, and an assembly's
    /// node metadata.
    pub product: ProductData,
}

const IDENTITY: [f64; 12] = [1., 0., 0., 0., 0., 1., 0., 0., 0., 0., 1., 0.];

/// One occurrence: its child, its name and its placement.
struct Usage {
    child: u64,
    name: Vec<u16>,
    transform: [f64; 12],
}

/// The expanded assembly tree of the file `data` indexed as `index`.
pub fn tree(data: &[u8], index: &Index) -> Result<Vec<TreeNode>, TreeError> {
    let malformed = |id: u64| {
        let name = index.get(id).map_or(String::new(), |r| {
            String::from_utf8_lossy(first_type_name(data, r.body)).into_owned()
        });
        TreeError::Malformed(id, name)
    };
    let args = |id: u64, name: &[u8]| -> Result<Vec<Value<'_>>, TreeError> {
        let record = index.get(id).ok_or_else(|| malformed(id))?;
        values::part(data, record.body, name).ok_or_else(|| malformed(id))
    };
    let mut definitions = Vec::new();
    let mut usages: Vec<u64> = Vec::new();
    let mut pds_of_usage: HashMap<u64, Vec<u64>> = HashMap::default();
    let mut cdsrs: HashMap<u64, Vec<u64>> = HashMap::default(); // PDS -> CDSRs
    let mut sdr_of_rep: HashMap<u64, u64> = HashMap::default(); // rep -> PDS of its SDR
    let mut pds_definition: HashMap<u64, u64> = HashMap::default();
    for record in &index.records {
        let refs = index.refs_of(record);
        match first_type_name(data, record.body) {
            b"PRODUCT_DEFINITION" | b"PRODUCT_DEFINITION_WITH_ASSOCIATED_DOCUMENTS" => {
                definitions.push(record.id)
            }
            b"NEXT_ASSEMBLY_USAGE_OCCURRENCE" => usages.push(record.id),
            b"PRODUCT_DEFINITION_SHAPE" => {
                if let Some(&of) = refs.last() {
                    pds_of_usage.entry(of).or_default().push(record.id);
                    pds_definition.insert(record.id, of);
                }
            }
            b"CONTEXT_DEPENDENT_SHAPE_REPRESENTATION" => {
                if let [_, pds] = refs[..] {
                    cdsrs.entry(pds).or_default().push(record.id);
                }
            }
            b"SHAPE_DEFINITION_REPRESENTATION" => {
                if let [pds, rep] = refs[..] {
                    sdr_of_rep.entry(rep).or_insert(pds);
                }
            }
            _ => {}
        }
    }
    let definition_of_rep = |rep: u64| {
        sdr_of_rep
            .get(&rep)
            .and_then(|pds| pds_definition.get(pds))
            .copied()
    };
    let mut units: HashMap<u64, f64> = HashMap::default();
    let mut components: HashMap<u64, Vec<Usage>> = HashMap::default();
    let mut used: rustc_hash::FxHashSet<u64> = Default::default();
    for &nauo in &usages {
        let a = args(nauo, b"NEXT_ASSEMBLY_USAGE_OCCURRENCE")?;
        let (Some(parent), Some(child)) = (
            a.get(3).and_then(Value::as_ref),
            a.get(4).and_then(Value::as_ref),
        ) else {
            return Err(malformed(nauo));
        };
        used.insert(child);
        // Its shape relationship, through the shape of the occurrence; none: OCCT leaves the
        // occurrence out.
        let Some(cdsr) = pds_of_usage
            .get(&nauo)
            .into_iter()
            .flatten()
            .flat_map(|pds| cdsrs.get(pds).into_iter().flatten())
            .next()
        else {
            continue;
        };
        let relationship = index
            .get(*cdsr)
            .and_then(|r| index.refs_of(r).first().copied())
            .ok_or_else(|| malformed(*cdsr))?;
        let transform = placement(
            data,
            index,
            relationship,
            &mut units,
            &definition_of_rep,
            parent,
            child,
        )
        .map_err(|e| match e {
            Placement::Operator => TreeError::OperatorPlacement(nauo),
            Placement::NoUnit(rep) => TreeError::NoUnit(rep),
            Placement::Malformed(id) => malformed(id),
        })?;
        // Named by its description, else its name, else its id.
        let text = |k: usize| a.get(k).and_then(Value::as_str).filter(|s| !s.is_empty());
        let name = text(2).or(text(1)).or(text(0)).unwrap_or_default();
        components.entry(parent).or_default().push(Usage {
            child,
            name: decode_string(name),
            transform,
        });
    }
    let about = About::build(data, index);
    let mut products: HashMap<u64, ProductData> = HashMap::default();
    let mut read_product = |definition: u64| {
        products
            .entry(definition)
            .or_insert_with(|| product_data(data, index, &about, definition))
            .clone()
    };
    let mut nodes = Vec::new();
    for &root in definitions.iter().filter(|d| !used.contains(d)) {
        expand(&mut read_product, &components, root, &mut nodes)?;
    }
    Ok(nodes)
}

/// Most nodes an expanded tree may have: an assembly used twice on each of 40 levels would
/// expand to 2⁴⁰. Beyond it the file is read whole, in a worker, whose memory limit holds it.
pub const MAX_NODES: usize = 1_000_000;

/// Appends `root`'s node and, depth first, its components', in file order. Iterative, with the
/// path kept apart: a file may nest assemblies 10,000 deep (one does, in the tests), which a
/// recursion would pay for in stack.
fn expand(
    read_product: &mut dyn FnMut(u64) -> ProductData,
    components: &HashMap<u64, Vec<Usage>>,
    root: u64,
    nodes: &mut Vec<TreeNode>,
) -> Result<(), TreeError> {
    enum Step<'a> {
        Enter {
            definition: u64,
            parent: Option<usize>,
            instance_name: &'a [u16],
            transform: [f64; 12],
        },
        Leave(u64),
    }
    let mut on_path: rustc_hash::FxHashSet<u64> = Default::default();
    let mut steps = vec![Step::Enter {
        definition: root,
        parent: None,
        instance_name: &[],
        transform: IDENTITY,
    }];
    while let Some(step) = steps.pop() {
        let (definition, parent, instance_name, transform) = match step {
            Step::Leave(definition) => {
                on_path.remove(&definition);
                continue;
            }
            Step::Enter {
                definition,
                parent,
                instance_name,
                transform,
            } => (definition, parent, instance_name, transform),
        };
        if !on_path.insert(definition) {
            return Err(TreeError::Cycle(definition));
        }
        if nodes.len() >= MAX_NODES {
            return Err(TreeError::TooManyNodes(MAX_NODES));
        }
        let children = components.get(&definition);
        let product = read_product(definition);
        let at = nodes.len();
        nodes.push(TreeNode {
            parent,
            definition,
            assembly: children.is_some(),
            instance_name: instance_name.to_vec(),
            transform,
            product,
        });
        steps.push(Step::Leave(definition));
        // Reversed onto the stack, so that they come off in file order.
        for usage in children.into_iter().flatten().rev() {
            steps.push(Step::Enter {
                definition: usage.child,
                parent: Some(at),
                instance_name: &usage.name,
                transform: usage.transform,
            });
        }
    }
    Ok(())
}

enum Placement {
    Operator,
    NoUnit(u64),
    Malformed(u64),
}

/// The placement a shape relationship with a transformation gives the child in its parent.
fn placement(
    data: &[u8],
    index: &Index,
    relationship: u64,
    units: &mut HashMap<u64, f64>,
    definition_of_rep: &dyn Fn(u64) -> Option<u64>,
    parent: u64,
    child: u64,
) -> Result<[f64; 12], Placement> {
    let body = index
        .get(relationship)
        .ok_or(Placement::Malformed(relationship))?
        .body;
    let parts = values::parts(data, body).ok_or(Placement::Malformed(relationship))?;
    let of = |name: &[u8]| parts.iter().find(|(n, _)| *n == name).map(|(_, a)| a);
    let reps = of(b"REPRESENTATION_RELATIONSHIP").ok_or(Placement::Malformed(relationship))?;
    let (Some(rep1), Some(rep2)) = (
        reps.get(2).and_then(Value::as_ref),
        reps.get(3).and_then(Value::as_ref),
    ) else {
        return Err(Placement::Malformed(relationship));
    };
    let Some(operator) = of(b"REPRESENTATION_RELATIONSHIP_WITH_TRANSFORMATION")
        .and_then(|a| a.first())
        .and_then(Value::as_ref)
    else {
        // No transformation: the child sits at the parent's origin.
        return Ok(IDENTITY);
    };
    let operator_record = index.get(operator).ok_or(Placement::Malformed(operator))?;
    if first_type_name(data, operator_record.body) != b"ITEM_DEFINED_TRANSFORMATION" {
        return Err(Placement::Operator);
    }
    let items = index.refs_of(operator_record);
    let [mut origin, mut target] = items[..] else {
        return Err(Placement::Malformed(operator));
    };
    // The axes belong to rep1 and rep2; written the other way round, OCCT swaps them.
    let items_of = |rep: u64| {
        index
            .get(rep)
            .map_or(&[][..], |r| index.refs_of(r))
            .to_vec()
    };
    let (in1, in2) = (items_of(rep1), items_of(rep2));
    if !(in1.contains(&origin) && in2.contains(&target))
        && in1.contains(&target)
        && in2.contains(&origin)
    {
        std::mem::swap(&mut origin, &mut target);
    }
    let mut unit = |rep: u64| -> Result<f64, Placement> {
        if let Some(&u) = units.get(&rep) {
            return Ok(u);
        }
        let context = *items_of(rep).last().ok_or(Placement::Malformed(rep))?;
        let u = length_unit(data, index, context).ok_or(Placement::NoUnit(rep))?;
        units.insert(rep, u);
        Ok(u)
    };
    let (unit1, unit2) = (unit(rep1)?, unit(rep2)?);
    let m1 = axis(data, index, origin, unit1).ok_or(Placement::Malformed(origin))?;
    let m2 = axis(data, index, target, unit2).ok_or(Placement::Malformed(target))?;
    let t = compose(&invert(&m1), &m2);
    // The relationship names the child first; the other way round, OCCT inverts.
    let reversed =
        definition_of_rep(rep2) == Some(child) && definition_of_rep(rep1) == Some(parent);
    Ok(if reversed { invert(&t) } else { t })
}

/// AXIS2_PLACEMENT_3D as a matrix: columns x, y, z and the location (in metres).
fn axis(data: &[u8], index: &Index, id: u64, unit: f64) -> Option<[f64; 12]> {
    let record = index.get(id)?;
    let a = values::part(data, record.body, b"AXIS2_PLACEMENT_3D")?;
    let coordinates = |v: Option<&Value>, name: &[u8]| -> Option<Option<[f64; 3]>> {
        let Some(id) = v.and_then(Value::as_ref) else {
            return Some(None);
        };
        let r = index.get(id)?;
        let args = values::part(data, r.body, name)?;
        let c: Vec<f64> = args
            .get(1)?
            .as_list()?
            .iter()
            .filter_map(Value::as_number)
            .collect();
        Some(Some([
            *c.first()?,
            c.get(1).copied().unwrap_or(0.0),
            c.get(2).copied().unwrap_or(0.0),
        ]))
    };
    let p = coordinates(a.get(1), b"CARTESIAN_POINT")?.unwrap_or([0.0; 3]);
    let z = normalize(coordinates(a.get(2), b"DIRECTION")?.unwrap_or([0., 0., 1.]))?;
    let x_hint = coordinates(a.get(3), b"DIRECTION")?.unwrap_or([1., 0., 0.]);
    // gp_Ax2(P, N, Vx): X is Vx made perpendicular to N; Y = N × X.
    let x = normalize(cross(cross(z, x_hint), z)).or_else(|| {
        // A reference direction along the axis: gp_Ax2(P, N) picks X itself.
        let alt = if z[0].abs() < 0.9 {
            [1., 0., 0.]
        } else {
            [0., 1., 0.]
        };
        normalize(cross(cross(z, alt), z))
    })?;
    let y = cross(z, x);
    Some([
        x[0],
        y[0],
        z[0],
        p[0] * unit,
        x[1],
        y[1],
        z[1],
        p[1] * unit,
        x[2],
        y[2],
        z[2],
        p[2] * unit,
    ])
}

/// Metres per length unit of a representation context: its GLOBAL_UNIT_ASSIGNED_CONTEXT's
/// length unit (an SI unit with its prefix, or a conversion-based unit).
pub(super) fn length_unit(data: &[u8], index: &Index, context: u64) -> Option<f64> {
    let record = index.get(context)?;
    let parts = values::parts(data, record.body)?;
    let units = parts
        .iter()
        .find(|(n, _)| *n == b"GLOBAL_UNIT_ASSIGNED_CONTEXT")?
        .1
        .first()?
        .as_list()?
        .iter()
        .filter_map(Value::as_ref)
        .collect::<Vec<_>>();
    units
        .into_iter()
        .find_map(|u| unit_metres(data, index, u, 0))
}

/// Metres in the unit `id`, if it is a length unit.
pub(super) fn unit_metres(data: &[u8], index: &Index, id: u64, depth: usize) -> Option<f64> {
    if depth > 8 {
        return None;
    }
    let record = index.get(id)?;
    let parts = values::parts(data, record.body)?;
    let of = |name: &[u8]| parts.iter().find(|(n, _)| *n == name).map(|(_, a)| a);
    of(b"LENGTH_UNIT")?;
    if let Some(si) = of(b"SI_UNIT") {
        let prefix = match si.first() {
            Some(Value::Enum(p)) => prefix_factor(p)?,
            _ => 1.0,
        };
        return match si.get(1) {
            Some(Value::Enum(b"METRE")) => Some(prefix),
            _ => None,
        };
    }
    let measure = of(b"CONVERSION_BASED_UNIT")?.get(1)?.as_ref()?;
    let m = index.get(measure)?;
    let args = values::part(data, m.body, first_type_name(data, m.body))?;
    let value = args.first()?.as_number()?;
    let base = unit_metres(data, index, args.get(1)?.as_ref()?, depth + 1)?;
    Some(value * base)
}

fn prefix_factor(prefix: &[u8]) -> Option<f64> {
    Some(match prefix {
        b"EXA" => 1e18,
        b"PETA" => 1e15,
        b"TERA" => 1e12,
        b"GIGA" => 1e9,
        b"MEGA" => 1e6,
        b"KILO" => 1e3,
        b"HECTO" => 1e2,
        b"DECA" => 1e1,
        b"DECI" => 1e-1,
        b"CENTI" => 1e-2,
        b"MILLI" => 1e-3,
        b"MICRO" => 1e-6,
        b"NANO" => 1e-9,
        b"PICO" => 1e-12,
        b"FEMTO" => 1e-15,
        b"ATTO" => 1e-18,
        _ => return None,
    })
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn normalize(v: [f64; 3]) -> Option<[f64; 3]> {
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    (n > 1e-12).then(|| [v[0] / n, v[1] / n, v[2] / n])
}

/// `a · b` of two rigid 3x4 transforms.
pub(crate) fn compose(a: &[f64; 12], b: &[f64; 12]) -> [f64; 12] {
    let mut out = [0.0; 12];
    for r in 0..3 {
        for c in 0..4 {
            let mut v: f64 = (0..3).map(|k| a[r * 4 + k] * b[k * 4 + c]).sum();
            if c == 3 {
                v += a[r * 4 + 3];
            }
            out[r * 4 + c] = v;
        }
    }
    out
}

/// The inverse of a rigid 3x4 transform (rotation transposed).
fn invert(m: &[f64; 12]) -> [f64; 12] {
    let mut out = [0.0; 12];
    for r in 0..3 {
        for c in 0..3 {
            out[r * 4 + c] = m[c * 4 + r];
        }
        out[r * 4 + 3] = -(0..3).map(|k| m[k * 4 + r] * m[k * 4 + 3]).sum::<f64>();
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_assembly_places_its_parts_as_its_occurrences_say() {
        let file = b"ISO-10303-21;\nHEADER;\nENDSEC;\nDATA;\n\
            #1=PRODUCT_DEFINITION('d','',#20,#30);\n\
            #3=PRODUCT_DEFINITION('top','',#22,#30);\n\
            #4=NEXT_ASSEMBLY_USAGE_OCCURRENCE('1','first','',#3,#1,$);\n\
            #5=NEXT_ASSEMBLY_USAGE_OCCURRENCE('2','second','the second',#3,#1,$);\n\
            #6=PRODUCT_DEFINITION_SHAPE('','',#4);\n\
            #7=PRODUCT_DEFINITION_SHAPE('','',#5);\n\
            #8=CONTEXT_DEPENDENT_SHAPE_REPRESENTATION(#9,#6);\n\
            #9=(REPRESENTATION_RELATIONSHIP('','',#40,#42)REPRESENTATION_RELATIONSHIP_WITH_TRANSFORMATION(#11)SHAPE_REPRESENTATION_RELATIONSHIP());\n\
            #10=CONTEXT_DEPENDENT_SHAPE_REPRESENTATION(#12,#7);\n\
            #12=(REPRESENTATION_RELATIONSHIP('','',#40,#42)REPRESENTATION_RELATIONSHIP_WITH_TRANSFORMATION(#13)SHAPE_REPRESENTATION_RELATIONSHIP());\n\
            #11=ITEM_DEFINED_TRANSFORMATION('','',#50,#51);\n\
            #13=ITEM_DEFINED_TRANSFORMATION('','',#50,#52);\n\
            #14=SHAPE_DEFINITION_REPRESENTATION(#15,#40);\n\
            #15=PRODUCT_DEFINITION_SHAPE('','',#1);\n\
            #16=SHAPE_DEFINITION_REPRESENTATION(#17,#42);\n\
            #17=PRODUCT_DEFINITION_SHAPE('','',#3);\n\
            #20=PRODUCT_DEFINITION_FORMATION('','',#25);\n\
            #22=PRODUCT_DEFINITION_FORMATION('','',#27);\n\
            #25=PRODUCT('P-1','bolt','',(#31));\n#27=PRODUCT('TOP','','',(#31));\n\
            #40=SHAPE_REPRESENTATION('',(#50),#60);\n\
            #42=SHAPE_REPRESENTATION('',(#51,#52),#61);\n\
            #50=AXIS2_PLACEMENT_3D('',#80,$,$);\n\
            #51=AXIS2_PLACEMENT_3D('',#81,$,$);\n\
            #52=AXIS2_PLACEMENT_3D('',#82,#83,#84);\n\
            #60=(GEOMETRIC_REPRESENTATION_CONTEXT(3)GLOBAL_UNIT_ASSIGNED_CONTEXT((#70))REPRESENTATION_CONTEXT('',''));\n\
            #61=(GEOMETRIC_REPRESENTATION_CONTEXT(3)GLOBAL_UNIT_ASSIGNED_CONTEXT((#71))REPRESENTATION_CONTEXT('',''));\n\
            #70=(LENGTH_UNIT()NAMED_UNIT(*)SI_UNIT(.MILLI.,.METRE.));\n\
            #71=(CONVERSION_BASED_UNIT('INCH',#72)LENGTH_UNIT()NAMED_UNIT(#73));\n\
            #72=LENGTH_MEASURE_WITH_UNIT(LENGTH_MEASURE(25.4),#70);\n\
            #80=CARTESIAN_POINT('',(0.,0.,0.));\n\
            #81=CARTESIAN_POINT('',(1.,2.,3.));\n\
            #82=CARTESIAN_POINT('',(10.,0.,0.));\n\
            #83=DIRECTION('',(0.,0.,1.));\n#84=DIRECTION('',(0.,1.,0.));\n\
            ENDSEC;\nEND-ISO-10303-21;\n";
        let index = Index::scan(file).unwrap();
        let nodes = tree(file, &index).unwrap();
        let text = |u: &[u16]| String::from_utf16_lossy(u);
        let summary: Vec<(Option<usize>, u64, String, String)> = nodes
            .iter()
            .map(|n| {
                (
                    n.parent,
                    n.definition,
                    text(&n.product.name),
                    text(&n.instance_name),
                )
            })
            .collect();
        assert_eq!(
            summary,
            [
                (None, 3, "TOP".into(), "".into()),
                (Some(0), 1, "bolt".into(), "first".into()),
                (Some(0), 1, "bolt".into(), "the second".into()),
            ]
        );
        // Inches in the assembly: 1 in = 0.0254 m.
        let t = nodes[1].transform;
        assert!(
            (t[3] - 0.0254).abs() < 1e-12 && (t[7] - 0.0508).abs() < 1e-12,
            "{t:?}"
        );
        // A quarter turn about z: x goes to y.
        let t = nodes[2].transform;
        let expected = [0., -1., 0., 0.254, 1., 0., 0., 0., 0., 0., 1., 0.];
        assert!(
            t.iter().zip(expected).all(|(a, b)| (a - b).abs() < 1e-12),
            "{t:?}"
        );
        assert!(nodes[0].assembly && !nodes[1].assembly);
        let metadata = nodes[1].product.metadata(1e-3);
        let keys: Vec<String> = metadata.iter().map(|(k, _)| text(k)).collect();
        assert_eq!(keys, ["product id", "product name"]);
    }

    #[test]
    fn a_tree_that_expands_past_the_bound_is_refused() {
        // 21 assemblies, each placing the next twice: 2^21 leaves.
        let mut file = String::from("ISO-10303-21;\nHEADER;\nENDSEC;\nDATA;\n");
        let levels = 21u64;
        for i in 0..=levels {
            file += &format!("#{}=PRODUCT_DEFINITION('','',$,$);\n", 1000 + i);
        }
        let mut id = 5000;
        for i in 0..levels {
            for _ in 0..2 {
                let (nauo, pds, cdsr, rr) = (id, id + 1, id + 2, id + 3);
                id += 4;
                file += &format!(
                    "#{nauo}=NEXT_ASSEMBLY_USAGE_OCCURRENCE('','','',#{},#{},$);\n\
                     #{pds}=PRODUCT_DEFINITION_SHAPE('','',#{nauo});\n\
                     #{cdsr}=CONTEXT_DEPENDENT_SHAPE_REPRESENTATION(#{rr},#{pds});\n\
                     #{rr}=(REPRESENTATION_RELATIONSHIP('','',#1,#2)SHAPE_REPRESENTATION_RELATIONSHIP());\n",
                    1000 + i,
                    1001 + i
                );
            }
        }
        file += "ENDSEC;\nEND-ISO-10303-21;\n";
        let index = Index::scan(file.as_bytes()).unwrap();
        assert_eq!(
            tree(file.as_bytes(), &index),
            Err(TreeError::TooManyNodes(MAX_NODES))
        );
    }

    #[test]
    fn a_transform_and_its_inverse_compose_to_the_identity() {
        let m = [0., -1., 0., 5., 1., 0., 0., -2., 0., 0., 1., 7.];
        let i = compose(&m, &invert(&m));
        assert!(i.iter().zip(IDENTITY).all(|(a, b)| (a - b).abs() < 1e-12));
    }
}
