//! Datasets on disk: Parquet shards with a manifest (the default), or SQLite in the exact
//! SoccerDiffusion schema. Both write one recording atomically: an interrupted import
//! leaves every earlier recording intact and no partial one visible.

mod dataset;
pub mod embeddings;
mod manifest;
mod parquet;
mod sqlite;
pub(crate) mod still_mask;
mod tick_spool;

pub use dataset::Dataset;
pub use manifest::{Entry, FrameFormat, Manifest, Rates, Rows, Stats, FORMAT_VERSION, MANIFEST};
pub(crate) use parquet::{aerr, perr};
pub use still_mask::StillInfo;
pub use tick_spool::TickSpool;

use std::ops::Range;
use std::path::{Path, PathBuf};

use crate::recording::{Recording, Ticks};

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum StoreError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: parquet: {source}")]
    Parquet {
        path: PathBuf,
        #[source]
        source: ::parquet::errors::ParquetError,
    },
    #[error("{path}: arrow: {source}")]
    Arrow {
        path: PathBuf,
        #[source]
        source: arrow_schema::ArrowError,
    },
    #[error("{path}: sqlite: {source}")]
    Sqlite {
        path: PathBuf,
        #[source]
        source: rusqlite::Error,
    },
    #[error("{path}: {reason}")]
    Invalid { path: PathBuf, reason: String },
}

impl StoreError {
    pub(crate) fn io(path: &Path) -> impl FnOnce(std::io::Error) -> StoreError + '_ {
        move |source| StoreError::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}

/// Which backend a dataset uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Format {
    Parquet,
    Sqlite,
}

crate::names::named!(
    Format,
    "format",
    "parquet" => Format::Parquet,
    "sqlite" => Format::Sqlite,
);

impl Format {
    /// The backend of an existing dataset: a directory with a manifest, or an SQLite file.
    pub fn detect(path: &Path) -> Option<Format> {
        if path.join(manifest::MANIFEST).is_file() {
            return Some(Format::Parquet);
        }
        crate::sqlite_file::is_sqlite(path)
            .ok()?
            .then_some(Format::Sqlite)
    }
}

/// A recording being written: frames stream in, then the rest commits it.
pub trait RecordingWriter {
    /// Appends frame `index` (frames arrive in index order).
    fn write_frame(&mut self, index: u32, bytes: &[u8]) -> Result<(), StoreError>;
    /// Writes the ticks and makes the recording visible, atomically. The ticks come apart
    /// from `recording` (whose own are then empty) when an import spooled them.
    fn commit(
        self: Box<Self>,
        recording: &Recording,
        ticks: &dyn TickRows,
    ) -> Result<(), StoreError>;
}

/// What [`TickRows`] hands a block of ticks to: the ticks `range` of a `Ticks`.
pub type TickBlocks<'a> = dyn FnMut(&Ticks, Range<usize>) -> Result<(), StoreError> + 'a;

/// A recording's ticks as a store writes them, a block at a time: in memory ([`Ticks`]), or
/// in the file an import spooled them to ([`TickSpool`]).
pub trait TickRows {
    fn len(&self) -> usize;

    fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Hands `f` the ticks `rows` (within `0..len()`).
    fn with_rows(&self, rows: Range<usize>, f: &mut TickBlocks<'_>) -> Result<(), StoreError>;

    /// Hands `f` every tick in order, at most `rows` at a time.
    fn each_block(&self, rows: usize, f: &mut TickBlocks<'_>) -> Result<(), StoreError> {
        let rows = rows.max(1);
        for start in (0..self.len()).step_by(rows) {
            self.with_rows(start..(start + rows).min(self.len()), f)?;
        }
        Ok(())
    }
}

impl TickRows for Ticks {
    fn len(&self) -> usize {
        Ticks::len(self)
    }

    fn with_rows(&self, rows: Range<usize>, f: &mut TickBlocks<'_>) -> Result<(), StoreError> {
        f(self, rows)
    }
}

/// A dataset open for appending recordings.
pub trait DatasetWriter: Send + Sync {
    /// The name of a recording already imported from a bag with this content hash.
    fn imported(&self, source_hash: &str) -> Result<Option<String>, StoreError>;
    /// Starts writing `recording` (its metadata final, frames to follow); `force` replaces
    /// a recording of the same source.
    fn begin(
        &self,
        recording: &Recording,
        force: bool,
    ) -> Result<Box<dyn RecordingWriter + '_>, StoreError>;
    /// How frames must be encoded for this store.
    fn frame_encoding(&self) -> crate::frame::FrameEncoding;
    /// Where an import spools ticks until the commit: beside the dataset, on its disk.
    fn spool_dir(&self) -> PathBuf;
}

/// `base`, or `base-2`, `base-3`, ...: the first name `taken` says is free (two bags with
/// the same file name become two recordings).
fn unique_name<E>(base: &str, mut taken: impl FnMut(&str) -> Result<bool, E>) -> Result<String, E> {
    let mut name = base.to_string();
    let mut k = 2;
    while taken(&name)? {
        name = format!("{base}-{k}");
        k += 1;
    }
    Ok(name)
}

/// Opens (creating if needed) a dataset for writing.
pub fn create(
    path: &Path,
    format: Format,
    jpeg_quality: u8,
) -> Result<Box<dyn DatasetWriter>, StoreError> {
    Ok(match format {
        Format::Parquet => Box::new(parquet::ParquetWriter::open(path, jpeg_quality)?),
        Format::Sqlite => Box::new(sqlite::SqliteWriter::open(path)?),
    })
}

/// Joint angles in SoccerDiffusion's storage convention: `(a + 3pi) mod 2pi`, in [0, 2pi).
pub fn shift_angle(a: f64) -> f64 {
    let tau = std::f64::consts::TAU;
    let s = (a + 3.0 * std::f64::consts::PI).rem_euclid(tau);
    if s >= tau {
        0.0
    } else {
        s
    }
}

/// The inverse of [`shift_angle`], into (-pi, pi].
pub fn unshift_angle(s: f64) -> f64 {
    let a = s - std::f64::consts::PI;
    if a <= -std::f64::consts::PI {
        a + std::f64::consts::TAU
    } else {
        a
    }
}

/// Writes `bytes` to `path` through a temporary file, fsynced and renamed.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), StoreError> {
    let tmp = path.with_extension("tmp");
    {
        use std::io::Write;
        let mut f = std::fs::File::create(&tmp).map_err(StoreError::io(&tmp))?;
        f.write_all(bytes).map_err(StoreError::io(&tmp))?;
        f.sync_all().map_err(StoreError::io(&tmp))?;
    }
    crate::faults::point("before-rename");
    std::fs::rename(&tmp, path).map_err(StoreError::io(path))?;
    // A bare file name's parent is "", which is the working directory.
    let dir = path.parent().filter(|d| !d.as_os_str().is_empty());
    sync_dir(dir.unwrap_or(Path::new(".")))
}

/// Makes a rename durable.
pub fn sync_dir(dir: &Path) -> Result<(), StoreError> {
    std::fs::File::open(dir)
        .and_then(|d| d.sync_all())
        .map_err(StoreError::io(dir))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn angle_shift_round_trips() {
        for a in [-3.1, -1.0, 0.0, 0.5, 3.0, std::f64::consts::PI] {
            let s = shift_angle(a);
            assert!((0.0..std::f64::consts::TAU).contains(&s));
            assert!((unshift_angle(s) - a).abs() < 1e-12, "{a}");
        }
        assert_eq!(shift_angle(0.0), std::f64::consts::PI);
    }
}
