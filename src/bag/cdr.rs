//! CDR (XCDR1, as ROS 2's rmw layers write it) decoding, driven by a [`Registry`] at run time.
//!
//! A schema is compiled once into a [`DecodePlan`]; the plan then decodes payloads two ways:
//! into a [`Value`] tree (for `cat` and inspection), or through a [`Projection`] that pulls
//! only selected fields into reusable typed buffers without building a tree (for import).
//!
//! Alignment is relative to the start of the payload after the 4-byte encapsulation header.
//! A length field is always checked against the bytes left before anything is reserved, so
//! a corrupt length can never make the decoder allocate more than the input could hold.

use std::fmt;

use super::msgdef::{Arity, FieldType, Primitive, Registry};
use super::BagError;

/// Why a payload could not be decoded, with the byte offset (from the start of the
/// message data, encapsulation header included) where decoding stopped.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CdrError {
    pub offset: usize,
    pub reason: String,
}

impl fmt::Display for CdrError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "at payload byte {}: {}", self.offset, self.reason)
    }
}

impl std::error::Error for CdrError {}

/// Nesting deeper than this is refused: ROS message types cannot recurse, so a deeper plan
/// means a cyclic (hostile) schema.
pub(super) const MAX_DEPTH: usize = 64;

/// One field of a compiled struct.
#[derive(Debug, Clone)]
pub(super) struct FieldPlan {
    pub(super) name: String,
    pub(super) kind: Kind,
    pub(super) arity: Arity,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Kind {
    Primitive(Primitive),
    /// Index into [`DecodePlan::structs`].
    Struct(usize),
}

#[derive(Debug, Clone)]
pub(super) struct StructPlan {
    pub(super) name: String,
    pub(super) fields: Vec<FieldPlan>,
}

/// A message type compiled for decoding: every referenced type resolved, in an arena.
#[derive(Debug, Clone)]
pub struct DecodePlan {
    /// `structs[0]` is the root type.
    pub(super) structs: Vec<StructPlan>,
}

impl DecodePlan {
    /// Compiles `root` and everything it refers to; fails naming the first missing type.
    pub fn compile(registry: &Registry, root: &str) -> Result<Self, BagError> {
        let mut plan = DecodePlan {
            structs: Vec::new(),
        };
        let mut index = std::collections::HashMap::new();
        plan.add_struct(registry, root, root, &mut index, 0)?;
        Ok(plan)
    }

    fn add_struct(
        &mut self,
        registry: &Registry,
        root: &str,
        name: &str,
        index: &mut std::collections::HashMap<String, usize>,
        depth: usize,
    ) -> Result<usize, BagError> {
        let schema_err = |reason: String| BagError::Schema {
            type_name: root.to_string(),
            reason,
        };
        if depth > MAX_DEPTH {
            return Err(schema_err(format!("`{name}` nests too deeply (cyclic?)")));
        }
        let def = registry
            .get(name)
            .ok_or_else(|| schema_err(format!("no definition for `{name}`")))?;
        if let Some(&i) = index.get(&def.name) {
            return Ok(i);
        }
        let me = self.structs.len();
        self.structs.push(StructPlan {
            name: def.name.clone(),
            fields: Vec::new(),
        });
        // Registered before its fields so a cycle is caught by depth, not by stack overflow.
        let mut fields = Vec::with_capacity(def.fields.len());
        for f in &def.fields {
            let kind = match &f.ty {
                FieldType::Primitive(p) => Kind::Primitive(*p),
                FieldType::Message(m) => {
                    Kind::Struct(self.add_struct(registry, root, m, index, depth + 1)?)
                }
            };
            fields.push(FieldPlan {
                name: f.name.clone(),
                kind,
                arity: f.arity,
            });
        }
        self.structs[me].fields = fields;
        index.insert(def.name.clone(), me);
        Ok(me)
    }

    /// The root type's name, `pkg/Type`.
    pub fn type_name(&self) -> &str {
        &self.structs[0].name
    }

    /// Decodes a whole message into a value tree.
    pub fn decode<'a>(&'a self, data: &'a [u8]) -> Result<Value<'a>, CdrError> {
        self.decode_counted(data).map(|(v, _)| v)
    }

    /// Like [`decode`](Self::decode), also saying how many bytes of `data` the value used
    /// (the rest is trailing padding, or a sign that the schema does not fit the payload).
    pub fn decode_counted<'a>(&'a self, data: &'a [u8]) -> Result<(Value<'a>, usize), CdrError> {
        let mut cur = Cursor::new(data)?;
        let v = self.decode_struct(&mut cur, 0, 0)?;
        Ok((v, cur.pos))
    }

    fn decode_struct<'a>(
        &'a self,
        cur: &mut Cursor<'a>,
        idx: usize,
        depth: usize,
    ) -> Result<Value<'a>, CdrError> {
        if depth > MAX_DEPTH {
            return Err(cur.err("nesting too deep"));
        }
        let plan = &self.structs[idx];
        if plan.fields.is_empty() {
            // rosidl gives an empty message one `uint8 structure_needs_at_least_one_member`.
            cur.read_u8()?;
            return Ok(Value::Struct(Vec::new()));
        }
        let mut out = Vec::with_capacity(plan.fields.len());
        for f in &plan.fields {
            let v = match f.arity {
                Arity::Single => self.decode_one(cur, f.kind, depth)?,
                Arity::Fixed(n) => self.decode_many(cur, f.kind, n, depth)?,
                Arity::Sequence => {
                    let n = cur.read_len(self.min_size(f.kind))?;
                    self.decode_many(cur, f.kind, n, depth)?
                }
            };
            out.push((f.name.as_str(), v));
        }
        Ok(Value::Struct(out))
    }

    fn decode_one<'a>(
        &'a self,
        cur: &mut Cursor<'a>,
        kind: Kind,
        depth: usize,
    ) -> Result<Value<'a>, CdrError> {
        match kind {
            Kind::Primitive(p) => cur.read_primitive(p),
            Kind::Struct(s) => self.decode_struct(cur, s, depth + 1),
        }
    }

    fn decode_many<'a>(
        &'a self,
        cur: &mut Cursor<'a>,
        kind: Kind,
        n: usize,
        depth: usize,
    ) -> Result<Value<'a>, CdrError> {
        if let Kind::Primitive(Primitive::UInt8 | Primitive::Byte) = kind {
            return Ok(Value::Bytes(cur.take(n)?));
        }
        cur.ensure(n.saturating_mul(self.min_size(kind)))?;
        let mut items = Vec::with_capacity(n);
        for _ in 0..n {
            items.push(self.decode_one(cur, kind, depth)?);
        }
        Ok(Value::Array(items))
    }

    /// The fewest bytes one value of `kind` can occupy: bounds what a length may claim.
    pub(super) fn min_size(&self, kind: Kind) -> usize {
        match kind {
            Kind::Primitive(p) => p.size().unwrap_or(4),
            // Every struct has at least one byte (empty ones get a placeholder).
            Kind::Struct(_) => 1,
        }
    }

    /// Finds the primitive field at a dotted path (`header.stamp.sec`, `transforms.child_frame_id`)
    /// as the (struct, field) steps leading to it.
    pub(super) fn resolve(&self, path: &str) -> Option<Vec<(usize, usize)>> {
        let parts: Vec<&str> = path.split('.').collect();
        let mut steps = Vec::with_capacity(parts.len());
        let mut s = 0;
        for (i, part) in parts.iter().enumerate() {
            let fi = self.structs[s]
                .fields
                .iter()
                .position(|f| f.name == *part)?;
            steps.push((s, fi));
            match (self.structs[s].fields[fi].kind, i + 1 == parts.len()) {
                (Kind::Struct(next), false) => s = next,
                (Kind::Primitive(_), true) => return Some(steps),
                _ => return None,
            }
        }
        None
    }
}

impl DecodePlan {
    /// Encodes `value` as little-endian XCDR1 following this plan: the inverse of
    /// [`DecodePlan::decode`]. Fields missing from a struct value are written as zero, empty
    /// or false, so one value can be encoded under every layout of an evolving type.
    pub fn encode(&self, value: &Value<'_>) -> Result<Vec<u8>, CdrError> {
        let mut out = vec![0, 1, 0, 0];
        self.encode_struct(&mut out, 0, Some(value), 0)?;
        Ok(out)
    }

    fn encode_struct(
        &self,
        out: &mut Vec<u8>,
        idx: usize,
        value: Option<&Value<'_>>,
        depth: usize,
    ) -> Result<(), CdrError> {
        let err = |out: &Vec<u8>, reason: String| CdrError {
            offset: out.len(),
            reason,
        };
        if depth > MAX_DEPTH {
            return Err(err(out, "nesting too deep".into()));
        }
        let plan = &self.structs[idx];
        if plan.fields.is_empty() {
            out.push(0);
            return Ok(());
        }
        for f in &plan.fields {
            let v = value.and_then(|v| v.get(&f.name));
            match (f.arity, v) {
                (Arity::Single, v) => self.encode_one(out, f.kind, v, depth)?,
                (arity, v) => {
                    let items: Vec<Option<Value<'_>>> = match v {
                        None => Vec::new(),
                        Some(Value::Bytes(b)) => {
                            b.iter().map(|x| Some(Value::UInt(*x as u64))).collect()
                        }
                        Some(Value::Array(a)) => a.iter().cloned().map(Some).collect(),
                        Some(other) => {
                            return Err(err(
                                out,
                                format!("`{}` needs an array, got {other:?}", f.name),
                            ))
                        }
                    };
                    let n = match arity {
                        Arity::Fixed(n) => {
                            if items.len() > n {
                                return Err(err(
                                    out,
                                    format!("`{}` holds {n} values, got {}", f.name, items.len()),
                                ));
                            }
                            n
                        }
                        _ => {
                            pad(out, 4);
                            out.extend((items.len() as u32).to_le_bytes());
                            items.len()
                        }
                    };
                    for i in 0..n {
                        let item = items.get(i).and_then(|x| x.as_ref());
                        self.encode_one(out, f.kind, item, depth)?;
                    }
                }
            }
        }
        Ok(())
    }

    fn encode_one(
        &self,
        out: &mut Vec<u8>,
        kind: Kind,
        value: Option<&Value<'_>>,
        depth: usize,
    ) -> Result<(), CdrError> {
        let p = match kind {
            Kind::Struct(s) => return self.encode_struct(out, s, value, depth + 1),
            Kind::Primitive(p) => p,
        };
        let as_f64 = |v: Option<&Value<'_>>| match v {
            Some(Value::Float(f)) => *f,
            Some(Value::Int(i)) => *i as f64,
            Some(Value::UInt(u)) => *u as f64,
            Some(Value::Bool(b)) => *b as u8 as f64,
            _ => 0.0,
        };
        let as_i128 = |v: Option<&Value<'_>>| match v {
            Some(Value::Int(i)) => *i as i128,
            Some(Value::UInt(u)) => *u as i128,
            Some(Value::Bool(b)) => *b as i128,
            Some(Value::Float(f)) => *f as i128,
            _ => 0,
        };
        if let Some(size) = p.size() {
            pad(out, size);
        }
        match p {
            Primitive::Bool => out.push((as_i128(value) != 0) as u8),
            Primitive::Byte | Primitive::Char | Primitive::UInt8 | Primitive::Int8 => {
                out.push(as_i128(value) as u8)
            }
            Primitive::Int16 | Primitive::UInt16 => {
                out.extend((as_i128(value) as u16).to_le_bytes())
            }
            Primitive::Int32 | Primitive::UInt32 => {
                out.extend((as_i128(value) as u32).to_le_bytes())
            }
            Primitive::Int64 | Primitive::UInt64 => {
                out.extend((as_i128(value) as u64).to_le_bytes())
            }
            Primitive::Float32 => out.extend((as_f64(value) as f32).to_le_bytes()),
            Primitive::Float64 => out.extend(as_f64(value).to_le_bytes()),
            Primitive::String | Primitive::WString => {
                let s = match value {
                    Some(Value::String(s)) => s.as_ref(),
                    _ => "",
                };
                pad(out, 4);
                if p == Primitive::String {
                    out.extend((s.len() as u32 + 1).to_le_bytes());
                    out.extend(s.as_bytes());
                    out.push(0);
                } else {
                    out.extend((s.chars().count() as u32).to_le_bytes());
                    for c in s.chars() {
                        out.extend((c as u32).to_le_bytes());
                    }
                }
            }
        }
        Ok(())
    }
}

/// Pads `out` to an `n`-byte boundary of the payload (after the 4-byte header).
fn pad(out: &mut Vec<u8>, n: usize) {
    while !(out.len() - 4).is_multiple_of(n) {
        out.push(0);
    }
}

/// A decoded value. Strings and byte arrays borrow from the payload.
#[derive(Debug, Clone, PartialEq)]
pub enum Value<'a> {
    Bool(bool),
    Int(i64),
    UInt(u64),
    Float(f64),
    String(std::borrow::Cow<'a, str>),
    /// `uint8` / `byte` arrays and sequences, kept as bytes.
    Bytes(&'a [u8]),
    Array(Vec<Value<'a>>),
    Struct(Vec<(&'a str, Value<'a>)>),
}

/// How `uint8[]` payloads are shown in JSON.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BytesAs {
    /// `{"len": N, "sha256": HEX}`, the fixtures' ground-truth convention.
    #[default]
    Digest,
    Base64,
}

impl Value<'_> {
    pub fn to_json(&self, bytes: BytesAs) -> serde_json::Value {
        use serde_json::Value as J;
        match self {
            Value::Bool(b) => J::Bool(*b),
            Value::Int(i) => J::from(*i),
            Value::UInt(u) => J::from(*u),
            Value::Float(f) => serde_json::Number::from_f64(*f)
                .map(J::Number)
                // JSON has no NaN or infinity; say what it was rather than lose it.
                .unwrap_or_else(|| J::String(f.to_string())),
            Value::String(s) => J::String(s.to_string()),
            Value::Bytes(b) => match bytes {
                BytesAs::Digest => {
                    use sha2::Digest;
                    let digest = sha2::Sha256::digest(b);
                    let hex: String = digest.iter().map(|x| format!("{x:02x}")).collect();
                    serde_json::json!({"len": b.len(), "sha256": hex})
                }
                BytesAs::Base64 => {
                    use base64::Engine;
                    J::String(base64::engine::general_purpose::STANDARD.encode(b))
                }
            },
            Value::Array(items) => J::Array(items.iter().map(|v| v.to_json(bytes)).collect()),
            Value::Struct(fields) => J::Object(
                fields
                    .iter()
                    .map(|(k, v)| (k.to_string(), v.to_json(bytes)))
                    .collect(),
            ),
        }
    }

    /// The field `name` of a struct value.
    pub fn get(&self, name: &str) -> Option<&Value<'_>> {
        match self {
            Value::Struct(fields) => fields.iter().find(|(k, _)| *k == name).map(|(_, v)| v),
            _ => None,
        }
    }
}

/// A read position in one payload.
pub(super) struct Cursor<'a> {
    /// The whole message data, encapsulation header included (offsets in errors count from it).
    pub(super) data: &'a [u8],
    /// Absolute position in `data`; alignment is computed on `pos - 4`.
    pub(super) pos: usize,
    big_endian: bool,
}

macro_rules! read_num {
    ($name:ident, $t:ty) => {
        pub(super) fn $name(&mut self) -> Result<$t, CdrError> {
            const N: usize = std::mem::size_of::<$t>();
            self.align(N);
            let bytes: [u8; N] = self
                .take(N)?
                .try_into()
                .map_err(|_| self.err("short read"))?;
            Ok(if self.big_endian {
                <$t>::from_be_bytes(bytes)
            } else {
                <$t>::from_le_bytes(bytes)
            })
        }
    };
}

impl<'a> Cursor<'a> {
    pub(super) fn new(data: &'a [u8]) -> Result<Self, CdrError> {
        if data.len() < 4 {
            return Err(CdrError {
                offset: 0,
                reason: format!(
                    "{} bytes is too short for a CDR encapsulation header",
                    data.len()
                ),
            });
        }
        let big_endian = match (data[0], data[1]) {
            (0, 0) => true,
            (0, 1) => false,
            (a, b) => {
                return Err(CdrError {
                    offset: 0,
                    reason: format!(
                        "encapsulation {:#06x} is not plain XCDR1 (CDR_BE 0x0000 or CDR_LE 0x0001)",
                        u16::from_be_bytes([a, b])
                    ),
                })
            }
        };
        Ok(Cursor {
            data,
            pos: 4,
            big_endian,
        })
    }

    pub(super) fn err(&self, reason: impl Into<String>) -> CdrError {
        CdrError {
            offset: self.pos,
            reason: reason.into(),
        }
    }

    #[inline]
    pub(super) fn align(&mut self, n: usize) {
        let rel = self.pos - 4;
        self.pos += (n - rel % n) % n;
    }

    #[inline]
    pub(super) fn ensure(&self, n: usize) -> Result<(), CdrError> {
        if self.data.len().saturating_sub(self.pos) < n {
            Err(self.err(format!(
                "needs {n} bytes, {} left",
                self.data.len().saturating_sub(self.pos)
            )))
        } else {
            Ok(())
        }
    }

    #[inline]
    pub(super) fn take(&mut self, n: usize) -> Result<&'a [u8], CdrError> {
        self.ensure(n)?;
        let s = &self.data[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    #[inline]
    pub(super) fn skip(&mut self, n: usize) -> Result<(), CdrError> {
        self.ensure(n)?;
        self.pos += n;
        Ok(())
    }

    pub(super) fn read_u8(&mut self) -> Result<u8, CdrError> {
        Ok(self.take(1)?[0])
    }

    read_num!(read_u16, u16);
    read_num!(read_u32, u32);
    read_num!(read_u64, u64);
    read_num!(read_i16, i16);
    read_num!(read_i32, i32);
    read_num!(read_i64, i64);
    read_num!(read_f32, f32);
    read_num!(read_f64, f64);

    /// A sequence length, refused if `len * min_elem` exceeds the bytes left.
    pub(super) fn read_len(&mut self, min_elem: usize) -> Result<usize, CdrError> {
        let n = self.read_u32()? as usize;
        let left = self.data.len().saturating_sub(self.pos);
        if n.saturating_mul(min_elem) > left {
            return Err(self.err(format!(
                "sequence length {n} cannot fit in the {left} bytes left"
            )));
        }
        Ok(n)
    }

    /// A string's bytes without its terminating NUL.
    pub(super) fn read_string_bytes(&mut self) -> Result<&'a [u8], CdrError> {
        let n = self.read_len(1)?;
        let bytes = self.take(n)?;
        // Writers count the NUL; a zero length (no NUL at all) also means "".
        Ok(match bytes.split_last() {
            Some((0, rest)) => rest,
            _ => bytes,
        })
    }

    pub(super) fn read_wstring(&mut self) -> Result<String, CdrError> {
        // Fast-CDR writes a wstring as a count of 32-bit code units, then the units.
        let n = self.read_len(4)?;
        let mut s = String::with_capacity(n);
        for _ in 0..n {
            let unit = self.read_u32()?;
            s.push(char::from_u32(unit).unwrap_or(char::REPLACEMENT_CHARACTER));
        }
        Ok(s)
    }

    pub(super) fn read_primitive(&mut self, p: Primitive) -> Result<Value<'a>, CdrError> {
        Ok(match p {
            Primitive::Bool => Value::Bool(self.read_u8()? != 0),
            Primitive::Byte | Primitive::Char | Primitive::UInt8 => {
                Value::UInt(self.read_u8()? as u64)
            }
            Primitive::Int8 => Value::Int(self.read_u8()? as i8 as i64),
            Primitive::Int16 => Value::Int(self.read_i16()? as i64),
            Primitive::UInt16 => Value::UInt(self.read_u16()? as u64),
            Primitive::Int32 => Value::Int(self.read_i32()? as i64),
            Primitive::UInt32 => Value::UInt(self.read_u32()? as u64),
            Primitive::Int64 => Value::Int(self.read_i64()?),
            Primitive::UInt64 => Value::UInt(self.read_u64()?),
            Primitive::Float32 => Value::Float(self.read_f32()? as f64),
            Primitive::Float64 => Value::Float(self.read_f64()?),
            Primitive::String => Value::String(String::from_utf8_lossy(self.read_string_bytes()?)),
            Primitive::WString => Value::String(self.read_wstring()?.into()),
        })
    }

    /// Advances past `n` values of primitive `p` without decoding them.
    pub(super) fn skip_primitives(&mut self, p: Primitive, n: usize) -> Result<(), CdrError> {
        match p {
            Primitive::String => {
                for _ in 0..n {
                    let len = self.read_len(1)?;
                    self.skip(len)?;
                }
            }
            Primitive::WString => {
                for _ in 0..n {
                    let len = self.read_len(4)?;
                    self.skip(len * 4)?;
                }
            }
            _ => {
                let size = p.size().unwrap_or(1);
                if n > 0 {
                    self.align(size);
                }
                self.skip(n.saturating_mul(size))?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bag::projection::Projection;

    fn registry() -> Registry {
        let mut r = Registry::default();
        r.add_msg_text("builtin_interfaces/Time", "int32 sec\nuint32 nanosec\n")
            .unwrap();
        r.add_msg_text(
            "std_msgs/Header",
            "builtin_interfaces/Time stamp\nstring frame_id\n",
        )
        .unwrap();
        r.add_msg_text(
            "t/M",
            "std_msgs/Header header\nuint8 small\nfloat64[] xs\nstring[] names\nuint8[] blob\nint16[2] pair\nt/E e\n",
        )
        .unwrap();
        r.add_msg_text("t/E", "").unwrap();
        r
    }

    /// A little-endian writer for tests, aligned like the decoder expects.
    struct W(Vec<u8>);
    impl W {
        fn new() -> Self {
            W(vec![0, 1, 0, 0])
        }
        fn align(&mut self, n: usize) {
            while !(self.0.len() - 4).is_multiple_of(n) {
                self.0.push(0);
            }
        }
        fn u32(&mut self, v: u32) {
            self.align(4);
            self.0.extend(v.to_le_bytes());
        }
        fn f64(&mut self, v: f64) {
            self.align(8);
            self.0.extend(v.to_le_bytes());
        }
        fn s(&mut self, v: &str) {
            self.u32(v.len() as u32 + 1);
            self.0.extend(v.as_bytes());
            self.0.push(0);
        }
    }

    fn sample() -> Vec<u8> {
        let mut w = W::new();
        w.u32(7); // sec
        w.u32(9); // nanosec
        w.s("base");
        w.0.push(3); // small
        w.u32(2);
        w.f64(1.5);
        w.f64(-2.25);
        w.u32(2);
        w.s("a");
        w.s("bc");
        w.u32(3);
        w.0.extend([1, 2, 3]);
        w.align(2);
        w.0.extend(5i16.to_le_bytes());
        w.0.extend((-6i16).to_le_bytes());
        w.0.push(0); // empty struct placeholder
        w.0
    }

    #[test]
    fn tree_decode() {
        let plan = DecodePlan::compile(&registry(), "t/msg/M").unwrap();
        let data = sample();
        let v = plan.decode(&data).unwrap();
        let j = v.to_json(BytesAs::Base64);
        assert_eq!(
            j,
            serde_json::json!({"header": {"stamp": {"sec": 7, "nanosec": 9}, "frame_id": "base"},
                "small": 3, "xs": [1.5, -2.25], "names": ["a", "bc"], "blob": "AQID",
                "pair": [5, -6], "e": {}})
        );
    }

    #[test]
    fn projection_matches_tree() {
        let plan = DecodePlan::compile(&registry(), "t/M").unwrap();
        let data = sample();
        let p =
            Projection::new(&plan, &["header.stamp.sec", "names", "xs", "blob", "pair"]).unwrap();
        let mut out = p.output();
        p.extract(&data, &mut out).unwrap();
        assert_eq!(out.ints(0), &[7]);
        let names: Vec<_> = out.texts(1, &data).collect();
        assert_eq!(names, vec![b"a".as_slice(), b"bc".as_slice()]);
        assert_eq!(out.floats(2), &[1.5, -2.25]);
        assert_eq!(out.blobs(3, &data).next().unwrap(), &[1, 2, 3]);
        assert_eq!(out.ints(4), &[5, -6]);
        assert!(Projection::new(&plan, &["header.nope"]).is_err());
        assert!(Projection::new(&plan, &["header"]).is_err());
    }

    #[test]
    fn encode_is_the_inverse_of_decode() {
        let plan = DecodePlan::compile(&registry(), "t/M").unwrap();
        let data = sample();
        let v = plan.decode(&data).unwrap();
        assert_eq!(plan.encode(&v).unwrap(), data);
    }

    #[test]
    fn big_endian() {
        let mut r = Registry::default();
        r.add_msg_text("t/B", "uint8 a\nfloat64 b\nstring c\n")
            .unwrap();
        let plan = DecodePlan::compile(&r, "t/B").unwrap();
        let mut d = vec![0, 0, 0, 0, 9, 0, 0, 0, 0, 0, 0, 0];
        d.extend(2.5f64.to_be_bytes());
        d.extend(3u32.to_be_bytes());
        d.extend(b"hi\0");
        let v = plan.decode(&d).unwrap();
        assert_eq!(
            v.to_json(BytesAs::Digest),
            serde_json::json!({"a": 9, "b": 2.5, "c": "hi"})
        );
    }

    #[test]
    fn hostile_lengths_do_not_allocate() {
        let plan = DecodePlan::compile(&registry(), "t/M").unwrap();
        let mut data = sample();
        // Claim four billion doubles in `xs`.
        let at = data.iter().position(|&b| b == 3).unwrap() + 1;
        let at = at + (4 - (at - 4) % 4) % 4;
        data[at..at + 4].copy_from_slice(&u32::MAX.to_le_bytes());
        let e = plan.decode(&data).unwrap_err();
        assert!(e.reason.contains("cannot fit"), "{e}");
        for cut in 0..data.len() {
            let _ = plan.decode(&data[..cut]);
        }
    }
}
