//! The ros2msg schema language: `.msg` text, alone or in rosbag2's concatenated layout
//! (the main definition, then `====` lines and `MSG: pkg/Type` sections).
//!
//! Only what decoding needs is kept: field names, types and array shapes. Constants and
//! default values are recognised and dropped, since they never appear on the wire.

use std::collections::HashMap;

use super::BagError;

/// A ROS 2 primitive type, as it appears in a `.msg` field.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Primitive {
    Bool,
    Byte,
    Char,
    Int8,
    UInt8,
    Int16,
    UInt16,
    Int32,
    UInt32,
    Int64,
    UInt64,
    Float32,
    Float64,
    String,
    WString,
}

impl Primitive {
    /// The primitive for a type token with any `<=N` string bound already removed.
    pub fn from_name(name: &str) -> Option<Self> {
        Some(match name {
            "bool" => Self::Bool,
            "byte" => Self::Byte,
            "char" => Self::Char,
            "int8" => Self::Int8,
            "uint8" => Self::UInt8,
            "int16" => Self::Int16,
            "uint16" => Self::UInt16,
            "int32" => Self::Int32,
            "uint32" => Self::UInt32,
            "int64" => Self::Int64,
            "uint64" => Self::UInt64,
            "float32" => Self::Float32,
            "float64" => Self::Float64,
            "string" => Self::String,
            "wstring" => Self::WString,
            _ => return None,
        })
    }

    /// Size on the wire (and CDR alignment) of a fixed-size primitive; `None` for strings.
    pub fn size(self) -> Option<usize> {
        Some(match self {
            Self::Bool | Self::Byte | Self::Char | Self::Int8 | Self::UInt8 => 1,
            Self::Int16 | Self::UInt16 => 2,
            Self::Int32 | Self::UInt32 | Self::Float32 => 4,
            Self::Int64 | Self::UInt64 | Self::Float64 => 8,
            Self::String | Self::WString => return None,
        })
    }
}

/// What a field holds: a primitive or another message, by its normalised `pkg/Type` name.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum FieldType {
    Primitive(Primitive),
    Message(String),
}

/// How many values a field holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Arity {
    Single,
    /// `T[N]`: exactly N values, no length on the wire.
    Fixed(usize),
    /// `T[]` or `T[<=N]`: a u32 length, then the values. The bound is not enforced on read.
    Sequence,
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Field {
    pub name: String,
    pub ty: FieldType,
    pub arity: Arity,
}

/// One message definition: its fields in wire order.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MsgDef {
    pub name: String,
    pub fields: Vec<Field>,
}

/// `pkg/msg/Type` and `pkg/Type` name the same type; we key everything by `pkg/Type`.
pub fn normalize_type_name(name: &str) -> String {
    let name = name.trim();
    match name.split('/').collect::<Vec<_>>().as_slice() {
        [pkg, "msg", ty] => format!("{pkg}/{ty}"),
        _ => name.to_string(),
    }
}

fn package_of(name: &str) -> &str {
    name.split('/').next().unwrap_or("")
}

/// Definitions by normalised name; the first definition of a name wins, so the duplicate
/// `MSG:` sections that some writers emit are harmless.
#[derive(Debug, Clone, Default)]
pub struct Registry {
    defs: HashMap<String, MsgDef>,
}

impl Registry {
    pub fn get(&self, name: &str) -> Option<&MsgDef> {
        self.defs.get(&normalize_type_name(name))
    }

    pub fn contains(&self, name: &str) -> bool {
        self.defs.contains_key(&normalize_type_name(name))
    }

    pub fn insert(&mut self, def: MsgDef) {
        self.defs.entry(def.name.clone()).or_insert(def);
    }

    /// Sets the definition of `def.name`, replacing any earlier one.
    pub fn replace(&mut self, def: MsgDef) {
        self.defs.insert(def.name.clone(), def);
    }

    pub fn len(&self) -> usize {
        self.defs.len()
    }

    pub fn is_empty(&self) -> bool {
        self.defs.is_empty()
    }

    /// Parses one `.msg` file's text as the definition of `name`.
    pub fn add_msg_text(&mut self, name: &str, text: &str) -> Result<(), BagError> {
        let name = normalize_type_name(name);
        let def = parse_msg(&name, text)?;
        self.insert(def);
        Ok(())
    }

    /// Parses rosbag2's concatenated schema text whose main type is `root`.
    pub fn add_concatenated(&mut self, root: &str, text: &str) -> Result<(), BagError> {
        let mut current = normalize_type_name(root);
        let mut body = String::new();
        let mut sections = Vec::new();
        for line in text.lines() {
            let trimmed = line.trim();
            if trimmed.len() >= 3 && trimmed.chars().all(|c| c == '=') {
                sections.push((current.clone(), std::mem::take(&mut body)));
                current.clear();
                continue;
            }
            if current.is_empty() {
                if let Some(rest) = trimmed.strip_prefix("MSG:") {
                    current = normalize_type_name(rest);
                    continue;
                }
                if trimmed.starts_with("IDL:") {
                    return Err(BagError::Schema {
                        type_name: root.to_string(),
                        reason: "IDL sections are not ros2msg text".into(),
                    });
                }
                if trimmed.is_empty() {
                    continue;
                }
                return Err(BagError::Schema {
                    type_name: root.to_string(),
                    reason: format!(
                        "expected `MSG: pkg/Type` after a separator, found `{trimmed}`"
                    ),
                });
            }
            body.push_str(line);
            body.push('\n');
        }
        if !current.is_empty() {
            sections.push((current, body));
        }
        for (name, text) in sections {
            let def = parse_msg(&name, &text)?;
            self.insert(def);
        }
        Ok(())
    }

    /// Every message type `root` needs, depth first; an error names the first one missing.
    pub fn check_closed(&self, root: &str) -> Result<(), BagError> {
        let mut stack = vec![normalize_type_name(root)];
        let mut seen = std::collections::HashSet::new();
        while let Some(name) = stack.pop() {
            if !seen.insert(name.clone()) {
                continue;
            }
            let def = self.defs.get(&name).ok_or_else(|| BagError::Schema {
                type_name: root.to_string(),
                reason: format!("no definition for `{name}`"),
            })?;
            for field in &def.fields {
                if let FieldType::Message(m) = &field.ty {
                    stack.push(m.clone());
                }
            }
        }
        Ok(())
    }
}

/// Parses one definition; `name` gives the package that bare type names refer to.
pub fn parse_msg(name: &str, text: &str) -> Result<MsgDef, BagError> {
    let err = |line_no: usize, reason: String| BagError::Schema {
        type_name: name.to_string(),
        reason: format!("line {line_no}: {reason}"),
    };
    let package = package_of(name);
    let mut fields = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = raw.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let mut tokens = line.split_whitespace();
        let (Some(type_token), Some(name_token)) = (tokens.next(), tokens.next()) else {
            return Err(err(i + 1, format!("expected `type name`, found `{line}`")));
        };
        let rest = tokens.next().unwrap_or("");
        // `TYPE NAME=VALUE` and `TYPE NAME = VALUE` are constants: not on the wire.
        if name_token.contains('=') || rest.starts_with('=') {
            continue;
        }
        if name_token.starts_with('#') {
            return Err(err(
                i + 1,
                format!("field of type `{type_token}` has no name"),
            ));
        }
        if !name_token
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_')
        {
            return Err(err(i + 1, format!("invalid field name `{name_token}`")));
        }
        let (ty, arity) = parse_type(type_token, package).map_err(|r| err(i + 1, r))?;
        fields.push(Field {
            name: name_token.to_string(),
            ty,
            arity,
        });
    }
    Ok(MsgDef {
        name: name.to_string(),
        fields,
    })
}

fn parse_type(token: &str, package: &str) -> Result<(FieldType, Arity), String> {
    let (base, arity) = match token.find('[') {
        Some(open) => {
            let inner = token[open + 1..]
                .strip_suffix(']')
                .ok_or_else(|| format!("unclosed array in `{token}`"))?;
            let arity = if inner.is_empty() || inner.starts_with("<=") {
                if let Some(bound) = inner.strip_prefix("<=") {
                    bound
                        .parse::<usize>()
                        .map_err(|_| format!("bad sequence bound in `{token}`"))?;
                }
                Arity::Sequence
            } else {
                Arity::Fixed(
                    inner
                        .parse::<usize>()
                        .map_err(|_| format!("bad array length in `{token}`"))?,
                )
            };
            (&token[..open], arity)
        }
        None => (token, Arity::Single),
    };
    // `string<=N` is a bounded string: the same bytes on the wire as `string`.
    let unbounded = base.split("<=").next().unwrap_or(base);
    if let Some(p) = Primitive::from_name(unbounded) {
        return Ok((FieldType::Primitive(p), arity));
    }
    let ty = match unbounded {
        // ROS 1 spellings that some converted bags still carry.
        "time" => "builtin_interfaces/Time".to_string(),
        "duration" => "builtin_interfaces/Duration".to_string(),
        "Header" if package != "std_msgs" => "std_msgs/Header".to_string(),
        t if t.contains('/') => normalize_type_name(t),
        t if t.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') && !t.is_empty() => {
            format!("{package}/{t}")
        }
        t => return Err(format!("invalid type `{t}`")),
    };
    Ok((FieldType::Message(ty), arity))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fields_constants_defaults_and_bounds() {
        let def = parse_msg(
            "test_msgs/Mixed",
            "# comment\nuint8 STATE_NORMAL = 0\nstring S=\"a # b\"\nint32[3] a # trailing\n\
             string<=5[<=2] names [\"x\"]\nHeader h\nTransform t\ngeometry_msgs/msg/Vector3 v\n",
        )
        .unwrap();
        let summary: Vec<_> = def
            .fields
            .iter()
            .map(|f| (f.name.as_str(), f.ty.clone(), f.arity))
            .collect();
        assert_eq!(
            summary,
            vec![
                ("a", FieldType::Primitive(Primitive::Int32), Arity::Fixed(3)),
                (
                    "names",
                    FieldType::Primitive(Primitive::String),
                    Arity::Sequence
                ),
                (
                    "h",
                    FieldType::Message("std_msgs/Header".into()),
                    Arity::Single
                ),
                (
                    "t",
                    FieldType::Message("test_msgs/Transform".into()),
                    Arity::Single
                ),
                (
                    "v",
                    FieldType::Message("geometry_msgs/Vector3".into()),
                    Arity::Single
                ),
            ]
        );
    }

    #[test]
    fn concatenated_sections_with_duplicates() {
        let text = "std_msgs/Header header\nstring data\n\
            ================================================================================\n\
            MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n\
            ================================================================================\n\
            MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n\
            ================================================================================\n\
            MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n";
        let mut reg = Registry::default();
        reg.add_concatenated("my_pkg/msg/Stamped", text).unwrap();
        assert_eq!(reg.len(), 3);
        reg.check_closed("my_pkg/Stamped").unwrap();
        assert!(reg.get("builtin_interfaces/msg/Time").is_some());
    }

    #[test]
    fn missing_reference_is_named() {
        let mut reg = Registry::default();
        reg.add_msg_text("a/B", "c/D d\n").unwrap();
        let e = reg.check_closed("a/B").unwrap_err().to_string();
        assert!(e.contains("c/D"), "{e}");
    }

    #[test]
    fn garbage_is_an_error_not_a_panic() {
        assert!(parse_msg("a/B", "int32[x] a").is_err());
        assert!(parse_msg("a/B", "int32[3 a").is_err());
        assert!(parse_msg("a/B", "lonely").is_err());
        assert!(parse_msg("a/B", "int32 bad-name").is_err());
    }
}
