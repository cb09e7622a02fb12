//! Copying recordings between datasets: `convert` (Parquet <-> SQLite) and `merge` (many
//! datasets into one), frames re-encoded only where the two stores differ.

use crate::frame::{encode_jpeg, FrameEncoding, Rgb};
use crate::store::Dataset;
use crate::store::{DatasetWriter, Format, StoreError};

/// What a copy did to one recording.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum CopyStatus {
    Copied,
    /// Its source is already in the target.
    Skipped,
}

impl std::fmt::Display for CopyStatus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            CopyStatus::Copied => "copied",
            CopyStatus::Skipped => "skipped",
        })
    }
}

/// What a copy did, per recording.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Copied {
    pub name: String,
    pub status: CopyStatus,
}

/// Copies every recording of `src` into `dst`.
pub fn copy_into(
    src: &Dataset,
    dst: &dyn DatasetWriter,
    force: bool,
) -> Result<Vec<Copied>, StoreError> {
    let mut out = Vec::new();
    let target = dst.frame_encoding();
    for (r, rec) in src.recordings().iter().enumerate() {
        let mut rec = rec.clone();
        if rec.meta.source_hash.is_empty() {
            // A SoccerDiffusion recording: no bag hash; its place in the file identifies it.
            rec.meta.source_hash = format!("soccerdiffusion:{}", rec.meta.name);
        }
        if !force && dst.imported(&rec.meta.source_hash)?.is_some() {
            out.push(Copied {
                name: rec.meta.name.clone(),
                status: CopyStatus::Skipped,
            });
            continue;
        }
        let mut w = dst.begin(&rec, force)?;
        for f in 0..rec.frame_times_ns.len() as u32 {
            let bytes = match (src.format(), target) {
                (Format::Parquet, FrameEncoding::Jpeg(_))
                | (Format::Sqlite, FrameEncoding::RawRgb) => src.frame_bytes(r, f)?.to_vec(),
                (_, FrameEncoding::RawRgb) => src.frame_rgb(r, f)?.data,
                (_, FrameEncoding::Jpeg(q)) => {
                    let rgb: Rgb = src.frame_rgb(r, f)?;
                    encode_jpeg(&rgb, q).map_err(|e| StoreError::Invalid {
                        path: src.path().to_path_buf(),
                        reason: e.to_string(),
                    })?
                }
            };
            w.write_frame(f, &bytes)?;
        }
        w.commit(&rec, &rec.ticks)?;
        out.push(Copied {
            name: rec.meta.name.clone(),
            status: CopyStatus::Copied,
        });
    }
    Ok(out)
}
