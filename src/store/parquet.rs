//! Parquet shards: per recording `ticks.parquet` (50 Hz) and `frames.parquet` (the kept
//! camera frames at their own times, JPEG), zstd, in `recordings/<name>/`, indexed by
//! `manifest.json`. Readable by pyarrow, DuckDB and Polars with no soccerdata code.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use arrow_array::{
    Array, ArrayRef, BinaryArray, Float64Array, Int32Array, Int64Array, RecordBatch, StringArray,
};
use arrow_schema::{DataType, Field, Schema, SchemaRef};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::arrow::ArrowWriter;
use parquet::basic::{Compression, ZstdLevel};
use parquet::file::properties::WriterProperties;

use super::manifest::{Entry, Manifest, Rows, Stats};
use super::{sync_dir, DatasetWriter, RecordingWriter, StoreError, TickRows};
use crate::frame::FrameEncoding;
use crate::joints::{CANONICAL_JOINTS, JOINT_COUNT};
use crate::recording::{GameState, Recording, Ticks};

pub const TICKS: &str = "ticks.parquet";
pub const FRAMES: &str = "frames.parquet";
/// One minute of ticks per row group: a 2 s window touches at most two.
const TICK_ROW_GROUP: usize = 3000;
/// Frames per row group (about 2 MB of JPEG): a 1 s window of images reads one or two.
const FRAME_ROW_GROUP: usize = 32;

pub fn ticks_schema() -> SchemaRef {
    let mut fields = vec![Field::new("time_ns", DataType::Int64, false)];
    for j in CANONICAL_JOINTS {
        fields.push(Field::new(format!("state_{j}"), DataType::Float64, false));
    }
    for j in CANONICAL_JOINTS {
        fields.push(Field::new(format!("command_{j}"), DataType::Float64, false));
    }
    for c in ["qx", "qy", "qz", "qw", "roll", "pitch"] {
        fields.push(Field::new(c, DataType::Float64, false));
    }
    fields.push(Field::new("game_state", DataType::Utf8, false));
    Arc::new(Schema::new(fields))
}

pub fn frames_schema() -> SchemaRef {
    Arc::new(Schema::new(vec![
        Field::new("frame", DataType::Int32, false),
        Field::new("time_ns", DataType::Int64, false),
        Field::new("jpeg", DataType::Binary, false),
    ]))
}

fn props(row_group: usize) -> WriterProperties {
    WriterProperties::builder()
        .set_compression(Compression::ZSTD(ZstdLevel::try_new(3).unwrap_or_default()))
        // JPEG bytes do not compress: spend no time trying.
        .set_column_compression(
            parquet::schema::types::ColumnPath::from("jpeg"),
            Compression::UNCOMPRESSED,
        )
        .set_column_dictionary_enabled(parquet::schema::types::ColumnPath::from("jpeg"), false)
        .set_max_row_group_row_count(Some(row_group))
        .build()
}

pub(crate) fn perr(path: &Path) -> impl FnOnce(parquet::errors::ParquetError) -> StoreError + '_ {
    move |source| StoreError::Parquet {
        path: path.to_path_buf(),
        source,
    }
}

pub(crate) fn aerr(path: &Path) -> impl FnOnce(arrow_schema::ArrowError) -> StoreError + '_ {
    move |source| StoreError::Arrow {
        path: path.to_path_buf(),
        source,
    }
}

/// Writes `ticks` to `path`, a row group at a time (so only one group's columns are built),
/// and gives their statistics for the manifest, summed in the same pass.
fn write_ticks(path: &Path, ticks: &dyn TickRows) -> Result<Stats, StoreError> {
    let file = File::create(path).map_err(StoreError::io(path))?;
    let schema = ticks_schema();
    let mut w = ArrowWriter::try_new(file, schema.clone(), Some(props(TICK_ROW_GROUP)))
        .map_err(perr(path))?;
    let mut stats = TickStats::default();
    ticks.each_block(TICK_ROW_GROUP, &mut |ticks, rows| {
        stats.add(ticks, rows.clone());
        let batch =
            RecordBatch::try_new(schema.clone(), ticks_columns(ticks, rows)).map_err(aerr(path))?;
        w.write(&batch).map_err(perr(path))
    })?;
    let file = w.into_inner().map_err(perr(path))?;
    file.sync_all().map_err(StoreError::io(path))?;
    Ok(stats.finish(ticks.len()))
}

fn ticks_columns(t: &Ticks, rows: std::ops::Range<usize>) -> Vec<ArrayRef> {
    let time = &t.time_ns[rows.clone()];
    let state = &t.joint_state[rows.clone()];
    let command = &t.joint_command[rows.clone()];
    let orientation = &t.orientation[rows.clone()];
    let mut cols: Vec<ArrayRef> = vec![Arc::new(Int64Array::from(time.to_vec()))];
    for j in 0..JOINT_COUNT {
        cols.push(Arc::new(Float64Array::from_iter_values(
            state.iter().map(|r| r[j]),
        )));
    }
    for j in 0..JOINT_COUNT {
        cols.push(Arc::new(Float64Array::from_iter_values(
            command.iter().map(|r| r[j]),
        )));
    }
    for c in 0..4 {
        cols.push(Arc::new(Float64Array::from_iter_values(
            orientation.iter().map(|q| q[c]),
        )));
    }
    cols.push(Arc::new(Float64Array::from(t.roll[rows.clone()].to_vec())));
    cols.push(Arc::new(Float64Array::from(t.pitch[rows.clone()].to_vec())));
    cols.push(Arc::new(StringArray::from_iter_values(
        t.game_state[rows].iter().map(|g| g.as_str()),
    )));
    cols
}

/// Summary statistics for the manifest, a block of ticks at a time.
struct TickStats {
    /// Per joint, states' and commands' sums from -0.0 in tick order, as `Iterator::sum` adds.
    sums: [[f64; JOINT_COUNT]; 2],
    game_state_ticks: std::collections::BTreeMap<String, u64>,
    /// The first and last tick's times.
    span: Option<(i64, i64)>,
}

impl Default for TickStats {
    fn default() -> Self {
        TickStats {
            sums: [[-0.0; JOINT_COUNT]; 2],
            game_state_ticks: Default::default(),
            span: None,
        }
    }
}

impl TickStats {
    /// Takes in the ticks `rows` of `t`, which follow those taken before.
    fn add(&mut self, t: &Ticks, rows: std::ops::Range<usize>) {
        for (sum, column) in self.sums.iter_mut().zip([&t.joint_state, &t.joint_command]) {
            for row in &column[rows.clone()] {
                sum.iter_mut().zip(row).for_each(|(s, v)| *s += v);
            }
        }
        for g in &t.game_state[rows.clone()] {
            *self
                .game_state_ticks
                .entry(g.as_str().to_string())
                .or_insert(0) += 1;
        }
        let times = &t.time_ns[rows];
        if let (Some(&first), Some(&last)) = (times.first(), times.last()) {
            self.span = Some((self.span.map_or(first, |s| s.0), last));
        }
    }

    /// The statistics of all `n` ticks taken in.
    fn finish(self, n: usize) -> Stats {
        let n = n.max(1) as f64;
        let [state, command] = self.sums.map(|s| s.iter().map(|v| v / n).collect());
        Stats {
            first_tick_ns: self.span.map_or(0, |s| s.0),
            last_tick_ns: self.span.map_or(0, |s| s.1),
            joint_state_mean: state,
            joint_command_mean: command,
            game_state_ticks: self.game_state_ticks,
        }
    }
}

/// A Parquet dataset open for appending.
pub struct ParquetWriter {
    dir: PathBuf,
    manifest: Mutex<Manifest>,
}

impl ParquetWriter {
    pub fn open(dir: &Path, jpeg_quality: u8) -> Result<Self, StoreError> {
        let recordings = dir.join("recordings");
        std::fs::create_dir_all(&recordings).map_err(StoreError::io(&recordings))?;
        let manifest = if dir.join(super::manifest::MANIFEST).is_file() {
            Manifest::load(dir)?
        } else {
            let m = Manifest::new(jpeg_quality);
            m.save(dir)?;
            m
        };
        // Leftovers of an interrupted import: never listed, safe to remove.
        for e in std::fs::read_dir(&recordings)
            .map_err(StoreError::io(&recordings))?
            .flatten()
        {
            let name = e.file_name().to_string_lossy().into_owned();
            if name.ends_with(".partial") || name.ends_with(".old") {
                let _ = std::fs::remove_dir_all(e.path());
            }
        }
        Ok(ParquetWriter {
            dir: dir.to_path_buf(),
            manifest: Mutex::new(manifest),
        })
    }

    fn manifest(&self) -> std::sync::MutexGuard<'_, Manifest> {
        self.manifest.lock().unwrap_or_else(|p| p.into_inner())
    }
}

impl DatasetWriter for ParquetWriter {
    fn imported(&self, source_hash: &str) -> Result<Option<String>, StoreError> {
        Ok(self
            .manifest()
            .recordings
            .iter()
            .find(|e| e.meta.source_hash == source_hash)
            .map(|e| e.meta.name.clone()))
    }

    fn begin(
        &self,
        rec: &Recording,
        force: bool,
    ) -> Result<Box<dyn RecordingWriter + '_>, StoreError> {
        let name = {
            let m = self.manifest();
            let taken = |n: &str| {
                m.recordings.iter().any(|e| {
                    e.meta.name == n && !(force && e.meta.source_hash == rec.meta.source_hash)
                })
            };
            super::unique_name(&rec.meta.name, |n| Ok::<_, StoreError>(taken(n)))?
        };
        let partial = self
            .dir
            .join("recordings")
            .join(format!(".{name}.{}.partial", std::process::id()));
        let _ = std::fs::remove_dir_all(&partial);
        std::fs::create_dir_all(&partial).map_err(StoreError::io(&partial))?;
        let path = partial.join(FRAMES);
        let file = File::create(&path).map_err(StoreError::io(&path))?;
        let frames = ArrowWriter::try_new(file, frames_schema(), Some(props(FRAME_ROW_GROUP)))
            .map_err(perr(&path))?;
        Ok(Box::new(ParquetRecording {
            dataset: self,
            name,
            partial,
            frames: Some(frames),
            frame_times: rec.frame_times_ns.clone(),
            buffered: (Vec::new(), Vec::new()),
            written: 0,
        }))
    }

    fn frame_encoding(&self) -> FrameEncoding {
        FrameEncoding::Jpeg(self.manifest().frames.jpeg_quality)
    }

    fn spool_dir(&self) -> PathBuf {
        self.dir.join("recordings")
    }
}

struct ParquetRecording<'a> {
    dataset: &'a ParquetWriter,
    name: String,
    partial: PathBuf,
    frames: Option<ArrowWriter<File>>,
    frame_times: Vec<i64>,
    /// Frames waiting for a full row group: indexes and bytes.
    buffered: (Vec<i32>, Vec<Vec<u8>>),
    written: u64,
}

impl ParquetRecording<'_> {
    fn flush_frames(&mut self) -> Result<(), StoreError> {
        if self.buffered.0.is_empty() {
            return Ok(());
        }
        let path = self.partial.join(FRAMES);
        let (idx, bytes) = std::mem::take(&mut self.buffered);
        let times: Vec<i64> = idx
            .iter()
            .map(|&i| self.frame_times.get(i as usize).copied().unwrap_or(0))
            .collect();
        let batch = RecordBatch::try_new(
            frames_schema(),
            vec![
                Arc::new(Int32Array::from(idx)),
                Arc::new(Int64Array::from(times)),
                Arc::new(BinaryArray::from_iter_values(bytes.iter())),
            ],
        )
        .map_err(aerr(&path))?;
        if let Some(w) = self.frames.as_mut() {
            w.write(&batch).map_err(perr(&path))?;
            w.flush().map_err(perr(&path))?;
        }
        Ok(())
    }
}

impl RecordingWriter for ParquetRecording<'_> {
    fn write_frame(&mut self, index: u32, bytes: &[u8]) -> Result<(), StoreError> {
        crate::faults::point("frame");
        self.buffered.0.push(index as i32);
        self.buffered.1.push(bytes.to_vec());
        self.written += 1;
        if self.buffered.0.len() >= FRAME_ROW_GROUP {
            self.flush_frames()?;
        }
        Ok(())
    }

    fn commit(
        mut self: Box<Self>,
        rec: &Recording,
        ticks: &dyn TickRows,
    ) -> Result<(), StoreError> {
        self.flush_frames()?;
        let frames_path = self.partial.join(FRAMES);
        if let Some(w) = self.frames.take() {
            let f = w.into_inner().map_err(perr(&frames_path))?;
            f.sync_all().map_err(StoreError::io(&frames_path))?;
        }
        let stats = write_ticks(&self.partial.join(TICKS), ticks)?;
        sync_dir(&self.partial)?;
        crate::faults::point("files-written");
        let recordings = self.dataset.dir.join("recordings");
        let final_dir = recordings.join(&self.name);
        let mut m = self.dataset.manifest();
        if final_dir.exists() {
            let old = recordings.join(format!(".{}.old", self.name));
            let _ = std::fs::remove_dir_all(&old);
            std::fs::rename(&final_dir, &old).map_err(StoreError::io(&final_dir))?;
        }
        std::fs::rename(&self.partial, &final_dir).map_err(StoreError::io(&final_dir))?;
        sync_dir(&recordings)?;
        crate::faults::point("renamed");
        let mut meta = rec.meta.clone();
        meta.name = self.name.clone();
        let entry = Entry {
            path: format!("recordings/{}", self.name),
            rows: Rows {
                ticks: ticks.len() as u64,
                frames: self.written,
            },
            stats,
            still: None,
            embedding: None,
            meta,
        };
        m.recordings
            .retain(|e| e.meta.name != self.name && e.meta.source_hash != rec.meta.source_hash);
        m.recordings.push(entry);
        // A recording written now lacks version 1's `images.parquet`.
        m.format_version = super::FORMAT_VERSION;
        m.save(&self.dataset.dir)?;
        let _ = std::fs::remove_dir_all(recordings.join(format!(".{}.old", self.name)));
        Ok(())
    }
}

fn batches(path: &Path) -> Result<Vec<RecordBatch>, StoreError> {
    let file = File::open(path).map_err(StoreError::io(path))?;
    let reader = ParquetRecordBatchReaderBuilder::try_new(file)
        .map_err(perr(path))?
        .build()
        .map_err(perr(path))?;
    reader.map(|b| b.map_err(aerr(path))).collect()
}

fn column<'b, T: 'static>(
    batch: &'b RecordBatch,
    name: &str,
    path: &Path,
) -> Result<&'b T, StoreError> {
    batch
        .column_by_name(name)
        .and_then(|c| c.as_any().downcast_ref::<T>())
        .ok_or_else(|| StoreError::Invalid {
            path: path.to_path_buf(),
            reason: format!("column {name} missing or mistyped"),
        })
}

/// Reads a recording's ticks and frame times back (the frames stay on disk).
pub fn load(dataset: &Path, entry: &Entry) -> Result<Recording, StoreError> {
    let dir = dataset.join(&entry.path);
    let mut ticks = Ticks::default();
    let path = dir.join(TICKS);
    for b in batches(&path)? {
        ticks
            .time_ns
            .extend(column::<Int64Array>(&b, "time_ns", &path)?.values());
        let n = b.num_rows();
        let mut state = vec![[0.0; JOINT_COUNT]; n];
        let mut command = vec![[0.0; JOINT_COUNT]; n];
        for (j, name) in CANONICAL_JOINTS.iter().enumerate() {
            let s = column::<Float64Array>(&b, &format!("state_{name}"), &path)?;
            let c = column::<Float64Array>(&b, &format!("command_{name}"), &path)?;
            for i in 0..n {
                state[i][j] = s.value(i);
                command[i][j] = c.value(i);
            }
        }
        ticks.joint_state.extend(state);
        ticks.joint_command.extend(command);
        let q: Vec<&Float64Array> = ["qx", "qy", "qz", "qw"]
            .iter()
            .map(|c| column::<Float64Array>(&b, c, &path))
            .collect::<Result<_, _>>()?;
        for i in 0..n {
            ticks
                .orientation
                .push([q[0].value(i), q[1].value(i), q[2].value(i), q[3].value(i)]);
        }
        ticks
            .roll
            .extend(column::<Float64Array>(&b, "roll", &path)?.values());
        ticks
            .pitch
            .extend(column::<Float64Array>(&b, "pitch", &path)?.values());
        let g = column::<StringArray>(&b, "game_state", &path)?;
        for i in 0..n {
            ticks
                .game_state
                .push(GameState::parse(g.value(i)).unwrap_or(GameState::Unknown));
        }
    }
    let mut frame_times_ns = Vec::new();
    let path = dir.join(FRAMES);
    let file = File::open(&path).map_err(StoreError::io(&path))?;
    let builder = ParquetRecordBatchReaderBuilder::try_new(file).map_err(perr(&path))?;
    let mask = parquet::arrow::ProjectionMask::columns(builder.parquet_schema(), ["time_ns"]);
    for b in builder.with_projection(mask).build().map_err(perr(&path))? {
        let b = b.map_err(aerr(&path))?;
        frame_times_ns.extend(column::<Int64Array>(&b, "time_ns", &path)?.values());
    }
    Ok(Recording {
        meta: entry.meta.clone(),
        ticks,
        frame_times_ns,
        frame_ordinals: Vec::new(),
    })
}

/// Frames per row group in `frames.parquet` (frame `f` is in row group `f / FRAMES_PER_GROUP`).
pub const FRAMES_PER_GROUP: usize = FRAME_ROW_GROUP;

/// Reads one row group of `frames.parquet`: frames `[g * 32, g * 32 + 32)`.
pub fn load_frame_group(
    dataset: &Path,
    entry: &Entry,
    group: usize,
) -> Result<Vec<Vec<u8>>, StoreError> {
    let path = dataset.join(&entry.path).join(FRAMES);
    let file = File::open(&path).map_err(StoreError::io(&path))?;
    let builder = ParquetRecordBatchReaderBuilder::try_new(file).map_err(perr(&path))?;
    if group >= builder.metadata().num_row_groups() {
        return Err(StoreError::Invalid {
            path,
            reason: format!("no row group {group}"),
        });
    }
    let mut out = Vec::new();
    for b in builder
        .with_row_groups(vec![group])
        .build()
        .map_err(perr(&path))?
    {
        let b = b.map_err(aerr(&path))?;
        let j = column::<BinaryArray>(&b, "jpeg", &path)?;
        out.extend((0..b.num_rows()).map(|i| j.value(i).to_vec()));
    }
    Ok(out)
}
