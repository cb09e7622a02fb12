//! A [`DecodePlan`] narrowed to a few fields: import's way of reading a message, pulling the
//! selected fields into reusable typed buffers and skipping the rest without building a tree.

use super::cdr::{CdrError, Cursor, DecodePlan, Kind, Value, MAX_DEPTH};
use super::msgdef::{Arity, Primitive};
use super::BagError;

/// What one selected field collects from a message.
#[derive(Debug, Clone, PartialEq)]
pub enum Slot {
    /// `float32` / `float64` values.
    Float(Vec<f64>),
    /// Integers, booleans and chars (`uint64` above `i64::MAX` wraps).
    Int(Vec<i64>),
    /// Strings as byte ranges of the message data.
    Text(Vec<(u32, u32)>),
    /// `uint8[]` / `byte[]` arrays as one byte range of the message data each.
    Blob(Vec<(u32, u32)>),
}

impl Slot {
    fn clear(&mut self) {
        match self {
            Slot::Float(v) => v.clear(),
            Slot::Int(v) => v.clear(),
            Slot::Text(v) | Slot::Blob(v) => v.clear(),
        }
    }
}

/// The fields a [`Projection`] pulled from one message; buffers are reused across messages.
#[derive(Debug, Clone, Default)]
pub struct Extracted {
    pub slots: Vec<Slot>,
}

impl Extracted {
    pub fn floats(&self, slot: usize) -> &[f64] {
        match self.slots.get(slot) {
            Some(Slot::Float(v)) => v,
            _ => &[],
        }
    }

    pub fn ints(&self, slot: usize) -> &[i64] {
        match self.slots.get(slot) {
            Some(Slot::Int(v)) => v,
            _ => &[],
        }
    }

    /// The strings of a text slot, sliced from the message `data` they were extracted from.
    pub fn texts<'d>(&'d self, slot: usize, data: &'d [u8]) -> impl Iterator<Item = &'d [u8]> + 'd {
        let ranges: &[(u32, u32)] = match self.slots.get(slot) {
            Some(Slot::Text(v)) => v,
            _ => &[],
        };
        ranges
            .iter()
            .map(move |&(a, b)| &data[a as usize..b as usize])
    }

    /// The byte arrays of a blob slot, sliced from the message `data`.
    pub fn blobs<'d>(&'d self, slot: usize, data: &'d [u8]) -> impl Iterator<Item = &'d [u8]> + 'd {
        let ranges: &[(u32, u32)] = match self.slots.get(slot) {
            Some(Slot::Blob(v)) => v,
            _ => &[],
        };
        ranges
            .iter()
            .map(move |&(a, b)| &data[a as usize..b as usize])
    }
}

/// What to do with one field while walking a struct.
#[derive(Debug, Clone)]
enum Step {
    Skip(Kind, Arity),
    Take(Kind, Arity, usize),
    /// A struct (or array of structs) holding selected fields: walk its own program.
    Descend(usize, Arity),
}

/// A plan narrowed to a few fields: everything else is skipped, nothing is allocated per
/// message once the slot buffers have grown.
#[derive(Debug, Clone)]
pub struct Projection {
    plan: DecodePlan,
    /// One step list per struct of the plan that holds a selected field.
    programs: Vec<Vec<Step>>,
    /// Per struct of the plan: its program, if it has one.
    program_of: Vec<Option<usize>>,
    /// The empty slots, shaped to the selected fields' types.
    template: Vec<Slot>,
}

impl Projection {
    /// Selects `paths` (dotted field names) from `plan`; unknown paths are an error naming them.
    pub fn new(plan: &DecodePlan, paths: &[&str]) -> Result<Self, BagError> {
        let mut wanted: Vec<Vec<(usize, usize)>> = Vec::new();
        let mut template = Vec::new();
        for path in paths {
            let steps = plan.resolve(path).ok_or_else(|| BagError::Schema {
                type_name: plan.type_name().to_string(),
                reason: format!("no primitive field `{path}`"),
            })?;
            let &(s, f) = steps.last().expect("resolve returns at least one step");
            let field = &plan.structs[s].fields[f];
            let slot = match (field.kind, field.arity) {
                (Kind::Primitive(Primitive::UInt8 | Primitive::Byte), Arity::Fixed(_))
                | (Kind::Primitive(Primitive::UInt8 | Primitive::Byte), Arity::Sequence) => {
                    Slot::Blob(Vec::new())
                }
                (Kind::Primitive(Primitive::Float32 | Primitive::Float64), _) => {
                    Slot::Float(Vec::new())
                }
                (Kind::Primitive(Primitive::String), _) => Slot::Text(Vec::new()),
                (Kind::Primitive(Primitive::WString), _) => {
                    return Err(BagError::Schema {
                        type_name: plan.type_name().to_string(),
                        reason: format!("`{path}` is a wstring, which projections do not extract"),
                    })
                }
                _ => Slot::Int(Vec::new()),
            };
            template.push(slot);
            wanted.push(steps);
        }
        let n = plan.structs.len();
        let mut program_of = vec![None; n];
        // Which (struct, field) pairs are selected leaves, and which lead to them.
        let mut leaf = std::collections::HashMap::new();
        let mut inner = std::collections::HashSet::new();
        for (slot, steps) in wanted.iter().enumerate() {
            let (last, path) = steps.split_last().expect("non-empty");
            leaf.insert(*last, slot);
            for s in path {
                inner.insert(*s);
            }
        }
        let mut programs = Vec::new();
        // Root first, then every struct reached through an inner step.
        let mut order = vec![0usize];
        let mut i = 0;
        while i < order.len() {
            let s = order[i];
            i += 1;
            if program_of[s].is_some() {
                continue;
            }
            program_of[s] = Some(programs.len());
            programs.push(Vec::new());
            for (fi, f) in plan.structs[s].fields.iter().enumerate() {
                if inner.contains(&(s, fi)) {
                    if let Kind::Struct(c) = f.kind {
                        order.push(c);
                    }
                }
            }
        }
        for (s, prog) in program_of.iter().enumerate() {
            let Some(p) = *prog else { continue };
            let steps = plan.structs[s]
                .fields
                .iter()
                .enumerate()
                .map(|(fi, f)| {
                    if let Some(&slot) = leaf.get(&(s, fi)) {
                        Step::Take(f.kind, f.arity, slot)
                    } else if inner.contains(&(s, fi)) {
                        match f.kind {
                            Kind::Struct(c) => Step::Descend(c, f.arity),
                            Kind::Primitive(_) => Step::Skip(f.kind, f.arity),
                        }
                    } else {
                        Step::Skip(f.kind, f.arity)
                    }
                })
                .collect();
            programs[p] = steps;
        }
        Ok(Projection {
            plan: plan.clone(),
            programs,
            program_of,
            template,
        })
    }

    /// Fresh output buffers for this projection.
    pub fn output(&self) -> Extracted {
        Extracted {
            slots: self.template.clone(),
        }
    }

    /// Decodes the selected fields of `data` into `out` (cleared first).
    pub fn extract(&self, data: &[u8], out: &mut Extracted) -> Result<(), CdrError> {
        if out.slots.len() != self.template.len() {
            *out = self.output();
        }
        for s in &mut out.slots {
            s.clear();
        }
        let mut cur = Cursor::new(data)?;
        self.run(&mut cur, 0, out, 0)
    }

    fn run(
        &self,
        cur: &mut Cursor<'_>,
        s: usize,
        out: &mut Extracted,
        depth: usize,
    ) -> Result<(), CdrError> {
        if depth > MAX_DEPTH {
            return Err(cur.err("nesting too deep"));
        }
        let prog = &self.programs[self.program_of[s].expect("program exists")];
        if prog.is_empty() {
            cur.read_u8()?;
            return Ok(());
        }
        for step in prog {
            match *step {
                Step::Skip(kind, arity) => self.skip(cur, kind, arity, depth)?,
                Step::Take(kind, arity, slot) => {
                    let n = self.count(cur, kind, arity)?;
                    let Kind::Primitive(p) = kind else {
                        unreachable!("leaves are primitives")
                    };
                    self.take(cur, p, n, &mut out.slots[slot])?;
                }
                Step::Descend(c, arity) => {
                    let n = self.count(cur, Kind::Struct(c), arity)?;
                    for _ in 0..n {
                        self.run(cur, c, out, depth + 1)?;
                    }
                }
            }
        }
        Ok(())
    }

    fn count(&self, cur: &mut Cursor<'_>, kind: Kind, arity: Arity) -> Result<usize, CdrError> {
        Ok(match arity {
            Arity::Single => 1,
            Arity::Fixed(n) => n,
            Arity::Sequence => cur.read_len(self.plan.min_size(kind))?,
        })
    }

    fn take(
        &self,
        cur: &mut Cursor<'_>,
        p: Primitive,
        n: usize,
        slot: &mut Slot,
    ) -> Result<(), CdrError> {
        match slot {
            Slot::Blob(v) => {
                let start = cur.pos;
                cur.skip(n)?;
                v.push((start as u32, cur.pos as u32));
            }
            Slot::Text(v) => {
                cur.ensure(n.saturating_mul(4))?;
                for _ in 0..n {
                    let bytes = cur.read_string_bytes()?;
                    let start = bytes.as_ptr() as usize - cur.data.as_ptr() as usize;
                    v.push((start as u32, (start + bytes.len()) as u32));
                }
            }
            Slot::Float(v) => {
                let size = p.size().unwrap_or(8);
                cur.ensure(n.saturating_mul(size))?;
                v.reserve(n);
                for _ in 0..n {
                    v.push(match p {
                        Primitive::Float32 => cur.read_f32()? as f64,
                        _ => cur.read_f64()?,
                    });
                }
            }
            Slot::Int(v) => {
                cur.ensure(n.saturating_mul(p.size().unwrap_or(1)))?;
                v.reserve(n);
                for _ in 0..n {
                    v.push(match cur.read_primitive(p)? {
                        Value::Bool(b) => b as i64,
                        Value::Int(i) => i,
                        Value::UInt(u) => u as i64,
                        _ => 0,
                    });
                }
            }
        }
        Ok(())
    }

    fn skip(
        &self,
        cur: &mut Cursor<'_>,
        kind: Kind,
        arity: Arity,
        depth: usize,
    ) -> Result<(), CdrError> {
        let n = self.count(cur, kind, arity)?;
        match kind {
            Kind::Primitive(p) => cur.skip_primitives(p, n),
            Kind::Struct(c) => {
                for _ in 0..n {
                    self.skip_struct(cur, c, depth + 1)?;
                }
                Ok(())
            }
        }
    }

    fn skip_struct(&self, cur: &mut Cursor<'_>, s: usize, depth: usize) -> Result<(), CdrError> {
        if depth > MAX_DEPTH {
            return Err(cur.err("nesting too deep"));
        }
        let fields = &self.plan.structs[s].fields;
        if fields.is_empty() {
            return cur.skip(1);
        }
        for f in fields {
            self.skip(cur, f.kind, f.arity, depth)?;
        }
        Ok(())
    }
}
