//! SQLite in the exact schema of the published SoccerDiffusion dataset (DDL kept verbatim in
//! `schemas/sqlite/`), plus soccerdata's own tables beside it. One transaction per
//! recording: an interrupted import rolls back, earlier recordings stay.

use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard};

use rusqlite::{params, Connection, OptionalExtension};

use super::{shift_angle, DatasetWriter, RecordingWriter, StoreError, TickRows};
use crate::frame::FrameEncoding;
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

/// Opens a connection with what SoccerDiffusion's CHECK constraints need (`pi()`), waiting
/// for a writer's lock instead of failing.
pub fn connect(path: &Path, flags: rusqlite::OpenFlags) -> Result<Connection, StoreError> {
    let journal = path.with_file_name(format!(
        "{}-journal",
        path.file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default()
    ));
    if flags.contains(rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY) && journal.exists() {
        // A killed writer left a hot journal: a read-write open rolls it back (when the file
        // may be written), so the read-only reader sees the last committed state.
        if let Ok(rw) =
            Connection::open_with_flags(path, rusqlite::OpenFlags::SQLITE_OPEN_READ_WRITE)
        {
            let _ = rw.busy_timeout(std::time::Duration::from_secs(30));
            let _ = rw.query_row("SELECT count(*) FROM sqlite_master", [], |r| {
                r.get::<_, i64>(0)
            });
        }
    }
    let conn = Connection::open_with_flags(path, flags).map_err(serr(path))?;
    conn.busy_timeout(std::time::Duration::from_secs(30))
        .map_err(serr(path))?;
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
    if has_table(conn, V1_IMAGE_TICKS)? {
        conn.execute(
            &format!("DELETE FROM {V1_IMAGE_TICKS} WHERE recording_id = ?1"),
            [id],
        )?;
    }
    for table in [
        "soccerdata_frame",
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
    fn imported(&self, source_hash: &str) -> Result<Option<String>, StoreError> {
        self.conn()
            .query_row(
                "SELECT name FROM soccerdata_recording WHERE source_hash = ?1",
                [source_hash],
                |r| r.get(0),
            )
            .optional()
            .map_err(serr(&self.path))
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
            frame_times: rec.frame_times_ns.clone(),
            t0_ns: rec.meta.t0_ns,
            open: true,
            writeback: Writeback::new(&self.path),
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
            w.name = super::unique_name(&rec.meta.name, |name| {
                let row = w.conn.query_row(
                    "SELECT 1 FROM soccerdata_recording WHERE name = ?1",
                    [name],
                    |_| Ok(()),
                );
                Ok::<_, rusqlite::Error>(row.optional()?.is_some())
            })?;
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
            // `end_time` is the last tick's, set by the commit once it has read the ticks.
            w.conn.execute(
                "INSERT INTO \"Recording\" (allow_public, original_file, team_name, team_color, robot_type, start_time, end_time, location, simulated, img_width, img_height, img_width_scaling, img_height_scaling) VALUES (0, ?1, ?2, ?3, ?4, ?5, ?6, ?7, 0, 480, 480, 1.0, 1.0)",
                params![original, rec.meta.team, rec.meta.team_color, rec.meta.robot, datetime(rec.meta.t0_ns), datetime(rec.meta.t0_ns), rec.meta.location],
            )?;
            w.recording_id = w.conn.last_insert_rowid();
            Ok(())
        })();
        result.map_err(e)?;
        Ok(Box::new(w))
    }

    fn frame_encoding(&self) -> FrameEncoding {
        FrameEncoding::RawRgb
    }

    fn spool_dir(&self) -> PathBuf {
        match self.path.parent() {
            Some(dir) if !dir.as_os_str().is_empty() => dir.to_path_buf(),
            _ => PathBuf::from("."),
        }
    }
}

/// Ticks read from their source and written at a time (a minute at 50 Hz).
const TICKS_AT_ONCE: usize = 3000;

struct SqliteRecording<'a> {
    path: PathBuf,
    conn: MutexGuard<'a, Connection>,
    recording_id: i64,
    name: String,
    /// Per frame its own time; its stamp is that since `t0_ns`.
    frame_times: Vec<i64>,
    t0_ns: i64,
    /// A transaction is open (rolled back on drop unless committed).
    open: bool,
    /// Starts the disk writes of the frames written so far (raw frames are large).
    writeback: Writeback,
}

/// The disk writes of a file's written pages started every so many bytes, so that they run
/// beside the import instead of all in the commit's `fsync`: SQLite spills the transaction's
/// pages to the file as its cache fills, but the kernel would hold them back for 30 s (or
/// until a tenth of memory is dirty). A 60 s raw bag writes 415 MB, 0.85 s at this disk's
/// 520 MB/s. Only a hint: the commit's `fsync` still makes them durable.
struct Writeback {
    file: Option<std::fs::File>,
    since: usize,
}

impl Writeback {
    /// How many bytes between two starts.
    const EVERY: usize = 32 << 20;

    fn new(path: &Path) -> Writeback {
        Writeback {
            file: std::fs::File::open(path).ok(),
            since: 0,
        }
    }

    fn wrote(&mut self, bytes: usize) {
        self.since += bytes;
        if self.since < Self::EVERY {
            return;
        }
        self.since = 0;
        #[cfg(target_os = "linux")]
        if let Some(f) = &self.file {
            use std::os::fd::AsRawFd;
            // SAFETY: a plain syscall on a file descriptor we own; it only asks the kernel
            // to start writing the file's dirty pages, and its result changes nothing here.
            unsafe { libc::sync_file_range(f.as_raw_fd(), 0, 0, libc::SYNC_FILE_RANGE_WRITE) };
        }
    }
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
        crate::faults::point("frame");
        // A frame's stamp is its own time, as SoccerDiffusion's importer stamps it; only the
        // frame the robot held at the origin is older, stamped 0 (their CHECK stamp >= 0).
        // Its exact time goes to our table beside it.
        let time = self
            .frame_times
            .get(index as usize)
            .copied()
            .unwrap_or(self.t0_ns);
        let stamp = ((time - self.t0_ns) as f64 / 1e9).max(0.0);
        let path = &self.path;
        let mut st = self
            .conn
            .prepare_cached("INSERT INTO \"Image\" (stamp, recording_id, data) VALUES (?1, ?2, ?3)")
            .map_err(serr(path))?;
        st.execute(params![stamp, self.recording_id, bytes])
            .map_err(serr(path))?;
        let image = self.conn.last_insert_rowid();
        let mut st = self
            .conn
            .prepare_cached(
                "INSERT INTO soccerdata_frame (image_id, recording_id, time_ns) VALUES (?1, ?2, ?3)",
            )
            .map_err(serr(path))?;
        st.execute(params![image, self.recording_id, time])
            .map_err(serr(path))?;
        self.writeback.wrote(bytes.len());
        Ok(())
    }

    fn commit(
        mut self: Box<Self>,
        rec: &Recording,
        ticks: &dyn TickRows,
    ) -> Result<(), StoreError> {
        let path = self.path.clone();
        let id = self.recording_id;
        let t0 = rec.meta.t0_ns;
        let name = self.name.clone();
        let conn: &Connection = &self.conn;
        let result = (|| -> Result<(), StoreError> {
            let e = serr(&path);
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
            let joints = |table: &str| {
                conn.prepare(&format!(
                    "INSERT INTO \"{table}\" (stamp, recording_id, {}) VALUES (?1, ?2, {})",
                    cols.join(", "),
                    marks.join(", ")
                ))
            };
            let (mut states, mut commands) = (
                joints("JointStates").map_err(serr(&path))?,
                joints("JointCommands").map_err(serr(&path))?,
            );
            let mut rot = conn.prepare("INSERT INTO \"Rotation\" (stamp, recording_id, x, y, z, w) VALUES (?1, ?2, ?3, ?4, ?5, ?6)").map_err(serr(&path))?;
            let mut tick = conn.prepare("INSERT INTO soccerdata_tick (recording_id, tick, time_ns, roll, pitch, game_state) VALUES (?1, ?2, ?3, ?4, ?5, ?6)").map_err(serr(&path))?;
            let mut game = conn
                .prepare(
                    "INSERT INTO \"GameState\" (stamp, recording_id, state) VALUES (?1, ?2, ?3)",
                )
                .map_err(serr(&path))?;
            let mut last_game = None;
            let (mut k, mut t_last) = (0i64, t0);
            // Each table's rows in tick order (each table numbers its own rows), a block of
            // ticks at a time.
            ticks.each_block(TICKS_AT_ONCE, &mut |ticks, rows| {
                let mut sql = || -> rusqlite::Result<()> {
                    for (st, joints) in [
                        (&mut states, &ticks.joint_state),
                        (&mut commands, &ticks.joint_command),
                    ] {
                        for (t, row) in ticks.time_ns[rows.clone()]
                            .iter()
                            .zip(&joints[rows.clone()])
                        {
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
                    for i in rows.clone() {
                        let t = ticks.time_ns[i];
                        let stamp = (t - t0) as f64 / 1e9;
                        let q = ticks.orientation[i];
                        rot.execute(params![stamp, id, q[0], q[1], q[2], q[3]])?;
                        let g = ticks.game_state[i];
                        tick.execute(params![id, k, t, ticks.roll[i], ticks.pitch[i], g.as_str()])?;
                        // Game state rows on change: their loader holds the last one at or before.
                        if last_game != Some(g) {
                            game.execute(params![stamp, id, g.as_str()])?;
                            last_game = Some(g);
                        }
                        k += 1;
                        t_last = t;
                    }
                    Ok(())
                };
                sql().map_err(serr(&path))
            })?;
            conn.execute(
                "UPDATE \"Recording\" SET end_time = ?1 WHERE _id = ?2",
                params![datetime(t_last), id],
            )
            .map_err(e)?;
            let sql = || -> rusqlite::Result<()> {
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
                crate::faults::point("before-commit");
                conn.execute_batch("COMMIT")
            };
            sql().map_err(serr(&path))
        })();
        result?;
        self.open = false;
        Ok(())
    }
}

/// A recording in an SQLite dataset: ours (with soccerdata's tables) or one written by
/// SoccerDiffusion's own importer (its tables only).
#[derive(Debug, Clone)]
pub struct StoredRecording {
    pub id: i64,
    pub meta: crate::recording::RecordingMeta,
    pub ours: bool,
}

/// Parses SQLAlchemy's `YYYY-MM-DD HH:MM:SS[.ffffff]` (UTC) to nanoseconds since the epoch.
pub fn parse_datetime(s: &str) -> Option<i64> {
    let (date, time) = s.trim().split_once(' ')?;
    let mut d = date.split('-').map(|x| x.parse::<i64>());
    let (y, m, day) = (d.next()?.ok()?, d.next()?.ok()?, d.next()?.ok()?);
    let (hms, frac) = time.split_once('.').unwrap_or((time, "0"));
    let mut t = hms.split(':').map(|x| x.parse::<i64>());
    let (hh, mm, ss) = (t.next()?.ok()?, t.next()?.ok()?, t.next()?.ok()?);
    let micros: i64 = format!("{frac:0<6}")[..6].parse().ok()?;
    // Days from civil (H. Hinnant), inverse of `datetime`.
    let y2 = if m <= 2 { y - 1 } else { y };
    let era = y2.div_euclid(400);
    let yoe = y2 - era * 400;
    let mp = (m + 9) % 12;
    let doy = (153 * mp + 2) / 5 + day - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    let days = era * 146_097 + doe - 719_468;
    Some(((days * 86_400 + hh * 3600 + mm * 60 + ss) * 1_000_000 + micros) * 1000)
}

pub fn list(conn: &Connection, path: &Path) -> Result<Vec<StoredRecording>, StoreError> {
    let ours: bool = conn
        .query_row(
            "SELECT count(*) FROM sqlite_master WHERE name = 'soccerdata_recording'",
            [],
            |r| r.get::<_, i64>(0),
        )
        .map_err(serr(path))?
        > 0;
    let mut out = Vec::new();
    if ours {
        let mut st = conn
            .prepare(
                "SELECT recording_id, meta_json FROM soccerdata_recording ORDER BY recording_id",
            )
            .map_err(serr(path))?;
        let rows = st
            .query_map([], |r| <(i64, String)>::try_from(r))
            .map_err(serr(path))?;
        for row in rows {
            let (id, json) = row.map_err(serr(path))?;
            let meta = serde_json::from_str(&json).map_err(|e| StoreError::Invalid {
                path: path.to_path_buf(),
                reason: format!("recording {id}: meta_json: {e}"),
            })?;
            out.push(StoredRecording {
                id,
                meta,
                ours: true,
            });
        }
    }
    // Recordings of SoccerDiffusion's importer: in Recording, not in our table.
    let mut st = conn
        .prepare("SELECT _id, original_file, team_name, robot_type, start_time, location, team_color FROM \"Recording\" ORDER BY _id")
        .map_err(serr(path))?;
    let rows = st
        .query_map([], |r| {
            <(
                i64,
                String,
                String,
                String,
                Option<String>,
                Option<String>,
                Option<String>,
            )>::try_from(r)
        })
        .map_err(serr(path))?;
    for row in rows {
        let (id, file, team, robot, start, location, color) = row.map_err(serr(path))?;
        if out.iter().any(|r| r.id == id) {
            continue;
        }
        let stem = Path::new(&file)
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let meta = crate::recording::RecordingMeta {
            name: format!("{stem}#{id}"),
            source_files: vec![file],
            team,
            robot,
            location,
            team_color: color,
            profile: "soccerdiffusion".into(),
            t0_ns: start.as_deref().and_then(parse_datetime).unwrap_or(0),
            ..Default::default()
        };
        out.push(StoredRecording {
            id,
            meta,
            ours: false,
        });
    }
    Ok(out)
}

fn joint_rows(
    conn: &Connection,
    table: &str,
    id: i64,
) -> rusqlite::Result<Vec<(f64, [f64; crate::joints::JOINT_COUNT])>> {
    let cols: Vec<String> = CANONICAL_JOINTS
        .iter()
        .map(|c| format!("\"{c}\""))
        .collect();
    let mut st = conn.prepare(&format!(
        "SELECT stamp, {} FROM \"{table}\" WHERE recording_id = ?1 ORDER BY _id",
        cols.join(", ")
    ))?;
    let rows = st.query_map([id], |r| {
        let mut v = [0.0; crate::joints::JOINT_COUNT];
        for (j, x) in v.iter_mut().enumerate() {
            *x = super::unshift_angle(r.get(j + 1)?);
        }
        Ok((r.get(0)?, v))
    })?;
    rows.collect()
}

/// Reads a recording back: ticks, image grid and frame times (frames stay in the file).
pub fn load(
    conn: &Connection,
    path: &Path,
    rec: &StoredRecording,
) -> Result<(Recording, Vec<i64>), StoreError> {
    let result = (|| -> rusqlite::Result<(Recording, Vec<i64>)> {
        let rows = SdRows::read(conn, rec.id)?;
        if rec.ours {
            load_ours(conn, rec, rows)
        } else {
            Ok(load_soccerdiffusion(rec, rows))
        }
    })();
    result.map_err(serr(path))
}

/// Every row of a single-parameter (`recording_id = ?1`) query, as tuples of its columns.
fn rows<T>(conn: &Connection, sql: &str, id: i64) -> rusqlite::Result<Vec<T>>
where
    T: for<'a> TryFrom<&'a rusqlite::Row<'a>, Error = rusqlite::Error>,
{
    let mut st = conn.prepare(sql)?;
    let rows = st.query_map([id], |r| T::try_from(r))?;
    rows.collect()
}

/// A recording's rows in SoccerDiffusion's tables (both layouts have them), in insertion
/// order; stamps are seconds since the recording's start.
struct SdRows {
    states: Vec<(f64, [f64; crate::joints::JOINT_COUNT])>,
    commands: Vec<(f64, [f64; crate::joints::JOINT_COUNT])>,
    /// Quaternions (x, y, z, w).
    rotation: Vec<(f64, [f64; 4])>,
    /// By stamp, then insertion.
    game: Vec<(f64, String)>,
    /// `Image._id` and stamp.
    images: Vec<(i64, f64)>,
}

impl SdRows {
    fn read(conn: &Connection, id: i64) -> rusqlite::Result<SdRows> {
        let states = joint_rows(conn, "JointStates", id)?;
        let commands = joint_rows(conn, "JointCommands", id)?;
        let rotation = rows::<(f64, f64, f64, f64, f64)>(
            conn,
            "SELECT stamp, x, y, z, w FROM \"Rotation\" WHERE recording_id = ?1 ORDER BY _id",
            id,
        )?
        .into_iter()
        .map(|(s, x, y, z, w)| (s, [x, y, z, w]))
        .collect();
        let game = rows(
            conn,
            "SELECT stamp, state FROM \"GameState\" WHERE recording_id = ?1 ORDER BY stamp, _id",
            id,
        )?;
        let images = rows(
            conn,
            // In time order (frame f is the f-th), whatever order they were written in.
            "SELECT _id, stamp FROM \"Image\" WHERE recording_id = ?1 ORDER BY stamp, _id",
            id,
        )?;
        Ok(SdRows {
            states,
            commands,
            rotation,
            game,
            images,
        })
    }

    /// The `Image._id`s, and the frame times their stamps give.
    fn image_ids_and_times(&self, t0: i64) -> (Vec<i64>, Vec<i64>) {
        let ids = self.images.iter().map(|i| i.0).collect();
        let times = self.images.iter().map(|i| stamp_ns(t0, i.1)).collect();
        (ids, times)
    }
}

/// A stamp in seconds since `t0` as absolute nanoseconds.
fn stamp_ns(t0: i64, s: f64) -> i64 {
    t0 + (s * 1e9).round() as i64
}

/// A recording we wrote: our tick tables say which row is which tick; frame times are
/// those of `soccerdata_frame`, or in a file of an earlier soccerdata (which stamped a frame
/// with the first 10 Hz image tick holding it) the source times its image-tick table kept.
fn load_ours(
    conn: &Connection,
    rec: &StoredRecording,
    rows: SdRows,
) -> rusqlite::Result<(Recording, Vec<i64>)> {
    let ticks = our_ticks(conn, rec.id, &rows)?;
    let (image_ids, mut frame_times) = rows.image_ids_and_times(rec.meta.t0_ns);
    let exact: std::collections::HashMap<i64, i64> = self::rows::<(i64, i64)>(
        conn,
        "SELECT image_id, time_ns FROM soccerdata_frame WHERE recording_id = ?1",
        rec.id,
    )?
    .into_iter()
    .collect();
    if !exact.is_empty() {
        for (t, id) in frame_times.iter_mut().zip(&image_ids) {
            if let Some(&own) = exact.get(id) {
                *t = own;
            }
        }
    } else if has_table(conn, V1_IMAGE_TICKS)? {
        v1_frame_times(conn, rec.id, &image_ids, &mut frame_times)?;
    }
    let recording = Recording {
        meta: rec.meta.clone(),
        ticks,
        frame_times_ns: frame_times,
        frame_ordinals: Vec::new(),
    };
    Ok((recording, image_ids))
}

/// Ticks from `soccerdata_tick` (times, roll, pitch, game state) and the k-th row of each
/// SoccerDiffusion table.
fn our_ticks(conn: &Connection, id: i64, sd: &SdRows) -> rusqlite::Result<crate::recording::Ticks> {
    use crate::recording::{GameState, Ticks};
    let rows: Vec<(i64, f64, f64, String)> = rows(
        conn,
        "SELECT time_ns, roll, pitch, game_state FROM soccerdata_tick WHERE recording_id = ?1 ORDER BY tick",
        id,
    )?;
    let mut ticks = Ticks::default();
    for (k, (t, roll, pitch, g)) in rows.into_iter().enumerate() {
        ticks.time_ns.push(t);
        ticks.roll.push(roll);
        ticks.pitch.push(pitch);
        ticks
            .game_state
            .push(GameState::parse(&g).unwrap_or(GameState::Unknown));
        ticks.joint_state.push(
            sd.states
                .get(k)
                .map_or([0.0; crate::joints::JOINT_COUNT], |s| s.1),
        );
        ticks.joint_command.push(
            sd.commands
                .get(k)
                .map_or([0.0; crate::joints::JOINT_COUNT], |s| s.1),
        );
        ticks
            .orientation
            .push(sd.rotation.get(k).map_or([0.0, 0.0, 0.0, 1.0], |r| r.1));
    }
    Ok(ticks)
}

/// The image-tick table of soccerdata before frames kept their own times (format 1).
const V1_IMAGE_TICKS: &str = "soccerdata_image_tick";

fn has_table(conn: &Connection, name: &str) -> rusqlite::Result<bool> {
    conn.query_row(
        "SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = ?1",
        [name],
        |_| Ok(()),
    )
    .optional()
    .map(|r| r.is_some())
}

/// Each frame's own time from a format-1 file's image-tick table.
fn v1_frame_times(
    conn: &Connection,
    id: i64,
    image_ids: &[i64],
    frame_times: &mut [i64],
) -> rusqlite::Result<()> {
    let rows: Vec<(Option<i64>, Option<i64>)> = rows(
        conn,
        &format!("SELECT source_time_ns, image_id FROM {V1_IMAGE_TICKS} WHERE recording_id = ?1 ORDER BY tick"),
        id,
    )?;
    for (src, img) in rows {
        let f = img.and_then(|i| image_ids.binary_search(&i).ok());
        // Format-1 files stamped frames in write order: their ids ascend with the stamps.
        if let (Some(f), Some(src)) = (f, src) {
            frame_times[f] = src;
        }
    }
    Ok(())
}

/// A recording of SoccerDiffusion's importer: resampled here, as our import would, and
/// starting at its first tick.
fn load_soccerdiffusion(rec: &StoredRecording, rows: SdRows) -> (Recording, Vec<i64>) {
    let t0 = rec.meta.t0_ns;
    let ticks = soccerdiffusion_ticks(&rows, t0);
    let (image_ids, frame_times) = rows.image_ids_and_times(t0);
    let mut meta = rec.meta.clone();
    meta.t0_ns = ticks.time_ns.first().copied().unwrap_or(t0);
    let recording = Recording {
        meta,
        ticks,
        frame_times_ns: frame_times,
        frame_ordinals: Vec::new(),
    };
    (recording, image_ids)
}

/// SoccerDiffusion's rows: its joint-state rows are the ticks; the other tables are held
/// onto their stamps, causally.
fn soccerdiffusion_ticks(rows: &SdRows, t0: i64) -> crate::recording::Ticks {
    use crate::recording::{GameState, Ticks};
    let tick_s: Vec<f64> = rows.states.iter().map(|s| s.0).collect();
    let hold = |stamps: Vec<f64>| crate::resample::hold(&stamps, &tick_s);
    let cmd_idx = hold(rows.commands.iter().map(|c| c.0).collect());
    let rot_idx = hold(rows.rotation.iter().map(|c| c.0).collect());
    let game_idx = hold(rows.game.iter().map(|c| c.0).collect());
    let mut ticks = Ticks::default();
    for (k, (s, v)) in rows.states.iter().enumerate() {
        ticks.time_ns.push(stamp_ns(t0, *s));
        ticks.joint_state.push(*v);
        ticks
            .joint_command
            .push(cmd_idx[k].map_or([0.0; crate::joints::JOINT_COUNT], |i| rows.commands[i].1));
        let q = rot_idx[k].map_or([0.0, 0.0, 0.0, 1.0], |i| rows.rotation[i].1);
        let (q, roll, pitch) = crate::orientation::yaw_free(q);
        ticks.orientation.push(q);
        ticks.roll.push(roll);
        ticks.pitch.push(pitch);
        ticks.game_state.push(
            game_idx[k]
                .and_then(|i| GameState::parse(&rows.game[i].1))
                .unwrap_or(GameState::Unknown),
        );
    }
    ticks
}

/// One stored frame (raw 480 x 480 RGB) by its `Image._id`.
pub fn load_frame(conn: &Connection, path: &Path, image_id: i64) -> Result<Vec<u8>, StoreError> {
    conn.query_row(
        "SELECT data FROM \"Image\" WHERE _id = ?1",
        [image_id],
        |r| r.get(0),
    )
    .map_err(serr(path))
}
