//! A stored dataset opened for reading, whichever backend wrote it (Parquet shards, our
//! SQLite, or SoccerDiffusion's own SQLite): recordings' ticks in memory, frames on demand.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use super::manifest::{Entry, Manifest};
use super::{parquet, sqlite, Format, StoreError};
use crate::frame::{RecordedFrame, Rgb, STORED_SIZE};
use crate::recording::Recording;

enum Backend {
    Parquet {
        dir: PathBuf,
        entries: Vec<Entry>,
        /// Recently read row groups of `frames.parquet`: (recording, group) -> JPEG frames.
        groups: Mutex<GroupCache>,
    },
    Sqlite {
        path: PathBuf,
        conn: Mutex<rusqlite::Connection>,
        /// Per recording: `Image._id` of each frame.
        image_ids: Vec<Vec<i64>>,
    },
}

/// The JPEG frames of one row group of `frames.parquet`.
type FrameGroup = Arc<Vec<Vec<u8>>>;

/// A small LRU of frame row groups (each about 2 MB of JPEG).
#[derive(Default)]
struct GroupCache {
    /// (recording, group) -> (last use, frames)
    map: HashMap<(usize, usize), (u64, FrameGroup)>,
    clock: u64,
}

const GROUP_CACHE: usize = 64;

impl GroupCache {
    fn get(&mut self, key: (usize, usize)) -> Option<FrameGroup> {
        self.clock += 1;
        let clock = self.clock;
        self.map.get_mut(&key).map(|(used, g)| {
            *used = clock;
            g.clone()
        })
    }

    fn put(&mut self, key: (usize, usize), group: FrameGroup) {
        if self.map.len() >= GROUP_CACHE {
            if let Some(old) = self
                .map
                .iter()
                .min_by_key(|(_, (used, _))| *used)
                .map(|(k, _)| *k)
            {
                self.map.remove(&old);
            }
        }
        self.clock += 1;
        self.map.insert(key, (self.clock, group));
    }
}

/// Puts a dataset's recordings in name order. An import commits its bags as they finish
/// (in parallel), so the order stored is the order of a race; windows, batches and so a
/// training run with a seed follow the order the dataset lists.
fn by_name<T>(recordings: &mut [T], name: impl Fn(&T) -> &String) {
    recordings.sort_by(|a, b| name(a).cmp(name(b)));
}

/// A dataset open for reading.
pub struct Dataset {
    path: PathBuf,
    format: Format,
    recordings: Vec<Recording>,
    backend: Backend,
}

impl Dataset {
    /// Opens a Parquet dataset directory or an SQLite file (detected).
    pub fn open(path: impl AsRef<Path>) -> Result<Self, StoreError> {
        let path = path.as_ref();
        let format = Format::detect(path).ok_or_else(|| StoreError::Invalid {
            path: path.to_path_buf(),
            reason: "neither a Parquet dataset (no manifest.json) nor an SQLite file".into(),
        })?;
        match format {
            Format::Parquet => {
                let mut manifest = Manifest::load(path)?;
                by_name(&mut manifest.recordings, |e| &e.meta.name);
                let recordings = manifest
                    .recordings
                    .iter()
                    .map(|e| parquet::load(path, e))
                    .collect::<Result<_, _>>()?;
                Ok(Dataset {
                    path: path.to_path_buf(),
                    format,
                    recordings,
                    backend: Backend::Parquet {
                        dir: path.to_path_buf(),
                        entries: manifest.recordings,
                        groups: Mutex::new(GroupCache::default()),
                    },
                })
            }
            Format::Sqlite => {
                let conn = sqlite::connect(path, rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY)?;
                let mut recordings = Vec::new();
                let mut image_ids = Vec::new();
                // One read transaction: every query sees the same committed recordings, even
                // while an import commits another one.
                let sql = |source| StoreError::Sqlite {
                    path: path.to_path_buf(),
                    source,
                };
                conn.execute_batch("BEGIN").map_err(sql)?;
                let mut listed = sqlite::list(&conn, path)?;
                by_name(&mut listed, |r| &r.meta.name);
                for r in listed {
                    let (rec, ids) = sqlite::load(&conn, path, &r)?;
                    recordings.push(rec);
                    image_ids.push(ids);
                }
                conn.execute_batch("COMMIT").map_err(sql)?;
                Ok(Dataset {
                    path: path.to_path_buf(),
                    format,
                    recordings,
                    backend: Backend::Sqlite {
                        path: path.to_path_buf(),
                        conn: Mutex::new(conn),
                        image_ids,
                    },
                })
            }
        }
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn format(&self) -> Format {
        self.format
    }

    pub fn recordings(&self) -> &[Recording] {
        &self.recordings
    }

    /// SQLite: recording `recording`'s `Image._id` of each frame, in frame order.
    pub(super) fn image_ids(&self, recording: usize) -> Option<&[i64]> {
        match &self.backend {
            Backend::Sqlite { image_ids, .. } => image_ids.get(recording).map(Vec::as_slice),
            Backend::Parquet { .. } => None,
        }
    }

    /// A recording's index by name.
    pub fn find(&self, name: &str) -> Option<usize> {
        self.recordings.iter().position(|r| r.meta.name == name)
    }

    /// The stored bytes of one frame: JPEG (Parquet) or raw 480 x 480 RGB (SQLite).
    pub fn frame_bytes(&self, recording: usize, frame: u32) -> Result<Arc<Vec<u8>>, StoreError> {
        match &self.backend {
            Backend::Parquet {
                dir,
                entries,
                groups,
            } => {
                let g = frame as usize / parquet::FRAMES_PER_GROUP;
                let cached = groups
                    .lock()
                    .unwrap_or_else(|p| p.into_inner())
                    .get((recording, g));
                let group = match cached {
                    Some(c) => c,
                    None => {
                        let loaded =
                            Arc::new(parquet::load_frame_group(dir, &entries[recording], g)?);
                        groups
                            .lock()
                            .unwrap_or_else(|p| p.into_inner())
                            .put((recording, g), loaded.clone());
                        loaded
                    }
                };
                group
                    .get(frame as usize % parquet::FRAMES_PER_GROUP)
                    .cloned()
                    .map(Arc::new)
                    .ok_or_else(|| StoreError::Invalid {
                        path: dir.join(&entries[recording].path),
                        reason: format!("no frame {frame}"),
                    })
            }
            Backend::Sqlite {
                path,
                conn,
                image_ids,
            } => {
                let id = image_ids[recording]
                    .get(frame as usize)
                    .copied()
                    .ok_or_else(|| StoreError::Invalid {
                        path: path.clone(),
                        reason: format!("recording {recording} has no frame {frame}"),
                    })?;
                let conn = conn.lock().unwrap_or_else(|p| p.into_inner());
                Ok(Arc::new(sqlite::load_frame(&conn, path, id)?))
            }
        }
    }

    /// One frame decoded to RGB at the stored size.
    pub fn frame_rgb(&self, recording: usize, frame: u32) -> Result<Rgb, StoreError> {
        let bytes = self.frame_bytes(recording, frame)?;
        let invalid = |reason: String| StoreError::Invalid {
            path: self.path.clone(),
            reason,
        };
        match self.format {
            Format::Parquet => RecordedFrame::Compressed {
                format: "jpeg".into(),
                data: bytes.to_vec(),
            }
            .to_rgb()
            .map_err(|e| invalid(format!("frame {frame}: {e}"))),
            Format::Sqlite => {
                if bytes.len() != (STORED_SIZE * STORED_SIZE * 3) as usize {
                    return Err(invalid(format!(
                        "frame {frame} holds {} bytes, not 480x480 RGB",
                        bytes.len()
                    )));
                }
                Ok(Rgb {
                    width: STORED_SIZE,
                    height: STORED_SIZE,
                    data: bytes.to_vec(),
                })
            }
        }
    }
}
