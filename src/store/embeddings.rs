//! Stored frame features: one vector per camera frame, computed once by a frozen backbone
//! (`soccerdata embed`) so that training reads features instead of decoding and encoding
//! pixels. Parquet: `recordings/<name>/embedding.parquet` (`frame`, `embedding`) and the
//! record in the manifest entry. SQLite: `Image.embedding`, float32 little-endian, as
//! SoccerDiffusion's later schema has it, and the record in `soccerdata_embedding`. Each
//! recording is written atomically: an interrupted run keeps every recording it finished.

use std::path::Path;
use std::sync::Arc;

use arrow_array::{Array, FixedSizeListArray, Float32Array, RecordBatch, UInt32Array};
use arrow_schema::{DataType, Field, Schema};
use rusqlite::OptionalExtension;

use super::manifest::Manifest;
use super::{Dataset, Format, StoreError};

const EMBEDDING: &str = "embedding.parquet";

/// Which backbone, with which weights, made a recording's features.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct EmbeddingInfo {
    /// `resnet18`, ...
    pub backbone: String,
    /// SHA-256 of the weights file, hex.
    pub weights_sha256: String,
    /// Floats per frame.
    pub dims: usize,
}

/// One recording's features as stored: `[frames, dims]` row-major, and their record
/// (`None` for a SoccerDiffusion database, which keeps none).
#[derive(Debug, Clone, PartialEq)]
pub struct Embeddings {
    pub info: Option<EmbeddingInfo>,
    pub dims: usize,
    pub features: Vec<f32>,
}

/// Stores `features` (`[frames, info.dims]`, every frame of recording `recording` in its
/// order) for the dataset `ds` was opened from, replacing any stored before.
pub fn save(
    ds: &Dataset,
    recording: usize,
    info: &EmbeddingInfo,
    features: &[f32],
) -> Result<(), StoreError> {
    let path = ds.path();
    let frames = ds.recordings()[recording].frame_times_ns.len();
    if features.len() != frames * info.dims {
        return Err(StoreError::Invalid {
            path: path.to_path_buf(),
            reason: format!(
                "{} floats of features for {frames} frames of {} dims",
                features.len(),
                info.dims
            ),
        });
    }
    let name = &ds.recordings()[recording].meta.name;
    match ds.format() {
        Format::Parquet => {
            let mut m = Manifest::load(path)?;
            let Some(e) = m.recordings.iter_mut().find(|e| &e.meta.name == name) else {
                return Err(StoreError::Invalid {
                    path: path.to_path_buf(),
                    reason: format!("the manifest has no recording {name}"),
                });
            };
            let dir = path.join(&e.path);
            write_parquet(&dir, info.dims, features)?;
            e.embedding = Some(info.clone());
            m.save(path)
        }
        Format::Sqlite => {
            let ids = ds.image_ids(recording).unwrap_or_default();
            let err = |source| StoreError::Sqlite {
                path: path.to_path_buf(),
                source,
            };
            let mut conn = super::sqlite::connect(path, rusqlite::OpenFlags::default())?;
            let tx = conn
                .transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)
                .map_err(err)?;
            if !has_embedding_column(&tx).map_err(err)? {
                tx.execute_batch("ALTER TABLE \"Image\" ADD COLUMN embedding BLOB")
                    .map_err(err)?;
            }
            tx.execute_batch(
                "CREATE TABLE IF NOT EXISTS soccerdata_embedding (recording_id INTEGER PRIMARY KEY REFERENCES \"Recording\" (_id), backbone TEXT NOT NULL, weights_sha256 TEXT NOT NULL, dims INTEGER NOT NULL)",
            )
            .map_err(err)?;
            {
                let mut st = tx
                    .prepare("UPDATE \"Image\" SET embedding = ?1 WHERE _id = ?2")
                    .map_err(err)?;
                for (id, row) in ids.iter().zip(features.chunks_exact(info.dims)) {
                    let bytes: Vec<u8> = row.iter().flat_map(|v| v.to_le_bytes()).collect();
                    st.execute(rusqlite::params![bytes, id]).map_err(err)?;
                }
            }
            let recording_id: i64 = tx
                .query_row(
                    "SELECT recording_id FROM \"Image\" WHERE _id = ?1",
                    [ids.first().copied().unwrap_or(-1)],
                    |r| r.get(0),
                )
                .optional()
                .map_err(err)?
                .unwrap_or(-1);
            tx.execute(
                "INSERT OR REPLACE INTO soccerdata_embedding (recording_id, backbone, weights_sha256, dims) VALUES (?1, ?2, ?3, ?4)",
                rusqlite::params![recording_id, info.backbone, info.weights_sha256, info.dims as i64],
            )
            .map_err(err)?;
            tx.commit().map_err(err)
        }
    }
}

/// Recording `recording`'s stored features; `None` unless every frame has one.
pub fn load(ds: &Dataset, recording: usize) -> Result<Option<Embeddings>, StoreError> {
    let path = ds.path();
    let frames = ds.recordings()[recording].frame_times_ns.len();
    let name = &ds.recordings()[recording].meta.name;
    match ds.format() {
        Format::Parquet => {
            let m = Manifest::load(path)?;
            let Some((e, info)) = m
                .recordings
                .iter()
                .find(|e| &e.meta.name == name)
                .and_then(|e| Some((e, e.embedding.clone()?)))
            else {
                return Ok(None);
            };
            let features = read_parquet(&path.join(&e.path).join(EMBEDDING), info.dims)?;
            Ok(
                (features.len() == frames * info.dims).then_some(Embeddings {
                    dims: info.dims,
                    info: Some(info),
                    features,
                }),
            )
        }
        Format::Sqlite => {
            let err = |source| StoreError::Sqlite {
                path: path.to_path_buf(),
                source,
            };
            let conn = super::sqlite::connect(path, rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY)?;
            if !has_embedding_column(&conn).map_err(err)? {
                return Ok(None);
            }
            let ids = ds.image_ids(recording).unwrap_or_default();
            let mut st = conn
                .prepare_cached("SELECT embedding FROM \"Image\" WHERE _id = ?1")
                .map_err(err)?;
            let mut features = Vec::new();
            let mut dims = None;
            for &id in ids {
                let blob: Option<Vec<u8>> = st.query_row([id], |r| r.get(0)).map_err(err)?;
                let Some(blob) = blob else {
                    return Ok(None);
                };
                if blob.len() % 4 != 0
                    || blob.is_empty()
                    || *dims.get_or_insert(blob.len() / 4) != blob.len() / 4
                {
                    return Err(StoreError::Invalid {
                        path: path.to_path_buf(),
                        reason: format!(
                            "Image {id}: an embedding of {} bytes, not float32s of one length",
                            blob.len()
                        ),
                    });
                }
                features.extend(
                    blob.chunks_exact(4)
                        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
                );
            }
            let Some(dims) = dims else {
                return Ok(None);
            };
            let has_record: bool = conn
                .query_row(
                    "SELECT count(*) FROM sqlite_master WHERE name = 'soccerdata_embedding'",
                    [],
                    |r| r.get::<_, i64>(0),
                )
                .map_err(err)?
                > 0;
            let info = if has_record {
                conn.query_row(
                    "SELECT e.backbone, e.weights_sha256, e.dims FROM soccerdata_embedding e JOIN \"Image\" i ON i.recording_id = e.recording_id WHERE i._id = ?1",
                    [ids.first().copied().unwrap_or(-1)],
                    |r| {
                        Ok(EmbeddingInfo {
                            backbone: r.get(0)?,
                            weights_sha256: r.get(1)?,
                            dims: r.get::<_, i64>(2)? as usize,
                        })
                    },
                )
                .optional()
                .map_err(err)?
            } else {
                None
            };
            Ok(Some(Embeddings {
                info,
                dims,
                features,
            }))
        }
    }
}

fn has_embedding_column(conn: &rusqlite::Connection) -> rusqlite::Result<bool> {
    let mut st = conn.prepare("SELECT name FROM pragma_table_info('Image')")?;
    let names = st.query_map([], |r| r.get::<_, String>(0))?;
    for n in names {
        if n? == "embedding" {
            return Ok(true);
        }
    }
    Ok(false)
}

/// `dir/embedding.parquet`, through a temporary file renamed into place.
fn write_parquet(dir: &Path, dims: usize, features: &[f32]) -> Result<(), StoreError> {
    let tmp = dir.join("embedding.parquet.tmp");
    let arrow = |source| StoreError::Arrow {
        path: tmp.clone(),
        source,
    };
    let parquet = |source| StoreError::Parquet {
        path: tmp.clone(),
        source,
    };
    let item = Arc::new(Field::new("item", DataType::Float32, false));
    let frames = (features.len() / dims.max(1)) as u32;
    let column = FixedSizeListArray::try_new(
        item.clone(),
        dims as i32,
        Arc::new(Float32Array::from(features.to_vec())),
        None,
    )
    .map_err(arrow)?;
    let schema = Arc::new(Schema::new(vec![
        Field::new("frame", DataType::UInt32, false),
        Field::new(
            "embedding",
            DataType::FixedSizeList(item, dims as i32),
            false,
        ),
    ]));
    let batch = RecordBatch::try_new(
        schema.clone(),
        vec![
            Arc::new(UInt32Array::from_iter_values(0..frames)),
            Arc::new(column),
        ],
    )
    .map_err(arrow)?;
    let file = std::fs::File::create(&tmp).map_err(StoreError::io(&tmp))?;
    let mut w = parquet::arrow::ArrowWriter::try_new(file, schema, None).map_err(parquet)?;
    w.write(&batch).map_err(parquet)?;
    let f = w.into_inner().map_err(parquet)?;
    f.sync_all().map_err(StoreError::io(&tmp))?;
    crate::faults::point("before-rename");
    std::fs::rename(&tmp, dir.join(EMBEDDING)).map_err(StoreError::io(dir))?;
    super::sync_dir(dir)
}

/// The features of `path`, in frame order (`frame` is checked to count up from zero).
fn read_parquet(path: &Path, dims: usize) -> Result<Vec<f32>, StoreError> {
    let invalid = |reason: String| StoreError::Invalid {
        path: path.to_path_buf(),
        reason,
    };
    let file = std::fs::File::open(path).map_err(StoreError::io(path))?;
    let reader = parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(file)
        .and_then(|b| b.build())
        .map_err(|source| StoreError::Parquet {
            path: path.to_path_buf(),
            source,
        })?;
    let mut features = Vec::new();
    let mut next = 0u32;
    for b in reader {
        let b = b.map_err(|source| StoreError::Arrow {
            path: path.to_path_buf(),
            source,
        })?;
        let frames = b
            .column_by_name("frame")
            .and_then(|c| c.as_any().downcast_ref::<UInt32Array>())
            .ok_or_else(|| invalid("no u32 column `frame`".into()))?;
        let list = b
            .column_by_name("embedding")
            .and_then(|c| c.as_any().downcast_ref::<FixedSizeListArray>())
            .filter(|l| l.value_length() as usize == dims)
            .ok_or_else(|| invalid(format!("no column `embedding` of {dims} floats")))?;
        let values = list
            .values()
            .as_any()
            .downcast_ref::<Float32Array>()
            .ok_or_else(|| invalid("`embedding` does not hold float32".into()))?;
        for (i, f) in frames.values().iter().enumerate() {
            if *f != next {
                return Err(invalid(format!("frame {f} where {next} was due")));
            }
            next += 1;
            let at = (list.offset() + i) * dims;
            features.extend_from_slice(&values.values()[at..at + dims]);
        }
    }
    Ok(features)
}
