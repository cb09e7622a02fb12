//! The text names of the library's small enums (formats, paddings, fixture knobs), so that
//! the command line, config files and messages spell them one way.

/// A name that is none of an enum's.
#[derive(Debug, Clone, thiserror::Error)]
#[error("unknown {what} `{given}` (one of: {})", .known.join(", "))]
pub struct UnknownName {
    pub what: &'static str,
    pub given: String,
    pub known: Vec<&'static str>,
}

/// The value named `given` in `table`.
pub(crate) fn parse<T: Copy>(
    what: &'static str,
    table: &[(&'static str, T)],
    given: &str,
) -> Result<T, UnknownName> {
    table
        .iter()
        .find(|(name, _)| *name == given)
        .map(|(_, v)| *v)
        .ok_or_else(|| UnknownName {
            what,
            given: given.to_string(),
            known: table.iter().map(|(name, _)| *name).collect(),
        })
}

/// `FromStr` for a small enum from its table of names: `named!(Format, "format",
/// "parquet" => Format::Parquet, "sqlite" => Format::Sqlite)`.
macro_rules! named {
    ($ty:ty, $what:literal, $($name:literal => $value:expr),+ $(,)?) => {
        impl std::str::FromStr for $ty {
            type Err = $crate::names::UnknownName;
            fn from_str(s: &str) -> Result<Self, Self::Err> {
                $crate::names::parse($what, &[$(($name, $value)),+], s)
            }
        }
    };
}
pub(crate) use named;
