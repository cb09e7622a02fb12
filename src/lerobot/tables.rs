//! The Parquet files of a LeRobot export: the rows (`data/`), one row per episode
//! (`meta/episodes/`) and the tasks (`meta/tasks.parquet`), in the column types LeRobot's
//! own writer gives them (pyarrow from Python values, snappy).

use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::builder::{
    FixedSizeListBuilder, Float32Builder, Float64Builder, Int64Builder, ListBuilder, StringBuilder,
};
use arrow_array::{ArrayRef, Float32Array, Float64Array, Int64Array, RecordBatch, StringArray};
use arrow_schema::{DataType, Field, Schema, SchemaRef};
use parquet::arrow::ArrowWriter;
use parquet::basic::Compression;
use parquet::file::properties::WriterProperties;

use super::features::{chunked, next_file, Column, DATA_FILE_MB};
use super::stats::FeatureStats;
use super::LeRobotError;
use crate::store::{aerr, perr};

fn props() -> WriterProperties {
    WriterProperties::builder()
        .set_compression(Compression::SNAPPY)
        .build()
}

/// The rows' schema: `datasets`' `Sequence(length=n)` is a fixed-size list, `Value` a plain
/// column.
fn data_schema() -> SchemaRef {
    let fields: Vec<Field> = Column::ALL
        .iter()
        .map(|c| {
            let t = if c.is_vector() {
                DataType::FixedSizeList(
                    Arc::new(Field::new("item", DataType::Float32, true)),
                    c.dims() as i32,
                )
            } else if *c == Column::Timestamp {
                DataType::Float32
            } else {
                DataType::Int64
            };
            Field::new(c.key(), t, true)
        })
        .collect();
    Arc::new(Schema::new(fields))
}

/// A block of rows, column by column: vectors row-major, `dims` values a row.
#[derive(Debug, Default)]
pub struct Rows {
    pub columns: Vec<Vec<f64>>,
}

impl Rows {
    pub fn new() -> Self {
        Rows {
            columns: vec![Vec::new(); Column::ALL.len()],
        }
    }

    pub fn column(&self, c: Column) -> &[f64] {
        &self.columns[c as usize]
    }

    pub fn push(&mut self, c: Column, values: &[f64]) {
        self.columns[c as usize].extend_from_slice(values);
    }

    fn len(&self) -> usize {
        self.columns[Column::FrameIndex as usize].len()
    }

    fn arrays(&self) -> Vec<ArrayRef> {
        Column::ALL
            .iter()
            .map(|c| -> ArrayRef {
                let v = self.column(*c);
                if c.is_vector() {
                    let mut b = FixedSizeListBuilder::new(Float32Builder::new(), c.dims() as i32);
                    for row in v.chunks_exact(c.dims()) {
                        for x in row {
                            b.values().append_value(*x as f32);
                        }
                        b.append(true);
                    }
                    Arc::new(b.finish())
                } else if *c == Column::Timestamp {
                    Arc::new(Float32Array::from_iter_values(v.iter().map(|x| *x as f32)))
                } else {
                    Arc::new(Int64Array::from_iter_values(v.iter().map(|x| *x as i64)))
                }
            })
            .collect()
    }
}

/// `data/chunk-*/file-*.parquet`, written an episode at a time; an episode starts a new file
/// when the current one would pass [`DATA_FILE_MB`], as LeRobot's writer decides.
pub struct DataFiles {
    root: PathBuf,
    at: (u64, u64),
    open: Option<(PathBuf, ArrowWriter<File>)>,
    /// Rows in the open file.
    rows: u64,
    pub bytes: u64,
}

impl DataFiles {
    pub fn new(root: &Path) -> Self {
        DataFiles {
            root: root.to_path_buf(),
            at: (0, 0),
            open: None,
            rows: 0,
            bytes: 0,
        }
    }

    /// Where an episode of `rows` rows goes: (chunk, file).
    pub fn begin_episode(&mut self, rows: u64) -> Result<(u64, u64), LeRobotError> {
        if let Some((_, w)) = &self.open {
            let size = w.bytes_written() as f64;
            let per_row = size / self.rows.max(1) as f64;
            if size + per_row * rows as f64 >= (DATA_FILE_MB << 20) as f64 {
                self.close()?;
                self.at = next_file(self.at);
            }
        }
        if self.open.is_none() {
            let path = self
                .root
                .join(chunked("data", self.at.0, self.at.1, "parquet"));
            if let Some(dir) = path.parent() {
                std::fs::create_dir_all(dir).map_err(LeRobotError::io(dir))?;
            }
            let file = File::create(&path).map_err(LeRobotError::io(&path))?;
            let w =
                ArrowWriter::try_new(file, data_schema(), Some(props())).map_err(perr(&path))?;
            self.open = Some((path, w));
            self.rows = 0;
        }
        Ok(self.at)
    }

    pub fn write(&mut self, rows: &Rows) -> Result<(), LeRobotError> {
        let Some((path, w)) = self.open.as_mut() else {
            return Ok(());
        };
        let batch = RecordBatch::try_new(data_schema(), rows.arrays()).map_err(aerr(path))?;
        w.write(&batch).map_err(perr(path))?;
        self.rows += rows.len() as u64;
        Ok(())
    }

    /// Ends an episode's rows: its row groups are written, so the file's size is known.
    pub fn end_episode(&mut self) -> Result<(), LeRobotError> {
        if let Some((path, w)) = self.open.as_mut() {
            w.flush().map_err(perr(path))?;
        }
        Ok(())
    }

    pub fn close(&mut self) -> Result<(), LeRobotError> {
        if let Some((path, w)) = self.open.take() {
            let file = w.into_inner().map_err(perr(&path))?;
            file.sync_all().map_err(LeRobotError::io(&path))?;
            self.bytes += file.metadata().map_err(LeRobotError::io(&path))?.len();
        }
        Ok(())
    }
}

/// Where one camera's frames of an episode lie.
#[derive(Debug, Clone, PartialEq)]
pub struct VideoSpan {
    pub key: String,
    pub at: (u64, u64),
    pub from_timestamp: f64,
    pub to_timestamp: f64,
}

/// One row of `meta/episodes/`.
#[derive(Debug, Clone)]
pub struct Episode {
    pub index: u64,
    pub tasks: Vec<String>,
    pub length: u64,
    pub data_at: (u64, u64),
    pub from_index: u64,
    pub to_index: u64,
    pub videos: Vec<VideoSpan>,
    /// Per feature: its key, statistics, and whether it is an image.
    pub stats: Vec<(String, FeatureStats, bool)>,
}

/// `meta/episodes/chunk-000/file-000.parquet`: columns in the order LeRobot's recorder
/// writes them (its stats columns `stats/<feature>/<statistic>` included).
pub fn write_episodes(path: &Path, episodes: &[Episode]) -> Result<(), LeRobotError> {
    let mut cols: Vec<(String, ArrayRef)> = Vec::new();
    let ints = |f: &dyn Fn(&Episode) -> u64| -> ArrayRef {
        Arc::new(Int64Array::from_iter_values(
            episodes.iter().map(|e| f(e) as i64),
        ))
    };
    cols.push(("episode_index".into(), ints(&|e| e.index)));
    let mut tasks = ListBuilder::new(StringBuilder::new());
    for e in episodes {
        for t in &e.tasks {
            tasks.values().append_value(t);
        }
        tasks.append(true);
    }
    cols.push(("tasks".into(), Arc::new(tasks.finish())));
    cols.push(("length".into(), ints(&|e| e.length)));
    cols.push(("data/chunk_index".into(), ints(&|e| e.data_at.0)));
    cols.push(("data/file_index".into(), ints(&|e| e.data_at.1)));
    cols.push(("dataset_from_index".into(), ints(&|e| e.from_index)));
    cols.push(("dataset_to_index".into(), ints(&|e| e.to_index)));
    let video_keys: Vec<String> = episodes
        .first()
        .map(|e| e.videos.iter().map(|v| v.key.clone()).collect())
        .unwrap_or_default();
    for (k, key) in video_keys.iter().enumerate() {
        let span = |e: &Episode| e.videos.get(k).cloned();
        cols.push((
            format!("videos/{key}/chunk_index"),
            ints(&|e| span(e).map_or(0, |s| s.at.0)),
        ));
        cols.push((
            format!("videos/{key}/file_index"),
            ints(&|e| span(e).map_or(0, |s| s.at.1)),
        ));
        let floats = |f: &dyn Fn(&VideoSpan) -> f64| -> ArrayRef {
            Arc::new(Float64Array::from_iter_values(
                episodes.iter().map(|e| span(e).map_or(0.0, |s| f(&s))),
            ))
        };
        cols.push((
            format!("videos/{key}/from_timestamp"),
            floats(&|s| s.from_timestamp),
        ));
        cols.push((
            format!("videos/{key}/to_timestamp"),
            floats(&|s| s.to_timestamp),
        ));
    }
    // stats/<feature>/<statistic>, in the first episode's order.
    if let Some(first) = episodes.first() {
        for (f, (key, stats, image)) in first.stats.iter().enumerate() {
            // Each episode's statistics of this feature, named, once.
            let named: Vec<_> = episodes.iter().map(|e| e.stats[f].1.named()).collect();
            for (s, (name, _)) in stats.named().iter().enumerate() {
                let values = |e: usize| named[e][s].1.clone();
                let array: ArrayRef = if *name == "count" {
                    let mut b = ListBuilder::new(Int64Builder::new());
                    for e in episodes {
                        b.values().append_value(e.stats[f].1.count as i64);
                        b.append(true);
                    }
                    Arc::new(b.finish())
                } else if *image {
                    // Shape (3, 1, 1): a list of channels, each [[v]].
                    let mut b =
                        ListBuilder::new(ListBuilder::new(ListBuilder::new(Float64Builder::new())));
                    for e in 0..episodes.len() {
                        for v in values(e) {
                            let channel = b.values();
                            channel.values().values().append_value(v);
                            channel.values().append(true);
                            channel.append(true);
                        }
                        b.append(true);
                    }
                    Arc::new(b.finish())
                } else {
                    let mut b = ListBuilder::new(Float64Builder::new());
                    for e in 0..episodes.len() {
                        b.values().append_slice(&values(e));
                        b.append(true);
                    }
                    Arc::new(b.finish())
                };
                cols.push((format!("stats/{key}/{name}"), array));
            }
        }
    }
    // One metadata file holds every episode (a row each, far under LeRobot's 100 MB).
    cols.push(("meta/episodes/chunk_index".into(), ints(&|_| 0)));
    cols.push(("meta/episodes/file_index".into(), ints(&|_| 0)));
    let fields: Vec<Field> = cols
        .iter()
        .map(|(name, a)| Field::new(name, a.data_type().clone(), true))
        .collect();
    let arrays = cols.into_iter().map(|(_, a)| a).collect();
    write_table(path, Arc::new(Schema::new(fields)), arrays)
}

/// `meta/tasks.parquet`: `task_index` with the task strings as the pandas index, as
/// `pandas.DataFrame.to_parquet` writes it (LeRobot reads it with `pd.read_parquet`).
pub fn write_tasks(path: &Path, tasks: &[String]) -> Result<(), LeRobotError> {
    let pandas = serde_json::json!({
        "index_columns": ["task"],
        "column_indexes": [{"name": null, "field_name": null, "pandas_type": "unicode",
                            "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
             "numpy_type": "int64", "metadata": null},
            {"name": "task", "field_name": "task", "pandas_type": "unicode",
             "numpy_type": "object", "metadata": null},
        ],
        "attributes": {},
        "creator": {"library": "soccerdata", "version": env!("CARGO_PKG_VERSION")},
        "pandas_version": "2.2.0",
    });
    let schema = Schema::new(vec![
        Field::new("task_index", DataType::Int64, true),
        Field::new("task", DataType::Utf8, true),
    ])
    .with_metadata(std::collections::HashMap::from([(
        "pandas".to_string(),
        pandas.to_string(),
    )]));
    write_table(
        path,
        Arc::new(schema),
        vec![
            Arc::new(Int64Array::from_iter_values(0..tasks.len() as i64)),
            Arc::new(StringArray::from_iter_values(tasks)),
        ],
    )
}

fn write_table(path: &Path, schema: SchemaRef, arrays: Vec<ArrayRef>) -> Result<(), LeRobotError> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(LeRobotError::io(dir))?;
    }
    let batch = RecordBatch::try_new(schema.clone(), arrays).map_err(aerr(path))?;
    let file = File::create(path).map_err(LeRobotError::io(path))?;
    let mut w = ArrowWriter::try_new(file, schema, Some(props())).map_err(perr(path))?;
    w.write(&batch).map_err(perr(path))?;
    let file = w.into_inner().map_err(perr(path))?;
    file.sync_all().map_err(LeRobotError::io(path))
}
