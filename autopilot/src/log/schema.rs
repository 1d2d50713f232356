//! JSON Schema for the log's messages: the [`LogSchema`] trait every record implements, the
//! schemas derived from the record types ([`derived`], `schemars`, for the JSON-only event
//! records), small builders for the ones still written by hand (draft 2020-12 subset: the
//! protobuf records, whose descriptors [`super::proto`] builds from them, and Foxglove's
//! well-known schemas), the per-process cache of each record's MCAP schema ([`prepared_schema`]:
//! the JSON text or the protobuf descriptor set, which the recorder and
//! [`super::topics::prepare_schemas`] share), and checkers that tests use to hold each schema to
//! the subset ([`check_dialect`]) and each record's serialized JSON to its schema.
//!
//! The subset is what Foxglove's and PlotJuggler's JSON-Schema readers understand: `object` with
//! `properties` (no `$ref`, no type unions), `array` with `items`, `number`, `integer`, `string`,
//! `boolean`, and integer enumerations as `oneOf` of `const` (Foxglove's own style). Optional
//! fields are left out of `required` and omitted from the message when absent (never `null`).

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex, OnceLock};

use schemars::generate::SchemaSettings;
use schemars::transform::RecursiveTransform;
use schemars::JsonSchema;
use serde::Serialize;
use serde_json::{json, Map, Value};

use super::proto::MessagePlan;

/// A message type that can be logged: its MCAP schema name and its JSON Schema.
pub trait LogSchema: Serialize {
    /// Schema name in the MCAP file: `foxglove.*` for Foxglove's well-known schemas (so its
    /// panels recognise them), `autopilot.*` for ours.
    const SCHEMA_NAME: &'static str;
    /// Logged as protobuf (the message type derived from [`Self::json_schema`], see
    /// [`super::proto`]) instead of JSON: the high-rate records, where JSON's field names and
    /// digits cost most of the logging time.
    const PROTOBUF: bool = false;
    /// The JSON Schema of the serialized message.
    fn json_schema() -> Value;
}

/// A record type's MCAP schema, built once per process ([`prepared_schema`]).
#[derive(Debug)]
pub struct PreparedSchema {
    /// The schema record's data: JSON Schema text, or a protobuf `FileDescriptorSet`.
    pub data: Vec<u8>,
    /// The protobuf message type ([`LogSchema::PROTOBUF`]), else `None` (JSON).
    pub plan: Option<Arc<MessagePlan>>,
}

type SchemaCache = Mutex<BTreeMap<&'static str, Arc<PreparedSchema>>>;

/// `M`'s schema, built on first use and then shared by every file of the process: building the
/// JSON Schemas and descriptor sets costs ~1 ms for all topics, which would otherwise land on
/// the flight loop as each topic first appears ([`super::topics::prepare_schemas`] builds them
/// all before the first frame).
pub fn prepared_schema<M: LogSchema>() -> Result<Arc<PreparedSchema>, String> {
    static CACHE: OnceLock<SchemaCache> = OnceLock::new();
    let cache = CACHE.get_or_init(|| Mutex::new(BTreeMap::new()));
    if let Some(s) = cache.lock().map_err(|e| e.to_string())?.get(M::SCHEMA_NAME) {
        return Ok(Arc::clone(s));
    }
    let schema = M::json_schema();
    let prepared = if M::PROTOBUF {
        let plan = MessagePlan::from_json_schema(M::SCHEMA_NAME, &schema).map_err(|e| e.0)?;
        PreparedSchema {
            data: plan.file_descriptor_set(),
            plan: Some(Arc::new(plan)),
        }
    } else {
        PreparedSchema {
            data: serde_json::to_vec(&schema).map_err(|e| e.to_string())?,
            plan: None,
        }
    };
    let prepared = Arc::new(prepared);
    cache
        .lock()
        .map_err(|e| e.to_string())?
        .insert(M::SCHEMA_NAME, Arc::clone(&prepared));
    Ok(prepared)
}

/// `T`'s schema from `#[derive(JsonSchema)]`, in the subset above, titled `title` (the MCAP
/// schema name, as the hand-written ones are): subschemas inlined, no `$schema`, the schema of
/// what serializes (a `#[serde(default)]` field is required, a `skip_serializing_if` one is
/// not), an `Option` as its inner type (absent, never `null`), no `format` (in this subset a
/// `format` would mean a protobuf `double`), and a unit-variant enumeration as a string `enum`.
/// The doc comments are the descriptions.
pub fn derived<T: JsonSchema>(title: &str) -> Value {
    let generator = SchemaSettings::draft2020_12()
        .for_serialize()
        .with(|s| {
            s.inline_subschemas = true;
            s.meta_schema = None;
        })
        .with_transform(RecursiveTransform(narrow_to_subset))
        .into_generator();
    let mut schema = generator.into_root_schema_for::<T>().to_value();
    if let Some(o) = schema.as_object_mut() {
        o.insert("title".into(), json!(title));
    }
    schema
}

/// One schema object of [`derived`], without its subschemas (the [`RecursiveTransform`] visits
/// those).
fn narrow_to_subset(schema: &mut schemars::Schema) {
    let Some(o) = schema.as_object_mut() else {
        return;
    };
    o.remove("format");
    // An annotation of `#[serde(default)]` fields; a reader has no use for it here.
    o.remove("default");
    // `Option<T>`: `"type": [T, "null"]` or `"anyOf": [T, {"type": "null"}]`.
    if let Some(Value::Array(types)) = o.get_mut("type") {
        types.retain(|t| t != "null");
        if let [only] = types.as_slice() {
            let only = only.clone();
            o.insert("type".into(), only);
        }
    }
    if let Some(Value::Array(alts)) = o.get("anyOf") {
        let not_null: Vec<&Value> = alts
            .iter()
            .filter(|a| a.get("type").and_then(Value::as_str) != Some("null"))
            .collect();
        if let [Value::Object(inner)] = not_null.as_slice() {
            let inner = inner.clone();
            o.remove("anyOf");
            for (k, v) in inner {
                // The field's own metadata (its doc comment) wins over the type's.
                o.entry(k).or_insert(v);
            }
        }
    }
    // Documented unit variants: `"oneOf": [{"type": "string", "const": "a", ...}, ...]`, the
    // undocumented ones gathered in one `{"type": "string", "enum": [...]}` among them.
    if let Some(Value::Array(alts)) = o.get("oneOf") {
        let strings = |a: &Value| -> Option<Vec<Value>> {
            if a.get("type").and_then(Value::as_str) != Some("string") {
                return None;
            }
            match (a.get("const"), a.get("enum")) {
                (Some(c), None) if c.is_string() => Some(vec![c.clone()]),
                (None, Some(Value::Array(e))) if e.iter().all(Value::is_string) => Some(e.clone()),
                _ => None,
            }
        };
        let consts: Option<Vec<Vec<Value>>> = alts.iter().map(strings).collect();
        if let Some(consts) = consts.map(|c| c.concat()) {
            o.remove("oneOf");
            o.insert("type".into(), json!("string"));
            o.insert("enum".into(), Value::Array(consts));
        }
    }
}

pub(crate) fn number(description: &str) -> Value {
    json!({ "type": "number", "description": description })
}

/// A number that needs double precision in protobuf (latitude, longitude: `float` would keep
/// 0.4 m); plain [`number`]s are single precision there.
pub(crate) fn double(description: &str) -> Value {
    json!({ "type": "number", "format": "double", "description": description })
}

pub(crate) fn unsigned(description: &str) -> Value {
    json!({ "type": "integer", "minimum": 0, "description": description })
}

pub(crate) fn boolean(description: &str) -> Value {
    json!({ "type": "boolean", "description": description })
}

pub(crate) fn string(description: &str) -> Value {
    json!({ "type": "string", "description": description })
}

/// An integer enumeration as Foxglove writes it: `oneOf` of titled constants.
pub(crate) fn integer_enum(title: &str, description: &str, values: &[(&str, i64)]) -> Value {
    let one_of: Vec<Value> = values
        .iter()
        .map(|(t, v)| json!({ "title": t, "const": v }))
        .collect();
    json!({ "title": title, "description": description, "oneOf": one_of })
}

pub(crate) fn array(items: Value, description: &str) -> Value {
    json!({ "type": "array", "items": items, "description": description })
}

pub(crate) fn fixed_array(items: Value, len: usize, description: &str) -> Value {
    json!({
        "type": "array", "items": items, "minItems": len, "maxItems": len,
        "description": description
    })
}

/// An object; `required` lists the fields always present.
pub(crate) fn object(
    title: &str,
    description: &str,
    properties: Vec<(&str, Value)>,
    required: &[&str],
) -> Value {
    let mut props = Map::new();
    for (k, v) in properties {
        props.insert(k.to_string(), v);
    }
    let mut o = Map::new();
    if !title.is_empty() {
        o.insert("title".into(), json!(title));
    }
    o.insert("description".into(), json!(description));
    o.insert("type".into(), json!("object"));
    o.insert("properties".into(), Value::Object(props));
    o.insert("required".into(), json!(required));
    Value::Object(o)
}

/// `{x, y, z}` numbers (also Foxglove's `foxglove.Vector3` and `foxglove.Point3`).
pub(crate) fn vec3(title: &str, description: &str) -> Value {
    object(
        title,
        description,
        vec![("x", number("x")), ("y", number("y")), ("z", number("z"))],
        &["x", "y", "z"],
    )
}

/// `{x, y, z, w}` quaternion (Foxglove's `foxglove.Quaternion`).
pub(crate) fn quaternion(description: &str) -> Value {
    object(
        "foxglove.Quaternion",
        description,
        vec![
            ("x", number("x value")),
            ("y", number("y value")),
            ("z", number("z value")),
            ("w", number("w value")),
        ],
        &["x", "y", "z", "w"],
    )
}

/// Foxglove's `time`: seconds and nanoseconds.
pub(crate) fn time(description: &str) -> Value {
    json!({
        "type": "object", "title": "time", "description": description,
        "properties": {
            "sec": { "type": "integer", "minimum": 0 },
            "nsec": { "type": "integer", "minimum": 0, "maximum": 999_999_999 }
        },
        "required": ["sec", "nsec"]
    })
}

/// The keywords of the subset above.
const SUBSET_KEYWORDS: [&str; 14] = [
    "type",
    "title",
    "description",
    "properties",
    "required",
    "items",
    "minItems",
    "maxItems",
    "minimum",
    "maximum",
    "enum",
    "oneOf",
    "const",
    "format",
];

/// Holds a schema to the subset above: only its keywords; every schema has one `type` (a
/// string, no union), or is an integer enumeration (`oneOf` of integer `const`s); objects have
/// `properties` and `required` names only fields they describe; arrays have `items`; `enum`
/// values have the schema's type; `format` is only `double` on a number. Returns the first
/// departure as a path and a reason.
pub fn check_dialect(schema: &Value) -> Result<(), String> {
    dialect(schema, "")
}

fn dialect(schema: &Value, at: &str) -> Result<(), String> {
    let fail = |why: String| Err(format!("{}: {why}", if at.is_empty() { "/" } else { at }));
    let Some(o) = schema.as_object() else {
        return fail(format!("schema {schema} is not an object"));
    };
    if let Some(k) = o.keys().find(|k| !SUBSET_KEYWORDS.contains(&k.as_str())) {
        return fail(format!("keyword `{k}` is outside the subset"));
    }
    if let Some(one_of) = o.get("oneOf") {
        let ok = one_of.as_array().is_some_and(|alts| {
            !alts.is_empty()
                && alts.iter().all(|a| {
                    a.get("const").is_some_and(|c| c.is_i64() || c.is_u64())
                        && a.as_object().is_some_and(|a| {
                            a.keys()
                                .all(|k| ["const", "title", "description"].contains(&k.as_str()))
                        })
                })
        });
        return if ok && !o.contains_key("type") {
            Ok(())
        } else {
            fail("`oneOf` is only an integer enumeration of titled constants".into())
        };
    }
    let Some(ty) = o.get("type").and_then(Value::as_str) else {
        return fail(format!("no single type: {:?}", o.get("type")));
    };
    if let Some(f) = o.get("format") {
        if !(ty == "number" && f == "double") {
            return fail(format!("format {f} on {ty}"));
        }
    }
    if let Some(values) = o.get("enum") {
        let same_type = |v: &Value| match ty {
            "string" => v.is_string(),
            "integer" => v.is_i64() || v.is_u64(),
            "number" => v.is_number(),
            _ => false,
        };
        if !values
            .as_array()
            .is_some_and(|v| !v.is_empty() && v.iter().all(same_type))
        {
            return fail(format!("enum {values} is not a list of {ty} values"));
        }
    }
    match ty {
        "object" => {
            let Some(props) = o.get("properties").and_then(Value::as_object) else {
                return fail("object without `properties`".into());
            };
            let required = o.get("required").and_then(Value::as_array);
            for r in required.into_iter().flatten() {
                match r.as_str() {
                    Some(name) if props.contains_key(name) => {}
                    _ => return fail(format!("required {r} is not a property")),
                }
            }
            for (k, sub) in props {
                dialect(sub, &format!("{at}/{k}"))?;
            }
            Ok(())
        }
        "array" => match o.get("items") {
            Some(items) => dialect(items, &format!("{at}/items")),
            None => fail("array without `items`".into()),
        },
        "number" | "integer" | "string" | "boolean" => Ok(()),
        _ => fail(format!("type `{ty}` is outside the subset")),
    }
}

/// Checks `value` against `schema` (the subset above): types, required fields, no field the
/// schema does not describe, array items and lengths, enumerations. Returns the first mismatch
/// as a JSON-pointer-like path and a reason.
pub fn check_against_schema(value: &Value, schema: &Value) -> Result<(), String> {
    check(value, schema, "")
}

fn check(value: &Value, schema: &Value, at: &str) -> Result<(), String> {
    let fail = |why: String| Err(format!("{}: {why}", if at.is_empty() { "/" } else { at }));
    if let Some(one_of) = schema.get("oneOf").and_then(Value::as_array) {
        let ok = one_of.iter().any(|alt| alt.get("const") == Some(value));
        return if ok {
            Ok(())
        } else {
            fail(format!("{value} is none of the enumerated constants"))
        };
    }
    if let Some(allowed) = schema.get("enum").and_then(Value::as_array) {
        if !allowed.contains(value) {
            return fail(format!("{value} is not one of {allowed:?}"));
        }
    }
    let Some(ty) = schema.get("type").and_then(Value::as_str) else {
        return fail("schema has no type".into());
    };
    match (ty, value) {
        ("object", Value::Object(fields)) => {
            let props = schema.get("properties").and_then(Value::as_object);
            let Some(props) = props else {
                return Ok(()); // a free-form object
            };
            for req in schema
                .get("required")
                .and_then(Value::as_array)
                .into_iter()
                .flatten()
                .filter_map(Value::as_str)
            {
                if !fields.contains_key(req) {
                    return fail(format!("required field `{req}` is missing"));
                }
            }
            for (k, v) in fields {
                let Some(sub) = props.get(k) else {
                    return fail(format!("field `{k}` is not in the schema"));
                };
                check(v, sub, &format!("{at}/{k}"))?;
            }
            Ok(())
        }
        ("array", Value::Array(items)) => {
            let min = schema.get("minItems").and_then(Value::as_u64);
            let max = schema.get("maxItems").and_then(Value::as_u64);
            let n = items.len() as u64;
            if min.is_some_and(|m| n < m) || max.is_some_and(|m| n > m) {
                return fail(format!("array of {n} items, schema says {min:?}..{max:?}"));
            }
            match schema.get("items") {
                Some(item_schema) => {
                    for (i, v) in items.iter().enumerate() {
                        check(v, item_schema, &format!("{at}/{i}"))?;
                    }
                    Ok(())
                }
                None => Ok(()),
            }
        }
        ("number", Value::Number(_)) => Ok(()),
        ("integer", Value::Number(n)) if n.is_i64() || n.is_u64() => {
            let min = schema.get("minimum").and_then(Value::as_f64);
            match (min, n.as_f64()) {
                (Some(m), Some(x)) if x < m => fail(format!("{x} is below the minimum {m}")),
                _ => Ok(()),
            }
        }
        ("string", Value::String(_)) | ("boolean", Value::Bool(_)) => Ok(()),
        _ => fail(format!("expected {ty}, found {value}")),
    }
}

/// Test helper: a record serializes to JSON its own schema accepts.
#[cfg(test)]
pub(crate) fn assert_holds_to_schema<M: super::LogSchema>(m: &M) {
    let v = serde_json::to_value(m).unwrap();
    check_against_schema(&v, &M::json_schema())
        .unwrap_or_else(|e| panic!("{}: {e}\n{v}", M::SCHEMA_NAME));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checker_catches_missing_unknown_and_mistyped_fields() {
        let s = vec3("", "a vector");
        assert!(check_against_schema(&json!({"x": 1, "y": 2.5, "z": -3}), &s).is_ok());
        assert!(check_against_schema(&json!({"x": 1, "y": 2}), &s)
            .unwrap_err()
            .contains("`z` is missing"));
        assert!(
            check_against_schema(&json!({"x": 1, "y": 2, "z": 3, "w": 4}), &s)
                .unwrap_err()
                .contains("`w` is not in the schema")
        );
        assert!(check_against_schema(&json!({"x": "1", "y": 2, "z": 3}), &s)
            .unwrap_err()
            .starts_with("/x"));
        let level = integer_enum("L", "level", &[("A", 1), ("B", 2)]);
        assert!(check_against_schema(&json!(2), &level).is_ok());
        assert!(check_against_schema(&json!(3), &level).is_err());
    }

    #[test]
    fn the_dialect_check_refuses_refs_unions_and_nulls() {
        assert!(check_dialect(&vec3("", "a vector")).is_ok());
        assert!(check_dialect(&integer_enum("L", "level", &[("A", 1)])).is_ok());
        let refused = [
            json!({"$ref": "#/$defs/Vec3"}),
            json!({"type": ["number", "null"]}),
            json!({"anyOf": [{"type": "number"}, {"type": "null"}]}),
            json!({"type": "object", "properties": {}, "required": ["x"]}),
            json!({"type": "array"}),
            json!({"type": "integer", "format": "uint32"}),
            json!({"type": "string", "enum": [1]}),
            json!({"oneOf": [{"const": "a"}]}),
        ];
        for s in refused {
            assert!(check_dialect(&s).is_err(), "{s}");
        }
    }

    /// A derived schema is in the subset: an option is its inner type and not required, a
    /// `#[serde(default)]` field is required (it is always written), nested structs are
    /// inlined with their field's doc comment, documented unit variants are a string `enum`
    /// without the read-side catch-all, and nothing carries a `format`.
    #[test]
    fn derived_schemas_are_in_the_subset() {
        #[derive(Serialize, JsonSchema)]
        #[serde(rename_all = "snake_case")]
        enum Kind {
            /// The first.
            First,
            Second,
            /// Read side only.
            #[schemars(skip)]
            #[allow(dead_code)]
            Other,
        }
        /// A test record.
        #[derive(Serialize, JsonSchema)]
        struct Rec {
            /// A count.
            n: u32,
            /// A value.
            #[serde(skip_serializing_if = "Option::is_none")]
            x: Option<f64>,
            /// Where.
            #[serde(skip_serializing_if = "Option::is_none")]
            at: Option<super::super::records::Vec3>,
            #[serde(default)]
            note: String,
            kind: Kind,
        }
        let s = derived::<Rec>("test.Rec");
        check_dialect(&s).unwrap_or_else(|e| panic!("{e}\n{s:#}"));
        assert_eq!(s["title"], "test.Rec");
        assert_eq!(s["description"], "A test record.");
        assert_eq!(s["required"], json!(["n", "note", "kind"]));
        assert_eq!(
            s["properties"]["n"],
            json!({"type": "integer", "minimum": 0, "description": "A count."})
        );
        assert_eq!(
            s["properties"]["x"],
            json!({"type": "number", "description": "A value."})
        );
        let at = &s["properties"]["at"];
        assert_eq!(
            (&at["type"], &at["description"]),
            (&json!("object"), &json!("Where."))
        );
        assert_eq!(at["required"], json!(["x", "y", "z"]));
        assert_eq!(s["properties"]["kind"]["enum"], json!(["second", "first"]));
        let full = Rec {
            n: 1,
            x: Some(0.5),
            at: Some(super::super::records::Vec3::new(1.0, 2.0, 3.0)),
            note: String::new(),
            kind: Kind::Second,
        };
        let empty = Rec {
            n: 0,
            x: None,
            at: None,
            note: "a note".into(),
            kind: Kind::First,
        };
        for r in [full, empty] {
            check_against_schema(&serde_json::to_value(&r).unwrap(), &s).unwrap();
        }
    }
}
