//! What a product says about itself, read as the kernel reads it for an assembly's node
//! ([`crate::kernel::ImportedNode::metadata`]): product id, name and description, the
//! definition's description, user-defined properties of the definition or its shape, and the
//! validation properties (volume, area, centroid) the file states for it.
//!
//! The kernel's keys and value encoding are kept: values are UTF-8 bytes, one unit each;
//! numbers printed as C's `%.10g`; validation measures in model units (see [`Stated`]).

use super::index::{first_type_name, Index};
use super::values::{self, decode_string, Value};
use rustc_hash::FxHashMap as HashMap;

/// A validation measure as the file states it, ready for any model unit: `value` is in metres
/// to the `power` (3 for a volume in a length unit cubed); a measure whose unit is not a
/// length's power has `power` 0 and is taken as it is, as OCCT takes it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stated {
    /// The value, in metres to the `power`.
    pub value: f64,
    /// See above.
    pub power: f64,
}

impl Stated {
    fn in_model_units(self, unit_to_meter: f64) -> f64 {
        self.value / unit_to_meter.powf(self.power)
    }
}

/// A product definition's name and metadata.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ProductData {
    /// Its product's name, else its id, decoded as the kernel decodes names.
    pub name: Vec<u16>,
    /// Product, definition and user-defined entries, in the kernel's order.
    pub entries: Vec<(Vec<u16>, Vec<u16>)>,
    /// Stated volume.
    pub volume: Option<Stated>,
    /// Stated area.
    pub area: Option<Stated>,
    /// Stated centroid (each coordinate with power 1, or all 0).
    pub centroid: Option<[Stated; 3]>,
}

impl ProductData {
    /// The entries with the validation properties after them, in model units.
    pub fn metadata(&self, unit_to_meter: f64) -> Vec<(Vec<u16>, Vec<u16>)> {
        let mut out = self.entries.clone();
        let mut add = |key: &str, value: String| out.push((units(key), bytes(&value)));
        if let Some(v) = self.volume {
            add("validation volume", g10(v.in_model_units(unit_to_meter)));
        }
        if let Some(a) = self.area {
            add("validation area", g10(a.in_model_units(unit_to_meter)));
        }
        if let Some(c) = self.centroid {
            let xyz: Vec<String> = c
                .iter()
                .map(|c| g10(c.in_model_units(unit_to_meter)))
                .collect();
            add("validation centroid", xyz.join(" "));
        }
        out
    }
}

/// The records about other records, by the record they are about: shapes (PDS), property
/// definitions, shape aspects, property representations and make-from options (by their
/// relating definition), each in file order.
pub struct About {
    of: HashMap<u64, Vec<u64>>,
}

impl About {
    /// Finds them in one pass over the index.
    pub fn build(data: &[u8], index: &Index) -> About {
        let mut of: HashMap<u64, Vec<u64>> = HashMap::default();
        for record in &index.records {
            let refs = index.refs_of(record);
            let subject = match first_type_name(data, record.body) {
                b"PRODUCT_DEFINITION_SHAPE" | b"PROPERTY_DEFINITION" => refs.last(),
                b"SHAPE_ASPECT"
                | b"PROPERTY_DEFINITION_REPRESENTATION"
                | b"MAKE_FROM_USAGE_OPTION" => refs.first(),
                _ => None,
            };
            if let Some(&subject) = subject {
                of.entry(subject).or_default().push(record.id);
            }
        }
        About { of }
    }

    fn of(&self, id: u64) -> &[u64] {
        self.of.get(&id).map_or(&[], Vec::as_slice)
    }
}

/// The name and metadata of product definition `definition`.
pub fn product_data(data: &[u8], index: &Index, about: &About, definition: u64) -> ProductData {
    let mut out = definition_data(data, index, about, definition);
    add_make_from(data, index, about, definition, &mut out.entries);
    out.entries.retain(|(_, v)| !v.is_empty());
    out
}

/// The material a part is made from: a MAKE_FROM_USAGE_OPTION(id, name, description, relating,
/// related, ranking, rationale, quantity) whose relating definition is the part's and whose
/// related one is the material's, a product of its own with no shape. Its name is the part's
/// material unless the part names one itself. Creo writes the part's own parameters onto that
/// material definition (bug33569: PTC_COMMON_NAME names the .prt file, beside PART_NO,
/// DRAWING_NO, the density), so its user-defined attributes are the part's, each unless the
/// part states that key itself. The first option in the file only: alternatives are ranked,
/// and the first is the one in use.
fn add_make_from(
    data: &[u8],
    index: &Index,
    about: &About,
    definition: u64,
    entries: &mut Vec<(Vec<u16>, Vec<u16>)>,
) {
    let related = about.of(definition).iter().find_map(|&r| {
        let (kind, args) = first_part(data, index, r)?;
        let relating = args.get(3).and_then(Value::as_ref);
        (kind == b"MAKE_FROM_USAGE_OPTION" && relating == Some(definition))
            .then(|| args.get(4).and_then(Value::as_ref))
            .flatten()
    });
    let Some(material) = related else {
        return;
    };
    let of_material = definition_data(data, index, about, material);
    let key = units("material");
    if !entries.iter().any(|(k, _)| *k == key) {
        // As the kernel hands a value over: its UTF-8 bytes, one unit each.
        let name = bytes(&String::from_utf16_lossy(&of_material.name));
        entries.push((key.clone(), name));
    }
    // Its product's own entries describe the material product, not the part.
    let product = [
        "product id",
        "product name",
        "product description",
        "definition description",
    ]
    .map(units);
    for (k, v) in of_material.entries {
        if !product.contains(&k) && !entries.iter().any(|(e, _)| *e == k) {
            entries.push((k, v));
        }
    }
}

/// [`product_data`] without the material it is made from.
fn definition_data(data: &[u8], index: &Index, about: &About, definition: u64) -> ProductData {
    let args = |id: u64| first_part(data, index, id);
    let text = |args: &[Value], k: usize| -> Vec<u8> {
        args.get(k)
            .and_then(Value::as_str)
            .unwrap_or_default()
            .to_vec()
    };
    let reference = |args: &[Value], k: usize| args.get(k).and_then(Value::as_ref);
    let mut out = ProductData::default();
    // PRODUCT_DEFINITION(id, description, formation, context) -> formation(id, description,
    // product) -> PRODUCT(id, name, description, contexts).
    let Some((_, pd)) = args(definition) else {
        return out;
    };
    let product = reference(&pd, 2)
        .and_then(args)
        .and_then(|(_, formation)| reference(&formation, 2))
        .and_then(args)
        .filter(|(name, _)| *name == b"PRODUCT")
        .map(|(_, p)| p);
    let mut entries = Vec::new();
    if let Some(p) = &product {
        let (id, name) = (text(p, 0), text(p, 1));
        out.name = decode_string(if name.is_empty() { &id } else { &name });
        entries.push(("product id", id));
        entries.push(("product name", name));
        entries.push(("product description", text(p, 2)));
    }
    entries.push(("definition description", text(&pd, 1)));
    for (key, raw) in entries {
        if !raw.is_empty() {
            out.entries.push((units(key), utf8_units(&raw)));
        }
    }
    // Properties of the definition, directly or through its shape or the shape's aspects.
    let mut properties = Vec::new();
    for &r in about.of(definition) {
        match index.get(r).map(|rec| first_type_name(data, rec.body)) {
            Some(b"PRODUCT_DEFINITION_SHAPE") => {
                for &s in about.of(r) {
                    match index.get(s).map(|rec| first_type_name(data, rec.body)) {
                        Some(b"PROPERTY_DEFINITION") => properties.push(s),
                        Some(b"SHAPE_ASPECT") => properties.extend(
                            about
                                .of(s)
                                .iter()
                                .filter(|&&p| {
                                    index.get(p).map(|rec| first_type_name(data, rec.body))
                                        == Some(b"PROPERTY_DEFINITION")
                                })
                                .copied(),
                        ),
                        _ => {}
                    }
                }
            }
            Some(b"PROPERTY_DEFINITION") => properties.push(r),
            _ => {}
        }
    }
    for property in properties {
        let Some((_, p)) = args(property) else {
            continue;
        };
        let name = String::from_utf8_lossy(&text(&p, 0)).to_lowercase();
        let validation = name.replace('_', " ") == "geometric validation property";
        if name.contains("validation") {
            // Validation properties of the definition's own shape (not of an occurrence's,
            // not of an aspect's) are the product's stated measures.
            let of_shape = reference(&p, 2).is_some_and(|s| {
                args(s).is_some_and(|(n, a)| {
                    n == b"PRODUCT_DEFINITION_SHAPE" && reference(&a, 2) == Some(definition)
                })
            });
            if validation && of_shape {
                stated(data, index, about, property, &mut out);
            }
            continue;
        }
        user_property(data, index, about, property, &mut out.entries);
    }
    out.entries.retain(|(_, v)| !v.is_empty());
    out
}

/// A user-defined property's items as entries: a descriptive item is name = text, a measure
/// name = number, a point name = "x y z"; the items of a "material name" representation name
/// the material.
fn user_property(
    data: &[u8],
    index: &Index,
    about: &About,
    property: u64,
    out: &mut Vec<(Vec<u16>, Vec<u16>)>,
) {
    for rep in representations(data, index, about, property) {
        let Some((_, args)) = first_part(data, index, rep) else {
            continue;
        };
        let material = args.first().and_then(Value::as_str) == Some(b"material name");
        for item in args.get(1).and_then(Value::as_list).unwrap_or_default() {
            let Some((kind, a)) = item.as_ref().and_then(|i| first_part(data, index, i)) else {
                continue;
            };
            let key = a.first().and_then(Value::as_str).unwrap_or_default();
            if material {
                out.push((units("material"), utf8_units(key)));
                continue;
            }
            if key.is_empty() {
                continue;
            }
            let value = match kind {
                b"DESCRIPTIVE_REPRESENTATION_ITEM" => a
                    .get(1)
                    .and_then(Value::as_str)
                    .map(utf8_units)
                    .unwrap_or_default(),
                b"MEASURE_REPRESENTATION_ITEM" => match a.get(1).and_then(Value::as_number) {
                    Some(v) => bytes(&g10(v)),
                    None => continue,
                },
                b"CARTESIAN_POINT" => {
                    let xyz: Vec<String> = a
                        .get(1)
                        .and_then(Value::as_list)
                        .unwrap_or_default()
                        .iter()
                        .filter_map(Value::as_number)
                        .map(g10)
                        .collect();
                    bytes(&xyz.join(" "))
                }
                _ => continue,
            };
            out.push((utf8_units(key), value));
        }
    }
}

/// The validation measures of one property; a later statement replaces an earlier one.
fn stated(data: &[u8], index: &Index, about: &About, property: u64, out: &mut ProductData) {
    for rep in representations(data, index, about, property) {
        let Some((_, args)) = first_part(data, index, rep) else {
            continue;
        };
        let context = args.get(2).and_then(Value::as_ref);
        for item in args.get(1).and_then(Value::as_list).unwrap_or_default() {
            let Some((kind, a)) = item.as_ref().and_then(|i| first_part(data, index, i)) else {
                continue;
            };
            match kind {
                b"MEASURE_REPRESENTATION_ITEM" => {
                    let Some(Value::Typed(measure, v)) = a.get(1) else {
                        continue;
                    };
                    let Some(value) = v.first().and_then(Value::as_number) else {
                        continue;
                    };
                    let (scale, power) = a
                        .get(2)
                        .and_then(Value::as_ref)
                        .map_or((1.0, 0.0), |u| length_powers(data, index, u));
                    let s = Stated {
                        value: value * scale,
                        power,
                    };
                    match *measure {
                        b"VOLUME_MEASURE" => out.volume = Some(s),
                        b"AREA_MEASURE" => out.area = Some(s),
                        _ => {}
                    }
                }
                b"CARTESIAN_POINT" => {
                    let c: Vec<f64> = a
                        .get(1)
                        .and_then(Value::as_list)
                        .unwrap_or_default()
                        .iter()
                        .filter_map(Value::as_number)
                        .collect();
                    let [x, y, z] = c[..] else {
                        continue;
                    };
                    let unit = context.and_then(|c| super::assembly::length_unit(data, index, c));
                    let at = |v: f64| match unit {
                        Some(u) => Stated {
                            value: v * u,
                            power: 1.0,
                        },
                        None => Stated {
                            value: v,
                            power: 0.0,
                        },
                    };
                    out.centroid = Some([at(x), at(y), at(z)]);
                }
                _ => {}
            }
        }
    }
}

/// The type and parameters of record `id` (its first part, when complex).
fn first_part<'a>(data: &'a [u8], index: &Index, id: u64) -> Option<(&'a [u8], Vec<Value<'a>>)> {
    values::parts(data, index.get(id)?.body)?.into_iter().next()
}

/// The representations a property's PROPERTY_DEFINITION_REPRESENTATIONs use, in file order.
fn representations(data: &[u8], index: &Index, about: &About, property: u64) -> Vec<u64> {
    about
        .of(property)
        .iter()
        .filter_map(|&pdr| {
            let record = index.get(pdr)?;
            (first_type_name(data, record.body) == b"PROPERTY_DEFINITION_REPRESENTATION")
                .then(|| index.refs_of(record).get(1).copied())
                .flatten()
        })
        .collect()
}

/// A unit as a power of length: a derived unit's length elements multiplied (metres to the
/// sum of their exponents); anything else (1, 0), as OCCT leaves it unscaled.
fn length_powers(data: &[u8], index: &Index, unit: u64) -> (f64, f64) {
    let Some(record) = index.get(unit) else {
        return (1.0, 0.0);
    };
    let Some(args) = values::part(data, record.body, b"DERIVED_UNIT") else {
        return (1.0, 0.0);
    };
    let (mut scale, mut power) = (1.0, 0.0);
    for element in args
        .first()
        .and_then(Value::as_list)
        .unwrap_or_default()
        .iter()
        .filter_map(Value::as_ref)
    {
        let Some(e) = index.get(element) else {
            continue;
        };
        let Some(a) = values::part(data, e.body, b"DERIVED_UNIT_ELEMENT") else {
            continue;
        };
        let (Some(named), Some(exponent)) = (
            a.first().and_then(Value::as_ref),
            a.get(1).and_then(Value::as_number),
        ) else {
            continue;
        };
        if let Some(metres) = super::assembly::unit_metres(data, index, named, 0) {
            scale *= metres.powf(exponent);
            power += exponent;
        }
    }
    (scale, power)
}

fn units(s: &str) -> Vec<u16> {
    s.encode_utf16().collect()
}

/// A string as the kernel hands over its metadata values: decoded, then its UTF-8 bytes one
/// unit each.
fn utf8_units(raw: &[u8]) -> Vec<u16> {
    bytes(&String::from_utf16_lossy(&decode_string(raw)))
}

fn bytes(s: &str) -> Vec<u16> {
    s.bytes().map(u16::from).collect()
}

/// `v` as C's `printf("%.10g")` prints it.
pub fn g10(v: f64) -> String {
    if v == 0.0 {
        return if v.is_sign_negative() { "-0" } else { "0" }.to_owned();
    }
    if !v.is_finite() {
        return if v.is_nan() {
            "nan".to_owned()
        } else if v > 0.0 {
            "inf".to_owned()
        } else {
            "-inf".to_owned()
        };
    }
    // Ten significant digits, rounded once: the exponent of that decides the form.
    let scientific = format!("{v:.9e}");
    let (mantissa, exponent) = scientific.split_once('e').unwrap_or((&scientific, "0"));
    let exponent: i32 = exponent.parse().unwrap_or(0);
    let trim = |s: &str| -> String {
        if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_owned()
        } else {
            s.to_owned()
        }
    };
    if !(-4..10).contains(&exponent) {
        let sign = if exponent < 0 { '-' } else { '+' };
        format!("{}e{sign}{:02}", trim(mantissa), exponent.abs())
    } else {
        let decimals = (9 - exponent).max(0) as usize;
        trim(&format!("{v:.decimals$}"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_print_as_percent_10g() {
        for (v, c) in [
            (764519.8156, "764519.8156"),
            (1.255137241e10, "1.255137241e+10"),
            (91383572.78, "91383572.78"),
            (0.002729711714, "0.002729711714"),
            (-1270.0, "-1270"),
            (1e-5, "1e-05"),
            (0.0001234567891234, "0.0001234567891"),
            (99999999995.0, "1e+11"),
            (9999999999.4, "9999999999"),
            (0.0, "0"),
        ] {
            assert_eq!(g10(v), c, "{v}");
        }
    }
}
