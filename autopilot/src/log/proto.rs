//! Protobuf for the log's high-rate records (`message_encoding = "protobuf"`): the message type
//! derived from the record's JSON Schema (one source for both encodings), a serde serializer
//! that writes the wire format straight into the chunk, the schema as the binary
//! `FileDescriptorSet` that Foxglove, PlotJuggler and `mcap-protobuf-support` read, and the way
//! back for the review: a `FileDescriptorSet` parsed into the same [`MessagePlan`], and a
//! message decoded into the JSON value the record deserializes from.
//!
//! Why: a JSON record spends most of its bytes on field names and digits; the same record in
//! protobuf is about a third of the bytes, so both the formatting and the zstd work per frame
//! shrink (see `sitl-bench --log-compare` in BENCHMARKS.md).
//!
//! The mapping (proto2, so an absent optional field stays absent and every reader checks the
//! required ones):
//! * an object is a message; a nested object is a nested message type named after its field
//!   in CamelCase (`pos_ned_m` -> `PosNedM`); field numbers follow the property names in
//!   alphabetical order, from 1; the schema's `required` fields are `required`, others
//!   `optional`;
//! * `number` is `float` (7 significant digits, more than any record keeps), or `double` with
//!   `"format": "double"` (latitude and longitude); `integer` is `uint64` with `minimum: 0`,
//!   else `sint64`; an integer enumeration (`oneOf` of constants) is `uint64` (or `sint64`
//!   with a negative constant); `boolean` is `bool`; `string` is `string`;
//! * an array is a `repeated` field of its items (packed for numbers).

use std::collections::BTreeMap;
use std::fmt;

use serde::ser::{self, Impossible, Serialize};
use serde_json::{Map, Value};

/// A scalar field type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scalar {
    Float,
    Double,
    UInt64,
    SInt64,
    Bool,
    String,
}

impl Scalar {
    /// `FieldDescriptorProto.Type`.
    fn descriptor_type(self) -> u64 {
        match self {
            Self::Double => 1,
            Self::Float => 2,
            Self::UInt64 => 4,
            Self::Bool => 8,
            Self::String => 9,
            Self::SInt64 => 18,
        }
    }

    fn from_descriptor_type(t: u64) -> Option<Self> {
        Some(match t {
            1 => Self::Double,
            2 => Self::Float,
            4 => Self::UInt64,
            8 => Self::Bool,
            9 => Self::String,
            18 => Self::SInt64,
            _ => return None,
        })
    }

    fn wire_type(self) -> u8 {
        match self {
            Self::Float => FIXED32,
            Self::Double => FIXED64,
            Self::UInt64 | Self::SInt64 | Self::Bool => VARINT,
            Self::String => LEN,
        }
    }

    fn packable(self) -> bool {
        self != Self::String
    }
}

/// What a field holds.
#[derive(Debug, Clone, PartialEq)]
pub enum FieldType {
    Scalar(Scalar),
    Message(Box<MessagePlan>),
}

/// One field of a message.
#[derive(Debug, Clone, PartialEq)]
pub struct Field {
    pub name: String,
    pub number: u32,
    pub ty: FieldType,
    pub repeated: bool,
    pub required: bool,
}

/// A message type: what the serializer writes and the decoder reads.
#[derive(Debug, Clone, PartialEq)]
pub struct MessagePlan {
    /// Fully qualified, e.g. `autopilot.ImuBatch` or `autopilot.ImuBatch.AccelFrdMps2`.
    pub full_name: String,
    /// In field-number order.
    pub fields: Vec<Field>,
}

const VARINT: u8 = 0;
const FIXED64: u8 = 1;
const LEN: u8 = 2;
const FIXED32: u8 = 5;

/// Nesting deeper than this is refused (a damaged or hostile descriptor, or a cycle).
const MAX_DEPTH: usize = 16;

/// Why a schema, a message or a descriptor could not be converted.
#[derive(Debug, Clone, PartialEq)]
pub struct ProtoError(pub String);

impl fmt::Display for ProtoError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for ProtoError {}

impl ser::Error for ProtoError {
    fn custom<T: fmt::Display>(msg: T) -> Self {
        Self(msg.to_string())
    }
}

fn err<T>(msg: impl Into<String>) -> Result<T, ProtoError> {
    Err(ProtoError(msg.into()))
}

fn camel(name: &str) -> String {
    name.split('_')
        .filter(|p| !p.is_empty())
        .map(|p| {
            let mut c = p.chars();
            c.next()
                .map(|f| f.to_ascii_uppercase().to_string() + c.as_str())
                .unwrap_or_default()
        })
        .collect()
}

// ---------------------------------------------------------------------------------------------
// JSON Schema -> plan

impl MessagePlan {
    /// The message type of a record whose JSON Schema is `schema` (an object), named
    /// `full_name` (`package.Message`).
    pub fn from_json_schema(full_name: &str, schema: &Value) -> Result<Self, ProtoError> {
        Self::object(full_name, schema, 0)
    }

    fn object(full_name: &str, schema: &Value, depth: usize) -> Result<Self, ProtoError> {
        if depth > MAX_DEPTH {
            return err(format!("{full_name}: nested too deep"));
        }
        let Some(props) = schema.get("properties").and_then(Value::as_object) else {
            return err(format!("{full_name}: an object without properties"));
        };
        let required: Vec<&str> = schema
            .get("required")
            .and_then(Value::as_array)
            .into_iter()
            .flatten()
            .filter_map(Value::as_str)
            .collect();
        let mut names: Vec<&String> = props.keys().collect();
        names.sort();
        let mut fields = Vec::with_capacity(names.len());
        for (i, name) in names.into_iter().enumerate() {
            let mut sub = &props[name];
            let repeated = sub.get("type").and_then(Value::as_str) == Some("array");
            if repeated {
                sub = match sub.get("items") {
                    Some(items) => items,
                    None => return err(format!("{full_name}.{name}: an array without items")),
                };
            }
            let ty = Self::field_type(&format!("{full_name}.{}", camel(name)), sub, depth)
                .map_err(|e| ProtoError(format!("{full_name}.{name}: {e}")))?;
            fields.push(Field {
                name: name.clone(),
                number: i as u32 + 1,
                ty,
                repeated,
                required: !repeated && required.contains(&name.as_str()),
            });
        }
        Ok(Self {
            full_name: full_name.to_string(),
            fields,
        })
    }

    fn field_type(nested_name: &str, s: &Value, depth: usize) -> Result<FieldType, ProtoError> {
        if let Some(one_of) = s.get("oneOf").and_then(Value::as_array) {
            let negative = one_of.iter().any(|c| {
                c.get("const")
                    .and_then(Value::as_i64)
                    .is_some_and(|v| v < 0)
            });
            return Ok(FieldType::Scalar(if negative {
                Scalar::SInt64
            } else {
                Scalar::UInt64
            }));
        }
        let scalar = match s.get("type").and_then(Value::as_str) {
            Some("number") if s.get("format").and_then(Value::as_str) == Some("double") => {
                Scalar::Double
            }
            Some("number") => Scalar::Float,
            Some("integer") => {
                if s.get("minimum")
                    .and_then(Value::as_f64)
                    .is_some_and(|m| m >= 0.0)
                {
                    Scalar::UInt64
                } else {
                    Scalar::SInt64
                }
            }
            Some("boolean") => Scalar::Bool,
            Some("string") => Scalar::String,
            Some("object") => {
                let plan = Self::object(nested_name, s, depth + 1)?;
                return Ok(FieldType::Message(Box::new(plan)));
            }
            Some("array") => return err("arrays of arrays have no protobuf form"),
            other => return err(format!("type {other:?} has no protobuf form")),
        };
        Ok(FieldType::Scalar(scalar))
    }

    /// The field called `name` (length and first byte compared first: the serializer looks a
    /// field up by name for every value it writes).
    pub fn field(&self, name: &str) -> Option<&Field> {
        let (len, first) = (name.len(), name.as_bytes().first());
        self.fields
            .iter()
            .find(|f| f.name.len() == len && f.name.as_bytes().first() == first && f.name == name)
    }

    fn field_by_number(&self, number: u32) -> Option<&Field> {
        // Numbers are 1..=n in order (both from a JSON Schema and, usually, from a descriptor).
        match self.fields.get((number as usize).wrapping_sub(1)) {
            Some(f) if f.number == number => Some(f),
            _ => self.fields.iter().find(|f| f.number == number),
        }
    }

    fn simple_name(&self) -> &str {
        self.full_name.rsplit('.').next().unwrap_or(&self.full_name)
    }

    fn package(&self) -> &str {
        self.full_name
            .rsplit_once('.')
            .map_or("", |(package, _)| package)
    }
}

// ---------------------------------------------------------------------------------------------
// Wire format helpers

fn put_varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

fn put_tag(out: &mut Vec<u8>, number: u32, wire: u8) {
    put_varint(out, (u64::from(number) << 3) | u64::from(wire));
}

fn zigzag(v: i64) -> u64 {
    ((v << 1) ^ (v >> 63)) as u64
}

fn unzigzag(v: u64) -> i64 {
    ((v >> 1) as i64) ^ -((v & 1) as i64)
}

/// Starts a length-delimited value: a one-byte length placeholder; returns where the value
/// starts, for [`end_len`].
fn begin_len(out: &mut Vec<u8>) -> usize {
    out.push(0);
    out.len()
}

/// Writes the length of the value begun at `start` (moving it when the length needs more
/// than one byte).
fn end_len(out: &mut Vec<u8>, start: usize) {
    let len = out.len() - start;
    if len < 0x80 {
        out[start - 1] = len as u8;
    } else {
        let mut v = Vec::with_capacity(4);
        put_varint(&mut v, len as u64);
        out.splice(start - 1..start, v);
    }
}

fn put_str_field(out: &mut Vec<u8>, number: u32, s: &str) {
    put_tag(out, number, LEN);
    put_varint(out, s.len() as u64);
    out.extend_from_slice(s.as_bytes());
}

fn put_varint_field(out: &mut Vec<u8>, number: u32, v: u64) {
    put_tag(out, number, VARINT);
    put_varint(out, v);
}

/// A number's raw value (no tag) as `scalar`.
fn put_number(out: &mut Vec<u8>, scalar: Scalar, v: Number) -> Result<(), ProtoError> {
    match (scalar, v) {
        (Scalar::Float, n) => out.extend_from_slice(&n.as_f32().to_le_bytes()),
        (Scalar::Double, n) => out.extend_from_slice(&n.as_f64().to_le_bytes()),
        (Scalar::UInt64, Number::U(u)) => put_varint(out, u),
        (Scalar::UInt64, Number::I(i)) if i >= 0 => put_varint(out, i as u64),
        (Scalar::SInt64, Number::I(i)) => put_varint(out, zigzag(i)),
        (Scalar::SInt64, Number::U(u)) if u <= i64::MAX as u64 => put_varint(out, zigzag(u as i64)),
        (Scalar::Bool, Number::B(b)) => out.push(u8::from(b)),
        (s, n) => return err(format!("{n:?} does not fit a {s:?} field")),
    }
    Ok(())
}

#[derive(Debug, Clone, Copy)]
enum Number {
    F32(f32),
    F64(f64),
    U(u64),
    I(i64),
    B(bool),
}

impl Number {
    fn as_f32(self) -> f32 {
        match self {
            Self::F32(x) => x,
            other => other.as_f64() as f32,
        }
    }

    fn as_f64(self) -> f64 {
        match self {
            Self::F32(x) => f64::from(x),
            Self::F64(x) => x,
            Self::U(u) => u as f64,
            Self::I(i) => i as f64,
            Self::B(b) => f64::from(u8::from(b)),
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Serializer: a record -> the wire format

/// Appends `message` to `out` as the protobuf message `plan` (no length prefix: the MCAP
/// message record carries the length).
pub fn encode<M: Serialize + ?Sized>(
    message: &M,
    plan: &MessagePlan,
    out: &mut Vec<u8>,
) -> Result<(), ProtoError> {
    message.serialize(MessageSerializer { out, plan })
}

struct MessageSerializer<'a> {
    out: &'a mut Vec<u8>,
    plan: &'a MessagePlan,
}

struct FieldSerializer<'a> {
    out: &'a mut Vec<u8>,
    field: &'a Field,
}

/// One element of a packed repeated field: the raw value.
struct ElementSerializer<'a> {
    out: &'a mut Vec<u8>,
    scalar: Scalar,
}

/// Fields of a message (`start`: where its length goes, for a nested one).
#[derive(Debug)]
pub struct Fields<'a> {
    out: &'a mut Vec<u8>,
    plan: &'a MessagePlan,
    start: Option<usize>,
}

/// Elements of a repeated field.
#[derive(Debug)]
pub enum Elements<'a> {
    Packed {
        out: &'a mut Vec<u8>,
        scalar: Scalar,
        start: usize,
    },
    Messages {
        out: &'a mut Vec<u8>,
        number: u32,
        plan: &'a MessagePlan,
    },
}

macro_rules! refuse {
    ($($method:ident($($arg:ty),*) -> $ret:ty;)*) => {
        $(fn $method(self, $(_: $arg),*) -> Result<$ret, ProtoError> {
            err(concat!("no protobuf form for ", stringify!($method)))
        })*
    };
}

/// What every serializer here has: no value of its own (it writes into its buffer), a
/// [`ProtoError`] for what does not fit, and no protobuf form for chars, bytes, units, maps
/// and the compound kinds of enums and tuple structs.
macro_rules! refuse_compound {
    () => {
        type Ok = ();
        type Error = ProtoError;
        type SerializeTupleStruct = Impossible<(), ProtoError>;
        type SerializeTupleVariant = Impossible<(), ProtoError>;
        type SerializeMap = Impossible<(), ProtoError>;
        type SerializeStructVariant = Impossible<(), ProtoError>;
        refuse! {
            serialize_char(char) -> ();
            serialize_bytes(&[u8]) -> ();
            serialize_unit() -> ();
            serialize_unit_struct(&'static str) -> ();
            serialize_tuple_struct(&'static str, usize) -> Self::SerializeTupleStruct;
            serialize_tuple_variant(&'static str, u32, &'static str, usize)
                -> Self::SerializeTupleVariant;
            serialize_map(Option<usize>) -> Self::SerializeMap;
            serialize_struct_variant(&'static str, u32, &'static str, usize)
                -> Self::SerializeStructVariant;
        }
        fn serialize_newtype_variant<T: Serialize + ?Sized>(
            self,
            _: &'static str,
            _: u32,
            _: &'static str,
            _: &T,
        ) -> Result<(), ProtoError> {
            err("no protobuf form for a newtype variant")
        }
    };
}

/// What a message (a struct) and a packed element (a number) are not: a string, an absent
/// value, an enum's name or a sequence.
macro_rules! no_strings_or_sequences {
    () => {
        type SerializeSeq = Impossible<(), ProtoError>;
        type SerializeTuple = Impossible<(), ProtoError>;
        refuse! {
            serialize_str(&str) -> ();
            serialize_none() -> ();
            serialize_unit_variant(&'static str, u32, &'static str) -> ();
            serialize_seq(Option<usize>) -> Self::SerializeSeq;
            serialize_tuple(usize) -> Self::SerializeTuple;
        }
    };
}

/// The numeric serializer methods, each handing a [`Number`] to `$put`: one line per
/// [`Number`] variant, with the methods whose values it holds.
macro_rules! numbers {
    ($put:ident) => {
        numbers! {
            $put:
            B(serialize_bool: bool),
            I(serialize_i8: i8, serialize_i16: i16, serialize_i32: i32, serialize_i64: i64),
            U(serialize_u8: u8, serialize_u16: u16, serialize_u32: u32, serialize_u64: u64),
            F32(serialize_f32: f32),
            F64(serialize_f64: f64),
        }
    };
    ($put:ident: $($variant:ident($($method:ident: $ty:ty),*),)*) => {
        $($(fn $method(self, v: $ty) -> Result<(), ProtoError> {
            self.$put(Number::$variant(v.into()))
        })*)*
    };
}

/// `Some(v)` and a newtype struct around `v` serialize as `v`.
macro_rules! transparent {
    () => {
        fn serialize_some<T: Serialize + ?Sized>(self, v: &T) -> Result<(), ProtoError> {
            v.serialize(self)
        }
        fn serialize_newtype_struct<T: Serialize + ?Sized>(
            self,
            _: &'static str,
            v: &T,
        ) -> Result<(), ProtoError> {
            v.serialize(self)
        }
    };
}

impl<'a> MessageSerializer<'a> {
    fn not_a_message(self, _: Number) -> Result<(), ProtoError> {
        err(format!(
            "{}: a message must be a struct",
            self.plan.full_name
        ))
    }
}

impl<'a> ser::Serializer for MessageSerializer<'a> {
    type SerializeStruct = Fields<'a>;
    refuse_compound!();
    numbers!(not_a_message);
    no_strings_or_sequences!();
    transparent!();
    fn serialize_struct(self, _: &'static str, _: usize) -> Result<Fields<'a>, ProtoError> {
        Ok(Fields {
            out: self.out,
            plan: self.plan,
            start: None,
        })
    }
}

impl ser::SerializeStruct for Fields<'_> {
    type Ok = ();
    type Error = ProtoError;
    fn serialize_field<T: Serialize + ?Sized>(
        &mut self,
        key: &'static str,
        value: &T,
    ) -> Result<(), ProtoError> {
        let Some(field) = self.plan.field(key) else {
            return err(format!("{}: no field `{key}`", self.plan.full_name));
        };
        value
            .serialize(FieldSerializer {
                out: self.out,
                field,
            })
            .map_err(|e| ProtoError(format!("{}.{key}: {e}", self.plan.full_name)))
    }
    fn end(self) -> Result<(), ProtoError> {
        if let Some(start) = self.start {
            end_len(self.out, start);
        }
        Ok(())
    }
}

impl FieldSerializer<'_> {
    fn scalar(&self) -> Result<Scalar, ProtoError> {
        match (&self.field.ty, self.field.repeated) {
            (FieldType::Scalar(s), false) => Ok(*s),
            (_, true) => err("a repeated field needs a sequence"),
            (FieldType::Message(_), false) => err("a message field needs a struct"),
        }
    }

    fn put(self, n: Number) -> Result<(), ProtoError> {
        let scalar = self.scalar()?;
        put_tag(self.out, self.field.number, scalar.wire_type());
        put_number(self.out, scalar, n)
    }
}

impl<'a> ser::Serializer for FieldSerializer<'a> {
    type SerializeSeq = Elements<'a>;
    type SerializeTuple = Elements<'a>;
    type SerializeStruct = Fields<'a>;
    refuse_compound!();
    numbers!(put);
    fn serialize_str(self, v: &str) -> Result<(), ProtoError> {
        match self.scalar()? {
            Scalar::String => {
                put_str_field(self.out, self.field.number, v);
                Ok(())
            }
            s => err(format!("a string does not fit a {s:?} field")),
        }
    }
    fn serialize_unit_variant(
        self,
        _: &'static str,
        _: u32,
        variant: &'static str,
    ) -> Result<(), ProtoError> {
        self.serialize_str(variant)
    }
    fn serialize_none(self) -> Result<(), ProtoError> {
        Ok(())
    }
    transparent!();
    fn serialize_seq(self, _: Option<usize>) -> Result<Elements<'a>, ProtoError> {
        if !self.field.repeated {
            return err("a sequence needs a repeated field");
        }
        let number = self.field.number;
        Ok(match &self.field.ty {
            FieldType::Scalar(s) if s.packable() => {
                put_tag(self.out, number, LEN);
                let start = begin_len(self.out);
                Elements::Packed {
                    out: self.out,
                    scalar: *s,
                    start,
                }
            }
            FieldType::Scalar(_) => return err("repeated strings are not supported"),
            FieldType::Message(plan) => Elements::Messages {
                out: self.out,
                number,
                plan,
            },
        })
    }
    fn serialize_tuple(self, len: usize) -> Result<Elements<'a>, ProtoError> {
        self.serialize_seq(Some(len))
    }
    fn serialize_struct(self, _: &'static str, _: usize) -> Result<Fields<'a>, ProtoError> {
        match (&self.field.ty, self.field.repeated) {
            (FieldType::Message(plan), false) => {
                put_tag(self.out, self.field.number, LEN);
                let start = begin_len(self.out);
                Ok(Fields {
                    out: self.out,
                    plan,
                    start: Some(start),
                })
            }
            _ => err("a struct needs a (non-repeated) message field"),
        }
    }
}

impl Elements<'_> {
    fn element<T: Serialize + ?Sized>(&mut self, value: &T) -> Result<(), ProtoError> {
        match self {
            Self::Packed { out, scalar, .. } => value.serialize(ElementSerializer {
                out,
                scalar: *scalar,
            }),
            Self::Messages { out, number, plan } => {
                put_tag(out, *number, LEN);
                let start = begin_len(out);
                value.serialize(MessageSerializer { out, plan })?;
                end_len(out, start);
                Ok(())
            }
        }
    }

    fn finish(self) -> Result<(), ProtoError> {
        if let Self::Packed { out, start, .. } = self {
            end_len(out, start);
        }
        Ok(())
    }
}

/// A sequence and a tuple (a fixed-size array) both fill a repeated field.
macro_rules! elements_serialize {
    ($($serialize:ident),*) => {
        $(impl ser::$serialize for Elements<'_> {
            type Ok = ();
            type Error = ProtoError;
            fn serialize_element<T: Serialize + ?Sized>(
                &mut self,
                value: &T,
            ) -> Result<(), ProtoError> {
                self.element(value)
            }
            fn end(self) -> Result<(), ProtoError> {
                self.finish()
            }
        })*
    };
}

elements_serialize!(SerializeSeq, SerializeTuple);

impl ElementSerializer<'_> {
    fn put(self, n: Number) -> Result<(), ProtoError> {
        put_number(self.out, self.scalar, n)
    }
}

impl ser::Serializer for ElementSerializer<'_> {
    type SerializeStruct = Impossible<(), ProtoError>;
    refuse_compound!();
    numbers!(put);
    no_strings_or_sequences!();
    refuse! {
        serialize_struct(&'static str, usize) -> Self::SerializeStruct;
    }
    transparent!();
}

// ---------------------------------------------------------------------------------------------
// Reading: the wire format

struct Reader<'a> {
    data: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn new(data: &'a [u8]) -> Self {
        Self { data, at: 0 }
    }

    fn done(&self) -> bool {
        self.at >= self.data.len()
    }

    fn varint(&mut self) -> Result<u64, ProtoError> {
        let mut v = 0u64;
        for shift in (0..70).step_by(7) {
            let Some(&b) = self.data.get(self.at) else {
                return err("truncated varint");
            };
            self.at += 1;
            if shift == 63 && b > 1 {
                return err("varint overflows 64 bits");
            }
            v |= u64::from(b & 0x7f) << shift;
            if b < 0x80 {
                return Ok(v);
            }
        }
        err("varint longer than 10 bytes")
    }

    fn bytes(&mut self, n: usize) -> Result<&'a [u8], ProtoError> {
        let end = self.at.checked_add(n).filter(|&e| e <= self.data.len());
        let Some(end) = end else {
            return err(format!("value of {n} bytes runs past the end"));
        };
        let b = &self.data[self.at..end];
        self.at = end;
        Ok(b)
    }

    fn len_delimited(&mut self) -> Result<&'a [u8], ProtoError> {
        let n = self.varint()?;
        self.bytes(usize::try_from(n).map_err(|_| ProtoError("length overflows".into()))?)
    }

    fn tag(&mut self) -> Result<(u32, u8), ProtoError> {
        let t = self.varint()?;
        let number =
            u32::try_from(t >> 3).map_err(|_| ProtoError("field number overflows".into()))?;
        if number == 0 {
            return err("field number 0");
        }
        Ok((number, (t & 7) as u8))
    }

    fn skip(&mut self, wire: u8) -> Result<(), ProtoError> {
        match wire {
            VARINT => self.varint().map(|_| ()),
            FIXED64 => self.bytes(8).map(|_| ()),
            LEN => self.len_delimited().map(|_| ()),
            FIXED32 => self.bytes(4).map(|_| ()),
            w => err(format!("unsupported wire type {w}")),
        }
    }

    fn scalar(&mut self, scalar: Scalar) -> Result<Value, ProtoError> {
        Ok(match scalar {
            Scalar::Float => {
                let b = self.bytes(4)?;
                let x = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
                Value::from(f64::from(x))
            }
            Scalar::Double => {
                let b = self.bytes(8)?;
                let mut a = [0u8; 8];
                a.copy_from_slice(b);
                Value::from(f64::from_le_bytes(a))
            }
            Scalar::UInt64 => Value::from(self.varint()?),
            Scalar::SInt64 => Value::from(unzigzag(self.varint()?)),
            Scalar::Bool => Value::from(self.varint()? != 0),
            Scalar::String => {
                let b = self.len_delimited()?;
                Value::from(
                    std::str::from_utf8(b).map_err(|_| ProtoError("string is not UTF-8".into()))?,
                )
            }
        })
    }
}

/// Decodes one message into the JSON value its record deserializes from: absent optional
/// fields stay absent, absent repeated fields are empty arrays, a missing required field is an
/// error, unknown fields are skipped.
pub fn decode(data: &[u8], plan: &MessagePlan) -> Result<Value, ProtoError> {
    decode_at(data, plan, 0)
}

fn decode_at(data: &[u8], plan: &MessagePlan, depth: usize) -> Result<Value, ProtoError> {
    if depth > MAX_DEPTH {
        return err("nested too deep");
    }
    let mut map = Map::new();
    let mut r = Reader::new(data);
    while !r.done() {
        let (number, wire) = r.tag()?;
        let Some(field) = plan.field_by_number(number) else {
            r.skip(wire)?;
            continue;
        };
        let one = |v: Value, map: &mut Map<String, Value>| {
            if field.repeated {
                match map
                    .entry(field.name.clone())
                    .or_insert_with(|| Value::Array(Vec::new()))
                {
                    Value::Array(a) => a.push(v),
                    _ => unreachable!("repeated fields hold arrays"),
                }
            } else {
                map.insert(field.name.clone(), v);
            }
        };
        match &field.ty {
            FieldType::Message(sub) if wire == LEN => {
                let v = decode_at(r.len_delimited()?, sub, depth + 1)?;
                one(v, &mut map);
            }
            FieldType::Scalar(s) if wire == s.wire_type() => {
                let v = r.scalar(*s)?;
                one(v, &mut map);
            }
            FieldType::Scalar(s) if field.repeated && wire == LEN && s.packable() => {
                let mut packed = Reader::new(r.len_delimited()?);
                while !packed.done() {
                    let v = packed.scalar(*s)?;
                    one(v, &mut map);
                }
                map.entry(field.name.clone())
                    .or_insert_with(|| Value::Array(Vec::new()));
            }
            _ => {
                return err(format!(
                    "{}.{}: wire type {wire} does not match the field",
                    plan.full_name, field.name
                ))
            }
        }
    }
    for f in &plan.fields {
        if f.repeated {
            map.entry(f.name.clone())
                .or_insert_with(|| Value::Array(Vec::new()));
        } else if f.required && !map.contains_key(&f.name) {
            return err(format!(
                "{}: required field `{}` is missing",
                plan.full_name, f.name
            ));
        }
    }
    Ok(Value::Object(map))
}

// ---------------------------------------------------------------------------------------------
// FileDescriptorSet (google/protobuf/descriptor.proto), written and read

/// `FieldDescriptorProto.Label`.
const LABEL_OPTIONAL: u64 = 1;
const LABEL_REQUIRED: u64 = 2;
const LABEL_REPEATED: u64 = 3;
const TYPE_MESSAGE: u64 = 11;

impl MessagePlan {
    /// The schema data of an MCAP channel with `encoding = "protobuf"`: a serialized
    /// `FileDescriptorSet` with one proto2 file that defines this message (and its nested
    /// types), in its package.
    pub fn file_descriptor_set(&self) -> Vec<u8> {
        let mut file = Vec::new();
        put_str_field(
            &mut file,
            1,
            &format!("{}.proto", self.full_name.replace('.', "/")),
        );
        if !self.package().is_empty() {
            put_str_field(&mut file, 2, self.package());
        }
        put_tag(&mut file, 4, LEN);
        let start = begin_len(&mut file);
        self.write_descriptor(&mut file);
        end_len(&mut file, start);
        put_str_field(&mut file, 12, "proto2");

        let mut set = Vec::new();
        put_tag(&mut set, 1, LEN);
        put_varint(&mut set, file.len() as u64);
        set.extend_from_slice(&file);
        set
    }

    /// A `DescriptorProto`: name 1, field 2, nested_type 3.
    fn write_descriptor(&self, out: &mut Vec<u8>) {
        put_str_field(out, 1, self.simple_name());
        for f in &self.fields {
            put_tag(out, 2, LEN);
            let start = begin_len(out);
            // FieldDescriptorProto: name 1, number 3, label 4, type 5, type_name 6, options 8.
            put_str_field(out, 1, &f.name);
            put_varint_field(out, 3, u64::from(f.number));
            let label = match (f.repeated, f.required) {
                (true, _) => LABEL_REPEATED,
                (false, true) => LABEL_REQUIRED,
                (false, false) => LABEL_OPTIONAL,
            };
            put_varint_field(out, 4, label);
            match &f.ty {
                FieldType::Scalar(s) => {
                    put_varint_field(out, 5, s.descriptor_type());
                    if f.repeated && s.packable() {
                        // FieldOptions { packed (2) = true }
                        put_tag(out, 8, LEN);
                        put_varint(out, 2);
                        put_varint_field(out, 2, 1);
                    }
                }
                FieldType::Message(m) => {
                    put_varint_field(out, 5, TYPE_MESSAGE);
                    put_str_field(out, 6, &format!(".{}", m.full_name));
                }
            }
            end_len(out, start);
        }
        for f in &self.fields {
            if let FieldType::Message(m) = &f.ty {
                put_tag(out, 3, LEN);
                let start = begin_len(out);
                m.write_descriptor(out);
                end_len(out, start);
            }
        }
    }

    /// The message `full_name` of a serialized `FileDescriptorSet` (an MCAP protobuf schema),
    /// with its field types resolved (also across the set's files).
    pub fn from_file_descriptor_set(data: &[u8], full_name: &str) -> Result<Self, ProtoError> {
        let mut messages = BTreeMap::new();
        let mut r = Reader::new(data);
        while !r.done() {
            let (number, wire) = r.tag()?;
            if number == 1 && wire == LEN {
                read_file(r.len_delimited()?, &mut messages)?;
            } else {
                r.skip(wire)?;
            }
        }
        resolve(&messages, full_name, 0)
    }
}

/// A field as a descriptor gives it, before its type name is resolved.
#[derive(Debug, Default)]
struct RawField {
    name: String,
    number: u32,
    label: u64,
    ty: u64,
    type_name: String,
}

/// A message as a descriptor gives it, its nested types still serialized.
#[derive(Debug, Default)]
struct RawMessage<'a> {
    name: String,
    fields: Vec<RawField>,
    nested: Vec<&'a [u8]>,
}

fn read_string(r: &mut Reader<'_>) -> Result<String, ProtoError> {
    let b = r.len_delimited()?;
    String::from_utf8(b.to_vec()).map_err(|_| ProtoError("name is not UTF-8".into()))
}

fn read_file(data: &[u8], out: &mut BTreeMap<String, Vec<RawField>>) -> Result<(), ProtoError> {
    let mut package = String::new();
    let mut bodies = Vec::new();
    let mut r = Reader::new(data);
    while !r.done() {
        match r.tag()? {
            (2, LEN) => package = read_string(&mut r)?,
            (4, LEN) => bodies.push(r.len_delimited()?),
            (_, wire) => r.skip(wire)?,
        }
    }
    for b in bodies {
        read_message(b, &package, out, 0)?;
    }
    Ok(())
}

fn read_message(
    data: &[u8],
    scope: &str,
    out: &mut BTreeMap<String, Vec<RawField>>,
    depth: usize,
) -> Result<(), ProtoError> {
    if depth > MAX_DEPTH {
        return err("descriptor nested too deep");
    }
    // DescriptorProto: name 1, field 2, nested_type 3.
    let mut m = RawMessage::default();
    let mut r = Reader::new(data);
    while !r.done() {
        match r.tag()? {
            (1, LEN) => m.name = read_string(&mut r)?,
            (2, LEN) => m.fields.push(read_field(r.len_delimited()?)?),
            (3, LEN) => m.nested.push(r.len_delimited()?),
            (_, wire) => r.skip(wire)?,
        }
    }
    let full = if scope.is_empty() {
        m.name
    } else {
        format!("{scope}.{}", m.name)
    };
    for n in m.nested {
        read_message(n, &full, out, depth + 1)?;
    }
    m.fields.sort_by_key(|f| f.number);
    out.insert(full, m.fields);
    Ok(())
}

/// A FieldDescriptorProto.
fn read_field(data: &[u8]) -> Result<RawField, ProtoError> {
    let mut f = RawField::default();
    let mut r = Reader::new(data);
    while !r.done() {
        match r.tag()? {
            (1, LEN) => f.name = read_string(&mut r)?,
            (3, VARINT) => {
                f.number = u32::try_from(r.varint()?)
                    .map_err(|_| ProtoError("field number overflows".into()))?
            }
            (4, VARINT) => f.label = r.varint()?,
            (5, VARINT) => f.ty = r.varint()?,
            (6, LEN) => f.type_name = read_string(&mut r)?,
            (_, wire) => r.skip(wire)?,
        }
    }
    Ok(f)
}

fn resolve(
    messages: &BTreeMap<String, Vec<RawField>>,
    full_name: &str,
    depth: usize,
) -> Result<MessagePlan, ProtoError> {
    if depth > MAX_DEPTH {
        return err(format!("{full_name}: nested too deep (a cycle?)"));
    }
    let Some(raw) = messages.get(full_name) else {
        return err(format!("the descriptor set has no message {full_name}"));
    };
    let mut fields = Vec::with_capacity(raw.len());
    for f in raw {
        let ty = if f.ty == TYPE_MESSAGE {
            let name = f.type_name.trim_start_matches('.');
            FieldType::Message(Box::new(resolve(messages, name, depth + 1)?))
        } else {
            match Scalar::from_descriptor_type(f.ty) {
                Some(s) => FieldType::Scalar(s),
                None => {
                    return err(format!(
                        "{full_name}.{}: field type {} is not one the log uses",
                        f.name, f.ty
                    ))
                }
            }
        };
        fields.push(Field {
            name: f.name.clone(),
            number: f.number,
            ty,
            repeated: f.label == LABEL_REPEATED,
            required: f.label == LABEL_REQUIRED,
        });
    }
    Ok(MessagePlan {
        full_name: full_name.to_string(),
        fields,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::{Deserialize, Serialize};
    use serde_json::json;

    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    struct Inner {
        x: f32,
        y: f64,
    }

    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    struct Outer {
        count: u32,
        offset: i64,
        ok: bool,
        label: String,
        at: Inner,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        maybe: Option<Inner>,
        values: Vec<f32>,
        items: Vec<Inner>,
        lat: f64,
    }

    fn schema() -> Value {
        let inner = json!({"type": "object", "properties": {
            "x": {"type": "number"}, "y": {"type": "number"}}, "required": ["x", "y"]});
        json!({"type": "object", "properties": {
            "count": {"type": "integer", "minimum": 0},
            "offset": {"type": "integer"},
            "ok": {"type": "boolean"},
            "label": {"type": "string"},
            "at": inner,
            "maybe": inner,
            "values": {"type": "array", "items": {"type": "number"}},
            "items": {"type": "array", "items": inner},
            "lat": {"type": "number", "format": "double"},
        }, "required": ["count", "ok", "at", "values"]})
    }

    fn sample() -> Outer {
        Outer {
            count: 300,
            offset: -5,
            ok: true,
            label: "é".repeat(70),
            at: Inner { x: 1.5, y: -0.25 },
            maybe: None,
            values: (0..40).map(|i| i as f32 * 0.5).collect(),
            items: vec![Inner { x: 2.0, y: 3.0 }; 3],
            lat: 47.397_742_123_456_78,
        }
    }

    #[test]
    fn the_plan_follows_the_schema() {
        let p = MessagePlan::from_json_schema("test.Outer", &schema()).unwrap();
        let names: Vec<&str> = p.fields.iter().map(|f| f.name.as_str()).collect();
        assert_eq!(
            names,
            ["at", "count", "items", "label", "lat", "maybe", "offset", "ok", "values"]
        );
        let f = |n: &str| p.field(n).unwrap();
        assert_eq!(f("lat").ty, FieldType::Scalar(Scalar::Double));
        assert_eq!(f("count").ty, FieldType::Scalar(Scalar::UInt64));
        assert_eq!(f("offset").ty, FieldType::Scalar(Scalar::SInt64));
        assert!(f("count").required && !f("offset").required && f("values").repeated);
        match &f("at").ty {
            FieldType::Message(m) => {
                assert_eq!(m.full_name, "test.Outer.At");
                assert_eq!(m.fields[0].ty, FieldType::Scalar(Scalar::Float));
            }
            t => panic!("{t:?}"),
        }
    }

    #[test]
    fn a_record_round_trips_through_the_wire_format() {
        let p = MessagePlan::from_json_schema("test.Outer", &schema()).unwrap();
        let mut buf = vec![0xAA]; // appends after what is there
        encode(&sample(), &p, &mut buf).unwrap();
        assert_eq!(buf[0], 0xAA);
        let v = decode(&buf[1..], &p).unwrap();
        assert!(v.get("maybe").is_none(), "absent stays absent: {v}");
        let back: Outer = serde_json::from_value(v).unwrap();
        assert_eq!(back, sample());
        // Empty repeated fields read back as empty arrays.
        let mut s = sample();
        s.values.clear();
        s.items.clear();
        s.maybe = Some(Inner { x: 0.0, y: 0.0 });
        let mut buf = Vec::new();
        encode(&s, &p, &mut buf).unwrap();
        let back: Outer = serde_json::from_value(decode(&buf, &p).unwrap()).unwrap();
        assert_eq!(back, s);
    }

    #[test]
    fn the_descriptor_set_reads_back_as_the_same_plan() {
        let p = MessagePlan::from_json_schema("autopilot.Outer", &schema()).unwrap();
        let fds = p.file_descriptor_set();
        let back = MessagePlan::from_file_descriptor_set(&fds, "autopilot.Outer").unwrap();
        assert_eq!(back, p);
        assert!(MessagePlan::from_file_descriptor_set(&fds, "autopilot.Nope").is_err());
    }

    #[test]
    fn damaged_messages_and_mismatched_records_are_errors_not_panics() {
        let p = MessagePlan::from_json_schema("test.Outer", &schema()).unwrap();
        let mut buf = Vec::new();
        encode(&sample(), &p, &mut buf).unwrap();
        for n in 0..buf.len() {
            let _ = decode(&buf[..n], &p); // never panics
        }
        assert!(decode(&buf[..buf.len() / 2], &p).is_err());
        assert!(decode(&[0x08], &p).is_err(), "truncated varint");
        assert!(decode(&[], &p).unwrap_err().0.contains("required field"));
        let e = encode(&json!({"x": 1}), &p, &mut Vec::new()).unwrap_err();
        assert!(
            e.0.contains("must be a struct") || e.0.contains("no protobuf form"),
            "{e}"
        );
        #[derive(Serialize)]
        struct Stray {
            nope: f64,
        }
        let e = encode(&Stray { nope: 1.0 }, &p, &mut Vec::new()).unwrap_err();
        assert!(e.0.contains("no field `nope`"), "{e}");
        for n in 0..buf.len() {
            let mut fds = p.file_descriptor_set();
            fds.truncate(n.min(fds.len()));
            let _ = MessagePlan::from_file_descriptor_set(&fds, "test.Outer");
        }
    }

    #[test]
    fn long_values_get_multi_byte_lengths() {
        let mut out = Vec::new();
        let start = begin_len(&mut out);
        out.extend(std::iter::repeat_n(7u8, 300));
        end_len(&mut out, start);
        assert_eq!(&out[..2], &[0xAC, 0x02]);
        assert_eq!(out.len(), 302);
        assert_eq!(unzigzag(zigzag(-3)), -3);
        assert_eq!(unzigzag(zigzag(i64::MIN)), i64::MIN);
    }
}
