//! Stored standing-still masks: `recordings/<name>/still.parquet` plus the rule in the
//! manifest entry (Parquet), or the `soccerdata_still` table (SQLite). Computed once by
//! `soccerdata filter`, read by the window server to skip still windows.

use std::path::Path;
use std::sync::Arc;

use arrow_array::{Array, BooleanArray, RecordBatch};
use arrow_schema::{DataType, Field, Schema};

use super::manifest::Manifest;
use super::{Format, StoreError};
use crate::still::StillRule;

const STILL: &str = "still.parquet";

/// The stored mask of one recording and the rule it was computed with.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StillInfo {
    pub rule: StillRule,
    pub still_windows: u64,
    pub windows: u64,
}

/// Stores masks by recording name (every recording of the dataset, in its order).
pub fn save(
    dataset: &Path,
    names: &[String],
    masks: &[Vec<bool>],
    rule: &StillRule,
) -> Result<(), StoreError> {
    match Format::detect(dataset) {
        Some(Format::Parquet) => {
            let mut m = Manifest::load(dataset)?;
            for (name, mask) in names.iter().zip(masks) {
                let Some(e) = m.recordings.iter_mut().find(|e| &e.meta.name == name) else {
                    continue;
                };
                let dir = dataset.join(&e.path);
                let tmp = dir.join("still.parquet.tmp");
                let schema = Arc::new(Schema::new(vec![Field::new(
                    "still",
                    DataType::Boolean,
                    false,
                )]));
                let batch = RecordBatch::try_new(
                    schema.clone(),
                    vec![Arc::new(BooleanArray::from(mask.clone()))],
                )
                .map_err(|source| StoreError::Arrow {
                    path: tmp.clone(),
                    source,
                })?;
                let file = std::fs::File::create(&tmp).map_err(StoreError::io(&tmp))?;
                let mut w =
                    parquet::arrow::ArrowWriter::try_new(file, schema, None).map_err(|source| {
                        StoreError::Parquet {
                            path: tmp.clone(),
                            source,
                        }
                    })?;
                w.write(&batch).map_err(|source| StoreError::Parquet {
                    path: tmp.clone(),
                    source,
                })?;
                let f = w.into_inner().map_err(|source| StoreError::Parquet {
                    path: tmp.clone(),
                    source,
                })?;
                f.sync_all().map_err(StoreError::io(&tmp))?;
                std::fs::rename(&tmp, dir.join(STILL)).map_err(StoreError::io(&dir))?;
                e.still = Some(StillInfo {
                    rule: *rule,
                    still_windows: mask.iter().filter(|s| **s).count() as u64,
                    windows: (e.rows.ticks as usize + 1).saturating_sub(rule.target) as u64,
                });
            }
            m.save(dataset)
        }
        Some(Format::Sqlite) => {
            let conn = super::sqlite::connect(dataset, rusqlite::OpenFlags::default())?;
            let err = |source| StoreError::Sqlite {
                path: dataset.to_path_buf(),
                source,
            };
            let recs = super::sqlite::list(&conn, dataset)?;
            conn.execute_batch(
                "BEGIN IMMEDIATE; CREATE TABLE IF NOT EXISTS soccerdata_still (recording_id INTEGER PRIMARY KEY REFERENCES \"Recording\" (_id), rule_json TEXT NOT NULL, mask BLOB NOT NULL);",
            )
            .map_err(err)?;
            for (name, mask) in names.iter().zip(masks) {
                let Some(r) = recs.iter().find(|r| &r.meta.name == name) else {
                    continue;
                };
                let bytes: Vec<u8> = mask.iter().map(|&s| s as u8).collect();
                let rule_json = serde_json::to_string(rule).unwrap_or_default();
                conn.execute(
                    "INSERT OR REPLACE INTO soccerdata_still (recording_id, rule_json, mask) VALUES (?1, ?2, ?3)",
                    rusqlite::params![r.id, rule_json, bytes],
                )
                .map_err(err)?;
            }
            conn.execute_batch("COMMIT").map_err(err)
        }
        None => Err(StoreError::Invalid {
            path: dataset.to_path_buf(),
            reason: "not a dataset".into(),
        }),
    }
}

/// The stored masks, per recording in dataset order; `None` where none was computed.
pub fn load(dataset: &Path, names: &[String]) -> Result<Vec<Option<Vec<bool>>>, StoreError> {
    match Format::detect(dataset) {
        Some(Format::Parquet) => {
            let m = Manifest::load(dataset)?;
            names
                .iter()
                .map(|name| {
                    let Some(e) = m
                        .recordings
                        .iter()
                        .find(|e| &e.meta.name == name && e.still.is_some())
                    else {
                        return Ok(None);
                    };
                    let path = dataset.join(&e.path).join(STILL);
                    let file = std::fs::File::open(&path).map_err(StoreError::io(&path))?;
                    let reader =
                        parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(
                            file,
                        )
                        .and_then(|b| b.build())
                        .map_err(|source| StoreError::Parquet {
                            path: path.clone(),
                            source,
                        })?;
                    let mut mask = Vec::new();
                    for b in reader {
                        let b = b.map_err(|source| StoreError::Arrow {
                            path: path.clone(),
                            source,
                        })?;
                        let col = b
                            .column(0)
                            .as_any()
                            .downcast_ref::<BooleanArray>()
                            .ok_or_else(|| StoreError::Invalid {
                                path: path.clone(),
                                reason: "still column is not boolean".into(),
                            })?;
                        mask.extend((0..col.len()).map(|i| col.value(i)));
                    }
                    Ok(Some(mask))
                })
                .collect()
        }
        Some(Format::Sqlite) => {
            let conn = super::sqlite::connect(dataset, rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY)?;
            let recs = super::sqlite::list(&conn, dataset)?;
            let has: i64 = conn
                .query_row(
                    "SELECT count(*) FROM sqlite_master WHERE name = 'soccerdata_still'",
                    [],
                    |r| r.get(0),
                )
                .map_err(|source| StoreError::Sqlite {
                    path: dataset.to_path_buf(),
                    source,
                })?;
            names
                .iter()
                .map(|name| {
                    let Some(r) = recs.iter().find(|r| &r.meta.name == name) else {
                        return Ok(None);
                    };
                    if has == 0 {
                        return Ok(None);
                    }
                    let mask: Option<Vec<u8>> =
                        rusqlite::OptionalExtension::optional(conn.query_row(
                            "SELECT mask FROM soccerdata_still WHERE recording_id = ?1",
                            [r.id],
                            |row| row.get(0),
                        ))
                        .map_err(|source| StoreError::Sqlite {
                            path: dataset.to_path_buf(),
                            source,
                        })?;
                    Ok(mask.map(|m| m.into_iter().map(|b| b != 0).collect()))
                })
                .collect()
        }
        None => Err(StoreError::Invalid {
            path: dataset.to_path_buf(),
            reason: "not a dataset".into(),
        }),
    }
}
