//! rosbag2's sqlite3 storage: a `topics` table, a `messages` table of CDR blobs, and since
//! Iron a `message_definitions` table; older files carry type names only.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use rusqlite::OptionalExtension;

use super::{BagError, ChannelSpec, DecodePlan, Filter, Flow, MsgLibrary, RawMessage, Registry};

pub struct Db3File {
    pub path: PathBuf,
    pub len: u64,
    conn: rusqlite::Connection,
    /// Topic id (as u16, like MCAP channel ids) -> its row.
    pub channels: Vec<(u16, ChannelSpec)>,
    pub counts: BTreeMap<u16, u64>,
    pub time_range: Option<(u64, u64)>,
    /// `message_definitions` rows: type -> (encoding, text).
    definitions: BTreeMap<String, (String, String)>,
}

impl Db3File {
    pub fn open(path: &Path) -> Result<Self, BagError> {
        let sql = |source| BagError::Sqlite {
            path: path.to_path_buf(),
            source,
        };
        let len = std::fs::metadata(path)
            .map_err(|source| BagError::Io {
                path: path.to_path_buf(),
                source,
            })?
            .len();
        // Opened read-only and immutable: a recording is never changed, and its directory
        // may not be writable (no journal or lock files may be created there).
        let uri = format!("file:{}?mode=ro&immutable=1", path.display());
        let conn = rusqlite::Connection::open_with_flags(
            uri,
            rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY | rusqlite::OpenFlags::SQLITE_OPEN_URI,
        )
        .map_err(sql)?;
        let mut channels = Vec::new();
        {
            // Bags before Foxy have no QoS column.
            let has_qos: bool = conn
                .query_row(
                    "SELECT count(*) > 0 FROM pragma_table_info('topics') WHERE name = 'offered_qos_profiles'",
                    [],
                    |r| r.get(0),
                )
                .map_err(sql)?;
            let qos = if has_qos {
                "offered_qos_profiles"
            } else {
                "''"
            };
            let mut st = conn
                .prepare(&format!(
                    "SELECT id, name, type, serialization_format, {qos} FROM topics ORDER BY id"
                ))
                .map_err(|e| BagError::NotABag {
                    path: path.to_path_buf(),
                    reason: format!("sqlite file without a rosbag2 topics table: {e}"),
                })?;
            let rows = st
                .query_map([], |r| {
                    <(i64, String, String, String, Option<String>)>::try_from(r)
                })
                .map_err(sql)?;
            for row in rows {
                let (id, topic, type_name, format, qos) = row.map_err(sql)?;
                let id = u16::try_from(id).map_err(|_| BagError::Corrupt {
                    path: path.to_path_buf(),
                    offset: 0,
                    reason: format!("topic id {id} out of range"),
                })?;
                channels.push((
                    id,
                    ChannelSpec {
                        topic,
                        type_name,
                        message_encoding: format,
                        schema_encoding: String::new(),
                        schema: Arc::from(&[][..]),
                        latched: qos.as_deref().is_some_and(super::latched),
                    },
                ));
            }
        }
        let mut counts = BTreeMap::new();
        let mut time_range: Option<(u64, u64)> = None;
        {
            let mut st = conn
                .prepare(
                    "SELECT topic_id, count(*), min(timestamp), max(timestamp) FROM messages GROUP BY topic_id",
                )
                .map_err(sql)?;
            let rows = st
                .query_map([], |r| {
                    Ok((
                        r.get::<_, i64>(0)?,
                        r.get::<_, i64>(1)?,
                        r.get::<_, i64>(2)?,
                        r.get::<_, i64>(3)?,
                    ))
                })
                .map_err(sql)?;
            for row in rows {
                let (id, n, lo, hi) = row.map_err(sql)?;
                counts.insert(id as u16, n as u64);
                let (lo, hi) = (lo.max(0) as u64, hi.max(0) as u64);
                time_range = Some(time_range.map_or((lo, hi), |(a, b)| (a.min(lo), b.max(hi))));
            }
        }
        let has_defs: Option<String> = conn
            .query_row(
                "SELECT name FROM sqlite_master WHERE type='table' AND name='message_definitions'",
                [],
                |r| r.get(0),
            )
            .optional()
            .map_err(sql)?;
        let mut definitions = BTreeMap::new();
        if has_defs.is_some() {
            let mut st = conn
                .prepare("SELECT topic_type, encoding, encoded_message_definition FROM message_definitions")
                .map_err(sql)?;
            let rows = st
                .query_map([], |r| {
                    Ok((
                        r.get::<_, String>(0)?,
                        r.get::<_, String>(1)?,
                        r.get::<_, String>(2)?,
                    ))
                })
                .map_err(sql)?;
            for row in rows {
                let (ty, enc, text) = row.map_err(sql)?;
                definitions.insert(ty, (enc, text));
            }
        }
        Ok(Db3File {
            path: path.to_path_buf(),
            len,
            conn,
            channels,
            counts,
            time_range,
            definitions,
        })
    }

    /// The decode plan for a topic: the file's own definition when it has one, else `lib`.
    pub fn plan(&self, spec: &ChannelSpec, lib: &MsgLibrary) -> Result<Arc<DecodePlan>, String> {
        if spec.message_encoding != "cdr" {
            return Err(format!(
                "serialization format `{}` is not cdr",
                spec.message_encoding
            ));
        }
        if spec.type_name.contains("/srv/") {
            return Err("service event topics are not messages".into());
        }
        if let Some((enc, text)) = self.definitions.get(&spec.type_name) {
            if enc == "ros2msg" && !text.is_empty() {
                let mut reg = Registry::default();
                reg.add_concatenated(&spec.type_name, text)
                    .map_err(|e| e.to_string())?;
                return DecodePlan::compile(&reg, &spec.type_name)
                    .map(Arc::new)
                    .map_err(|e| e.to_string());
            }
        }
        DecodePlan::compile(&lib.registry, &spec.type_name)
            .map(Arc::new)
            .map_err(|e| {
                let mut why = format!("{e} (the .db3 holds no definition; add a --msg-path)");
                for (name, reason) in &lib.broken {
                    why.push_str(&format!("; {name} failed to parse: {reason}"));
                }
                why
            })
    }

    /// Messages in row order (the order they were written).
    pub fn read(
        &self,
        filter: &Filter,
        visit: &mut dyn FnMut(RawMessage<'_>) -> Result<Flow, BagError>,
    ) -> Result<(), BagError> {
        let sql = |source| BagError::Sqlite {
            path: self.path.clone(),
            source,
        };
        let ids: Vec<u16> = self
            .channels
            .iter()
            .filter(|(_, c)| filter.wants_topic(&c.topic))
            .map(|(id, _)| *id)
            .collect();
        let mut st = self
            .conn
            .prepare("SELECT id, topic_id, timestamp, data FROM messages ORDER BY id")
            .map_err(sql)?;
        let mut rows = st.query([]).map_err(sql)?;
        while let Some(row) = rows.next().map_err(sql)? {
            let id: i64 = row.get(0).map_err(sql)?;
            let topic: i64 = row.get(1).map_err(sql)?;
            let t: i64 = row.get(2).map_err(sql)?;
            let t = t.max(0) as u64;
            let topic = topic as u16;
            if !ids.contains(&topic) || !filter.contains_time(t) {
                continue;
            }
            let data = row
                .get_ref(3)
                .map_err(sql)?
                .as_blob()
                .map_err(|e| BagError::Corrupt {
                    path: self.path.clone(),
                    offset: id as u64,
                    reason: format!("message row {id}: {e}"),
                })?;
            let flow = visit(RawMessage {
                channel: topic,
                log_time: t,
                publish_time: t,
                sequence: 0,
                data,
                offset: id as u64,
            })?;
            if let Flow::Stop = flow {
                break;
            }
        }
        Ok(())
    }
}
