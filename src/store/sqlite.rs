//! SQLite in the exact schema of the published SoccerDiffusion dataset (DDL kept verbatim in
//! `schemas/sqlite/`), plus soccerdata's own tables beside it. One transaction per
//! recording: an interrupted import rolls back, earlier recordings stay.

use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard};

use rusqlite::{params, Connection, OptionalExtension};

use super::{shift_angle, DatasetWriter, RecordingWriter, StoreError};
use crate::import::FrameEncoding;
use crate::joints::CANONICAL_JOINTS;
use crate::recording::Recording;

pub const SOCCERDIFFUSION_DDL: &str = include_str!("../../schemas/sqlite/soccerdiffusion.sql");
pub const EXTRA_DDL: &str = include_str!("../../schemas/sqlite/soccerdata_extra.sql");

/// SoccerDiffusion's joint columns, in its order; the NAO elbow-yaw pair is always 0.
pub const SD_JOINT_COLUMNS: [&str; 22] = [
    "RShoulderPitch",
    "LShoulderPitch",
    "RShoulderRoll",
    "LShoulderRoll",
    "RElbow",
    "LElbow",
    "RHipYaw",
    "LHipYaw",
    "RHipRoll",
    "LHipRoll",
    "RHipPitch",
    "LHipPitch",
    "RKnee",
    "LKnee",
    "RAnklePitch",
    "LAnklePitch",
    "RAnkleRoll",
    "LAnkleRoll",
    "HeadPan",
    "HeadTilt",
    "RElbowYaw",
    "LElbowYaw",
];

fn serr(path: &Path) -> impl FnOnce(rusqlite::Error) -> StoreError + '_ {
    move |source| StoreError::Sqlite {
        path: path.to_path_buf(),
        source,
    }
}

/// Opens a connection with what SoccerDiffusion's CHECK constraints need (`pi()`).
pub fn connect(path: &Path, flags: rusqlite::OpenFlags) -> Result<Connection, StoreError> {
    let conn = Connection::open_with_flags(path, flags).map_err(serr(path))?;
    conn.create_scalar_function(
        "pi",
        0,
        rusqlite::functions::FunctionFlags::SQLITE_DETERMINISTIC,
        |_| Ok(std::f64::consts::PI),
    )
    .map_err(serr(path))?;
    Ok(conn)
}

/// `YYYY-MM-DD HH:MM:SS.ffffff` (UTC) for nanoseconds since the epoch, as SQLAlchemy writes.
pub fn datetime(ns: i64) -> String {
    let secs = ns.div_euclid(1_000_000_000);
    let micros = ns.rem_euclid(1_000_000_000) / 1000;
    let days = secs.div_euclid(86_400);
    let rem = secs.rem_euclid(86_400);
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02} {:02}:{:02}:{:02}.{micros:06}",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

pub struct SqliteWriter {
    path: PathBuf,
    conn: Mutex<Connection>,
}

impl SqliteWriter {
    pub fn open(path: &Path) -> Result<Self, StoreError> {
        let fresh = !path.exists();
        let conn = connect(path, rusqlite::OpenFlags::default())?;
        if fresh {
            // Large pages: a 691 KB frame blob spans 11 pages instead of 169.
            conn.pragma_update(None, "page_size", 65536)
                .map_err(serr(path))?;
        }
        // A rollback journal: appended pages (frames) are written once, not again at a WAL
        // checkpoint, and a killed import still rolls back to the last committed recording.
        conn.pragma_update(None, "journal_mode", "DELETE")
            .map_err(serr(path))?;
        conn.pragma_update(None, "foreign_keys", "ON")
            .map_err(serr(path))?;
        if fresh {
            conn.execute_batch(&format!(
                "BEGIN; {SOCCERDIFFUSION_DDL}; {EXTRA_DDL}; COMMIT;"
            ))
            .map_err(serr(path))?;
        } else {
            let has: Option<String> = conn
                .query_row(
                    "SELECT name FROM sqlite_master WHERE type='table' AND name='Recording'",
                    [],
                    |r| r.get(0),
                )
                .optional()
                .map_err(serr(path))?;
            if has.is_none() {
                return Err(StoreError::Invalid {
                    path: path.to_path_buf(),
                    reason: "an SQLite file without SoccerDiffusion's Recording table".into(),
                });
            }
            conn.execute_batch(EXTRA_DDL).map_err(serr(path))?;
        }
        Ok(SqliteWriter {
            path: path.to_path_buf(),
            conn: Mutex::new(conn),
        })
    }

    fn conn(&self) -> MutexGuard<'_, Connection> {
        self.conn.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// Deletes every row of one recording (for `--force`).
fn delete_recording(conn: &Connection, id: i64) -> rusqlite::Result<()> {
    for table in [
        "soccerdata_image_tick",
        "soccerdata_tick",
        "soccerdata_recording",
        "Image",
        "Rotation",
        "JointStates",
        "JointCommands",
        "GameState",
    ] {
        conn.execute(
            &format!("DELETE FROM \"{table}\" WHERE recording_id = ?1"),
            [id],
        )?;
    }
    conn.execute("DELETE FROM \"Recording\" WHERE _id = ?1", [id])?;
    Ok(())
}

impl DatasetWriter for SqliteWriter {
    fn imported(&self, source_hash: &str) -> Option<String> {
        self.conn()
            .query_row(
                "SELECT name FROM soccerdata_recording WHERE source_hash = ?1",
                [source_hash],
                |r| r.get(0),
            )
            .optional()
            .ok()
            .flatten()
    }

    fn begin(
        &self,
        rec: &Recording,
        force: bool,
    ) -> Result<Box<dyn RecordingWriter + '_>, StoreError> {
        let conn = self.conn();
        let e = serr(&self.path);
        conn.execute_batch("BEGIN IMMEDIATE")
            .map_err(serr(&self.path))?;
        let mut w = SqliteRecording {
            path: self.path.clone(),
            conn,
            recording_id: 0,
            name: String::new(),
            image_ids: Vec::new(),
            frame_stamps: Vec::new(),
            open: true,
        };
        let result = (|| -> rusqlite::Result<()> {
            if force {
                let old: Vec<i64> = {
                    let mut st = w.conn.prepare(
                        "SELECT recording_id FROM soccerdata_recording WHERE source_hash = ?1",
                    )?;
                    let rows = st.query_map([&rec.meta.source_hash], |r| r.get(0))?;
                    rows.collect::<Result<_, _>>()?
                };
                for id in old {
                    delete_recording(&w.conn, id)?;
                }
            }
            let mut name = rec.meta.name.clone();
            let mut k = 2;
            while w
                .conn
                .query_row(
                    "SELECT 1 FROM soccerdata_recording WHERE name = ?1",
                    [&name],
                    |_| Ok(()),
                )
                .optional()?
                .is_some()
            {
                name = format!("{}-{k}", rec.meta.name);
                k += 1;
            }
            w.name = name;
            let t_last = rec.ticks.time_ns.last().copied().unwrap_or(rec.meta.t0_ns);
            let original = rec
                .meta
                .source_files
                .iter()
                .map(|f| {
                    Path::new(f)
                        .file_name()
                        .map(|n| n.to_string_lossy().into_owned())
                        .unwrap_or_default()
                })
                .collect::<Vec<_>>()
                .join(",");
            w.conn.execute(
                "INSERT INTO \"Recording\" (allow_public, original_file, team_name, team_color, robot_type, start_time, end_time, location, simulated, img_width, img_height, img_width_scaling, img_height_scaling) VALUES (0, ?1, ?2, ?3, ?4, ?5, ?6, ?7, 0, 480, 480, 1.0, 1.0)",
                params![original, rec.meta.team, rec.meta.team_color, rec.meta.robot, datetime(rec.meta.t0_ns), datetime(t_last), rec.meta.location],
            )?;
            w.recording_id = w.conn.last_insert_rowid();
            // A frame's SoccerDiffusion stamp is the first image tick that holds it: causal,
            // and never before the origin (their CHECK stamp >= 0).
            w.frame_stamps = vec![f64::NAN; rec.frame_times_ns.len()];
            for (t, f) in rec.images.time_ns.iter().zip(&rec.images.frame) {
                if let Some(f) = f {
                    let s = &mut w.frame_stamps[*f as usize];
                    if s.is_nan() {
                        *s = (t - rec.meta.t0_ns) as f64 / 1e9;
                    }
                }
            }
            Ok(())
        })();
        result.map_err(e)?;
        Ok(Box::new(w))
    }

    fn frame_encoding(&self) -> FrameEncoding {
        FrameEncoding::RawRgb
    }
}

struct SqliteRecording<'a> {
    path: PathBuf,
    conn: MutexGuard<'a, Connection>,
    recording_id: i64,
    name: String,
    /// Image `_id` per frame.
    image_ids: Vec<i64>,
    frame_stamps: Vec<f64>,
    /// A transaction is open (rolled back on drop unless committed).
    open: bool,
}

impl Drop for SqliteRecording<'_> {
    fn drop(&mut self) {
        if self.open {
            let _ = self.conn.execute_batch("ROLLBACK");
        }
    }
}

impl RecordingWriter for SqliteRecording<'_> {
    fn write_frame(&mut self, index: u32, bytes: &[u8]) -> Result<(), StoreError> {
        let stamp = self
            .frame_stamps
            .get(index as usize)
            .copied()
            .unwrap_or(0.0);
        let mut st = self
            .conn
            .prepare_cached("INSERT INTO \"Image\" (stamp, recording_id, data) VALUES (?1, ?2, ?3)")
            .map_err(serr(&self.path))?;
        st.execute(params![stamp, self.recording_id, bytes])
            .map_err(serr(&self.path))?;
        let id = self.conn.last_insert_rowid();
        self.image_ids.push(id);
        Ok(())
    }

    fn commit(mut self: Box<Self>, rec: &Recording) -> Result<(), StoreError> {
        let path = self.path.clone();
        let id = self.recording_id;
        let t0 = rec.meta.t0_ns;
        let image_ids = std::mem::take(&mut self.image_ids);
        let name = self.name.clone();
        let conn: &Connection = &self.conn;
        let result = (|| -> rusqlite::Result<()> {
            let cols: Vec<String> = SD_JOINT_COLUMNS
                .iter()
                .map(|c| format!("\"{c}\""))
                .collect();
            let marks: Vec<String> = (0..SD_JOINT_COLUMNS.len())
                .map(|i| format!("?{}", i + 3))
                .collect();
            let canonical: Vec<Option<usize>> = SD_JOINT_COLUMNS
                .iter()
                .map(|c| CANONICAL_JOINTS.iter().position(|j| j == c))
                .collect();
            for table in ["JointStates", "JointCommands"] {
                let mut st = conn.prepare(&format!(
                    "INSERT INTO \"{table}\" (stamp, recording_id, {}) VALUES (?1, ?2, {})",
                    cols.join(", "),
                    marks.join(", ")
                ))?;
                let rows = if table == "JointStates" {
                    &rec.ticks.joint_state
                } else {
                    &rec.ticks.joint_command
                };
                for (t, row) in rec.ticks.time_ns.iter().zip(rows) {
                    let mut values: Vec<rusqlite::types::Value> =
                        vec![((t - t0) as f64 / 1e9).into(), id.into()];
                    values.extend(
                        canonical
                            .iter()
                            .map(|c| shift_angle(c.map_or(0.0, |j| row[j])).into()),
                    );
                    st.execute(rusqlite::params_from_iter(values))?;
                }
            }
            let mut rot = conn.prepare("INSERT INTO \"Rotation\" (stamp, recording_id, x, y, z, w) VALUES (?1, ?2, ?3, ?4, ?5, ?6)")?;
            let mut tick = conn.prepare("INSERT INTO soccerdata_tick (recording_id, tick, time_ns, roll, pitch, game_state) VALUES (?1, ?2, ?3, ?4, ?5, ?6)")?;
            let mut game = conn.prepare(
                "INSERT INTO \"GameState\" (stamp, recording_id, state) VALUES (?1, ?2, ?3)",
            )?;
            let mut last_game = None;
            for (k, t) in rec.ticks.time_ns.iter().enumerate() {
                let stamp = (t - t0) as f64 / 1e9;
                let q = rec.ticks.orientation[k];
                rot.execute(params![stamp, id, q[0], q[1], q[2], q[3]])?;
                let g = rec.ticks.game_state[k];
                tick.execute(params![
                    id,
                    k as i64,
                    t,
                    rec.ticks.roll[k],
                    rec.ticks.pitch[k],
                    g.as_str()
                ])?;
                // Game state rows on change: their loader holds the last one at or before.
                if last_game != Some(g) {
                    game.execute(params![stamp, id, g.as_str()])?;
                    last_game = Some(g);
                }
            }
            let mut im = conn.prepare("INSERT INTO soccerdata_image_tick (recording_id, tick, time_ns, source_time_ns, image_id) VALUES (?1, ?2, ?3, ?4, ?5)")?;
            for (k, t) in rec.images.time_ns.iter().enumerate() {
                let image = rec.images.frame[k].and_then(|f| image_ids.get(f as usize).copied());
                im.execute(params![
                    id,
                    k as i64,
                    t,
                    rec.images.source_time_ns[k],
                    image
                ])?;
            }
            if let Some((w, h)) = rec.meta.camera_size {
                conn.execute(
                    "UPDATE \"Recording\" SET img_width_scaling = ?1, img_height_scaling = ?2 WHERE _id = ?3",
                    params![480.0 / w.max(1) as f64, 480.0 / h.max(1) as f64, id],
                )?;
            }
            let mut meta = rec.meta.clone();
            meta.name = name.clone();
            let json = serde_json::to_string(&meta).unwrap_or_default();
            conn.execute(
                "INSERT INTO soccerdata_recording (recording_id, name, source_hash, t0_ns, meta_json) VALUES (?1, ?2, ?3, ?4, ?5)",
                params![id, name, rec.meta.source_hash, t0, json],
            )?;
            conn.execute_batch("COMMIT")
        })();
        result.map_err(serr(&path))?;
        self.open = false;
        Ok(())
    }
}
