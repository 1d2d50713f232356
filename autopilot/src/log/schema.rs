//! JSON Schema for the log's messages: the [`LogSchema`] trait every record implements, small
//! builders for the schemas (written by hand, draft 2020-12 subset), the per-process cache of each
//! record's MCAP schema ([`prepared_schema`]: the JSON text or the protobuf descriptor set, which
//! the recorder and [`super::topics::prepare_schemas`] share), and a checker that tests use to
//! hold each record's serialized JSON to its schema.
//!
//! The subset is what Foxglove's and PlotJuggler's JSON-Schema readers understand: `object` with
//! `properties` (no `$ref`, no type unions), `array` with `items`, `number`, `integer`, `string`,
//! `boolean`, and integer enumerations as `oneOf` of `const` (Foxglove's own style). Optional
//! fields are left out of `required` and omitted from the message when absent (never `null`).

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex, OnceLock};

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

/// A string from a closed set.
pub(crate) fn string_enum(description: &str, values: &[&str]) -> Value {
    json!({ "type": "string", "enum": values, "description": description })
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
}
