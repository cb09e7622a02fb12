//! MCAP files on the `mcap` crate's record parser, memory-mapped.
//!
//! Two ways through a file: a linear walk over every record (the only way for a file with no
//! summary, and the recovery path for a truncated one: it stops at the last complete record),
//! and an indexed read that visits only the chunks whose index says they hold a wanted
//! channel in the wanted time range. Messages are handed out as slices of the map (or of
//! the chunk's decompression buffer), never copied.

use std::borrow::Cow;
use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::io::Read;
use std::path::{Path, PathBuf};

use mcap::records::{self, Record};

use super::{BagError, ChannelSpec, Filter, RawMessage, Recovery};

const MAGIC: &[u8] = mcap::MAGIC;
/// Chunks larger than this uncompressed are refused (rosbag2 writes 768 KiB ones).
const MAX_CHUNK: u64 = 1 << 30;
/// Opcode (1) + record length (8).
const RECORD_PREFIX: usize = 9;

/// Where a linear walk ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum WalkEnd {
    /// Footer and end magic seen.
    Complete,
    /// The file stops inside (or instead of) a record at `offset`.
    Truncated { offset: u64, reason: String },
}

/// What the visitor of a walk wants next.
pub enum Flow {
    Continue,
    Stop,
}

/// The bytes of a file: mapped, or owned.
enum Bytes {
    Map(memmap2::Mmap),
    Owned(Vec<u8>),
}

impl Bytes {
    /// Drops the pages of `start..end` from this process (not from the page cache). Owned
    /// bytes stay as they are.
    fn release(&self, start: usize, end: usize) {
        if let Bytes::Map(m) = self {
            let end = end.min(m.len());
            if start < end {
                // SAFETY: the map is read-only and never written, so dropping its pages loses
                // nothing: the next access reads them from the file again.
                let _ = unsafe {
                    m.unchecked_advise_range(memmap2::UncheckedAdvice::DontNeed, start, end - start)
                };
            }
        }
    }
}

/// Gives back the pages of a map that a front-to-back pass has read, 32 MiB at a time, so a
/// pass over a bag of any size holds about that much of it (and the chunk at hand)
/// resident, where the whole map used to stay.
struct Release<'a> {
    bytes: &'a Bytes,
    done: usize,
}

impl<'a> Release<'a> {
    const STEP: usize = 32 << 20;

    fn new(bytes: &'a Bytes) -> Self {
        Release { bytes, done: 0 }
    }

    /// Everything before `pos` has been read and is no longer borrowed.
    fn read_up_to(&mut self, pos: usize) {
        if pos >= self.done + Self::STEP {
            self.bytes.release(self.done, pos);
            self.done = pos;
        }
    }
}

impl Drop for Release<'_> {
    fn drop(&mut self) {
        self.bytes.release(self.done, usize::MAX);
    }
}

impl std::ops::Deref for Bytes {
    type Target = [u8];
    fn deref(&self) -> &[u8] {
        match self {
            Bytes::Map(m) => m,
            Bytes::Owned(v) => v,
        }
    }
}

/// An open MCAP file.
pub struct McapFile {
    path: PathBuf,
    map: Bytes,
    /// The summary section, when the file has a readable one.
    summary: Option<mcap::Summary>,
    /// Channels known before reading: from the summary, or from a discovery walk.
    channels: BTreeMap<u16, ChannelSpec>,
    /// Messages per channel id, start and end log time, chunk compressions.
    pub(crate) stats: FileStats,
    /// How a discovery walk of a file without summary ended.
    pub(crate) recovery: Option<Recovery>,
    /// Offsets of the chunks whose CRC an indexed read has checked: a second pass over the
    /// same chunks (an import's pass two) does not hash them again.
    crc_checked: std::sync::Mutex<std::collections::HashSet<u64>>,
}

#[derive(Debug, Clone, Default)]
pub struct FileStats {
    pub counts: BTreeMap<u16, u64>,
    pub start_ns: Option<u64>,
    pub end_ns: Option<u64>,
    pub compressions: BTreeSet<String>,
    pub chunks: u64,
}

impl FileStats {
    fn add(&mut self, channel: u16, log_time: u64) {
        *self.counts.entry(channel).or_default() += 1;
        self.start_ns = Some(self.start_ns.map_or(log_time, |s| s.min(log_time)));
        self.end_ns = Some(self.end_ns.map_or(log_time, |e| e.max(log_time)));
    }
}

impl McapFile {
    pub fn open(path: &Path) -> Result<Self, BagError> {
        let io = |source| BagError::Io {
            path: path.to_path_buf(),
            source,
        };
        let file = std::fs::File::open(path).map_err(io)?;
        // SAFETY: the map is read-only; a bag modified while we read it gives wrong bytes or
        // a decode error, which every read below already handles as data, never as UB in
        // safe code that relies on the contents.
        let map = unsafe { memmap2::Mmap::map(&file) }.map_err(io)?;
        Self::from_bytes(path, Bytes::Map(map))
    }

    /// An MCAP held in memory; `label` names it in errors (fuzzing, tests, pipes).
    pub fn from_vec(label: &Path, data: Vec<u8>) -> Result<Self, BagError> {
        Self::from_bytes(label, Bytes::Owned(data))
    }

    fn from_bytes(path: &Path, map: Bytes) -> Result<Self, BagError> {
        if map.len() < MAGIC.len() || &map[..MAGIC.len()] != MAGIC {
            return Err(BagError::NotABag {
                path: path.to_path_buf(),
                reason: "no MCAP magic at the start".into(),
            });
        }
        let mut file = McapFile {
            path: path.to_path_buf(),
            map,
            summary: None,
            channels: BTreeMap::new(),
            stats: FileStats::default(),
            recovery: None,
            crc_checked: Default::default(),
        };
        let summary = if summary_is_sane(&file.map) {
            mcap::Summary::read(&file.map[..])
        } else {
            Ok(None)
        };
        match summary {
            Ok(Some(summary)) if summary.stats.is_some() || !summary.channels.is_empty() => {
                file.load_summary(summary);
            }
            Ok(_) => file.discover()?,
            Err(e) => {
                tracing::debug!(
                    "{}: summary unreadable ({e}), reading linearly",
                    path.display()
                );
                file.discover()?;
            }
        }
        Ok(file)
    }

    fn load_summary(&mut self, summary: mcap::Summary) {
        for (id, ch) in &summary.channels {
            self.channels.insert(*id, ChannelSpec::from_mcap(ch));
        }
        if let Some(st) = &summary.stats {
            self.stats.counts = st
                .channel_message_counts
                .iter()
                .map(|(k, v)| (*k, *v))
                .collect();
            if st.message_count > 0 {
                self.stats.start_ns = Some(st.message_start_time);
                self.stats.end_ns = Some(st.message_end_time);
            }
            self.stats.chunks = st.chunk_count as u64;
        }
        for ci in &summary.chunk_indexes {
            self.stats.compressions.insert(ci.compression.clone());
        }
        if summary.stats.is_none() {
            self.stats.chunks = summary.chunk_indexes.len() as u64;
        }
        self.summary = Some(summary);
    }

    /// A walk without decoding, for a file with no summary: channels, counts, time range, and
    /// where a truncated file stops.
    fn discover(&mut self) -> Result<(), BagError> {
        let mut stats = FileStats::default();
        let mut channels = BTreeMap::new();
        let mut schemas: HashMap<u16, (String, String, Vec<u8>)> = HashMap::new();
        let mut release = Release::new(&self.map);
        let end = walk(
            &self.path,
            &self.map[..],
            &mut |p| release.read_up_to(p),
            &mut |_, rec| {
                match rec {
                    Record::Schema { header, data } => {
                        schemas.entry(header.id).or_insert((
                            header.name,
                            header.encoding,
                            data.into_owned(),
                        ));
                    }
                    Record::Channel(ch) => {
                        channels.entry(ch.id).or_insert(ch);
                    }
                    Record::Message { header, .. } => stats.add(header.channel_id, header.log_time),
                    _ => {}
                }
                Ok(Flow::Continue)
            },
        )?;
        stats.compressions = chunk_compressions(&self.map[..]);
        stats.chunks = stats.compressions.len() as u64;
        for (id, ch) in channels {
            let schema = schemas.get(&ch.schema_id);
            self.channels
                .insert(id, ChannelSpec::from_records(&ch, schema));
        }
        self.stats = stats;
        if let WalkEnd::Truncated { offset, reason } = end {
            let messages: u64 = self.stats.counts.values().sum();
            if messages == 0 && self.channels.is_empty() {
                return Err(BagError::Unrecoverable {
                    path: self.path.clone(),
                    reason: format!("byte {offset}: {reason}"),
                });
            }
            self.recovery = Some(Recovery {
                offset,
                file_len: self.map.len() as u64,
                messages,
                reason,
            });
        }
        Ok(())
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn len(&self) -> u64 {
        self.map.len() as u64
    }

    pub fn is_empty(&self) -> bool {
        self.map.is_empty()
    }

    pub fn channels(&self) -> &BTreeMap<u16, ChannelSpec> {
        &self.channels
    }

    pub fn has_summary(&self) -> bool {
        self.summary.is_some()
    }

    /// Every record of the file in order, chunks expanded: the streamed view.
    pub fn walk(
        &self,
        visit: &mut dyn FnMut(u64, Record<'_>) -> Result<Flow, BagError>,
    ) -> Result<WalkEnd, BagError> {
        let mut release = Release::new(&self.map);
        walk(
            &self.path,
            &self.map[..],
            &mut |p| release.read_up_to(p),
            visit,
        )
    }

    /// Messages that pass `filter`, in file order, each with the file offset of its record
    /// (or of its chunk).
    pub fn read(
        &self,
        filter: &Filter,
        visit: &mut dyn FnMut(RawMessage<'_>) -> Result<Flow, BagError>,
    ) -> Result<(), BagError> {
        let wanted: Option<BTreeSet<u16>> = filter.topics.as_ref().map(|topics| {
            self.channels
                .iter()
                .filter(|(_, c)| topics.iter().any(|t| t == &c.topic))
                .map(|(id, _)| *id)
                .collect()
        });
        let keep = |ch: u16, t: u64| {
            wanted.as_ref().is_none_or(|w| w.contains(&ch)) && filter.contains_time(t)
        };
        let mut on_message = |offset: u64, rec: Record<'_>| -> Result<Flow, BagError> {
            if let Record::Message { header, data } = rec {
                if keep(header.channel_id, header.log_time) {
                    let data: &[u8] = &data;
                    return visit(RawMessage {
                        channel: header.channel_id,
                        log_time: header.log_time,
                        publish_time: header.publish_time,
                        sequence: header.sequence,
                        data,
                        offset,
                    });
                }
            }
            Ok(Flow::Continue)
        };
        let indexed = self
            .summary
            .as_ref()
            .filter(|s| !s.chunk_indexes.is_empty() && (wanted.is_some() || filter.has_time()));
        let mut release = Release::new(&self.map);
        let Some(summary) = indexed else {
            walk(
                &self.path,
                &self.map[..],
                &mut |p| release.read_up_to(p),
                &mut on_message,
            )?;
            return Ok(());
        };
        let mut chunks: Vec<&records::ChunkIndex> = summary
            .chunk_indexes
            .iter()
            .filter(|ci| {
                let overlaps = filter.overlaps(ci.message_start_time, ci.message_end_time);
                // A writer that left message indexes out leaves the offsets empty: read it.
                let has_channel = ci.message_index_offsets.is_empty()
                    || wanted
                        .as_ref()
                        .is_none_or(|w| ci.message_index_offsets.keys().any(|k| w.contains(k)));
                overlaps && has_channel
            })
            .collect();
        chunks.sort_by_key(|ci| ci.chunk_start_offset);
        for ci in chunks {
            let offset = ci.chunk_start_offset;
            let (header, body) = self.chunk_at(offset)?;
            // Checked on the first read only; a poisoned set checks every time.
            let check = !self
                .crc_checked
                .lock()
                .is_ok_and(|checked| checked.contains(&offset));
            let data = decompress_chunk(&self.path, offset, &header, body, check)?;
            if check {
                if let Ok(mut checked) = self.crc_checked.lock() {
                    checked.insert(offset);
                }
            }
            if let Flow::Stop = walk_chunk(&self.path, offset, &data, &mut on_message)? {
                break;
            }
            release.read_up_to(offset.saturating_add(ci.chunk_length) as usize);
        }
        Ok(())
    }

    fn chunk_at(&self, offset: u64) -> Result<(records::ChunkHeader, &[u8]), BagError> {
        let corrupt = |reason: String| BagError::Corrupt {
            path: self.path.clone(),
            offset,
            reason,
        };
        let (op, body) = record_at(&self.map[..], offset as usize)
            .ok_or_else(|| corrupt("chunk index points past the end of the file".into()))?;
        if op != records::op::CHUNK {
            return Err(corrupt(format!(
                "chunk index points at a record of opcode {op:#04x}"
            )));
        }
        match parse(op, body) {
            Ok(Record::Chunk { header, data }) => match data {
                Cow::Borrowed(d) => Ok((header, d)),
                Cow::Owned(_) => Err(corrupt("unexpected owned chunk".into())),
            },
            Ok(_) => Err(corrupt("not a chunk".into())),
            Err(e) => Err(corrupt(format!("chunk header: {e}"))),
        }
    }
}

/// Checks that every length-prefixed string, map and array of a record fits in its body,
/// before the `mcap` crate parses it: its parser reserves a string's claimed length up
/// front, so a record of a few bytes claiming 3 GB would otherwise allocate 3 GB.
fn lengths_fit(op: u8, body: &[u8]) -> bool {
    struct C<'a>(&'a [u8]);
    impl C<'_> {
        fn skip(&mut self, n: usize) -> Option<()> {
            self.0 = self.0.get(n..)?;
            Some(())
        }
        fn u32(&mut self) -> Option<usize> {
            let v = u32::from_le_bytes(self.0.get(..4)?.try_into().ok()?);
            self.skip(4)?;
            Some(v as usize)
        }
        fn u64(&mut self) -> Option<u64> {
            let v = u64::from_le_bytes(self.0.get(..8)?.try_into().ok()?);
            self.skip(8)?;
            Some(v)
        }
        /// A u32-length-prefixed string, or a u32 byte-length-prefixed map or array.
        fn prefixed(&mut self) -> Option<()> {
            let n = self.u32()?;
            self.skip(n)
        }
        /// A byte-length-prefixed run of fixed-size entries: the crate reads whole entries
        /// until it has passed the length, so a length that is not a multiple overruns.
        fn entries(&mut self, size: usize) -> Option<()> {
            let n = self.u32()?;
            if n % size != 0 {
                return None;
            }
            self.skip(n)
        }
        fn map_of_strings(&mut self) -> Option<()> {
            let n = self.u32()?;
            let mut inner = C(self.0.get(..n)?);
            while !inner.0.is_empty() {
                inner.prefixed()?;
                inner.prefixed()?;
            }
            self.skip(n)
        }
    }
    let mut c = C(body);
    let ok = match op {
        records::op::HEADER => c.prefixed().and_then(|_| c.prefixed()),
        records::op::SCHEMA => c
            .skip(2)
            .and_then(|_| c.prefixed())
            .and_then(|_| c.prefixed())
            .and_then(|_| c.prefixed()),
        records::op::CHANNEL => c
            .skip(4)
            .and_then(|_| c.prefixed())
            .and_then(|_| c.prefixed())
            .and_then(|_| c.map_of_strings()),
        records::op::CHUNK => c.skip(28).and_then(|_| c.prefixed()),
        records::op::MESSAGE_INDEX => c.skip(2).and_then(|_| c.entries(16)),
        records::op::CHUNK_INDEX => c
            .skip(32)
            .and_then(|_| c.entries(10))
            .and_then(|_| c.skip(8))
            .and_then(|_| c.prefixed()),
        records::op::ATTACHMENT => c
            .skip(16)
            .and_then(|_| c.prefixed())
            .and_then(|_| c.prefixed())
            .and_then(|_| {
                let n = c.u64()?;
                c.skip(usize::try_from(n).ok()?)?;
                // The crate slices the CRC off the end before checking lengths: it must be there.
                c.skip(4)
            }),
        records::op::ATTACHMENT_INDEX => c
            .skip(40)
            .and_then(|_| c.prefixed())
            .and_then(|_| c.prefixed()),
        records::op::STATISTICS => c.skip(42).and_then(|_| c.entries(10)),
        records::op::METADATA => c.prefixed().and_then(|_| c.map_of_strings()),
        records::op::METADATA_INDEX => c.skip(16).and_then(|_| c.prefixed()),
        _ => Some(()),
    };
    ok.is_some()
}

/// Parses a record whose every length was checked to fit (see [`lengths_fit`]).
fn parse(op: u8, body: &[u8]) -> Result<Record<'_>, String> {
    if !lengths_fit(op, body) {
        return Err(format!(
            "record of opcode {op:#04x}: a length field exceeds the record"
        ));
    }
    mcap::read::parse_record(op, body).map_err(|e| format!("record of opcode {op:#04x}: {e}"))
}

/// Whether every record of the summary section (from the footer's offset to the footer)
/// passes [`lengths_fit`]: only then is the summary handed to the `mcap` crate.
fn summary_is_sane(buf: &[u8]) -> bool {
    let footer_at = buf.len().saturating_sub(MAGIC.len() + RECORD_PREFIX + 20);
    let Some((op, body)) = record_at(buf, footer_at) else {
        return false;
    };
    if op != records::op::FOOTER || body.len() != 20 {
        return false;
    }
    let start = u64::from_le_bytes(body[..8].try_into().unwrap_or_default()) as usize;
    if start == 0 {
        return true;
    }
    if start > footer_at {
        return false;
    }
    let mut pos = start;
    while pos < footer_at {
        let Some((op, body)) = record_at(buf, pos) else {
            return false;
        };
        if !lengths_fit(op, body) {
            return false;
        }
        pos += RECORD_PREFIX + body.len();
    }
    pos == footer_at
}

/// The record at `pos`: its opcode and body, if it lies wholly inside `buf`.
fn record_at(buf: &[u8], pos: usize) -> Option<(u8, &[u8])> {
    let prefix = buf.get(pos..pos.checked_add(RECORD_PREFIX)?)?;
    let op = prefix[0];
    let len = u64::from_le_bytes(prefix[1..9].try_into().ok()?);
    let start = pos + RECORD_PREFIX;
    let end = start.checked_add(usize::try_from(len).ok()?)?;
    Some((op, buf.get(start..end)?))
}

/// Compressions named by the chunks of a file without a summary (a cheap header-only pass).
fn chunk_compressions(buf: &[u8]) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    let mut pos = MAGIC.len();
    while let Some((op, body)) = record_at(buf, pos) {
        if op == records::op::CHUNK {
            if let Ok(Record::Chunk { header, .. }) = parse(op, body) {
                out.insert(header.compression);
            }
        }
        if op == records::op::FOOTER {
            break;
        }
        pos += RECORD_PREFIX + body.len();
    }
    out
}

/// Walks every record from the start magic on, expanding chunks; tells `read_up_to` where
/// each record visited ends.
fn walk(
    path: &Path,
    buf: &[u8],
    read_up_to: &mut dyn FnMut(usize),
    visit: &mut dyn FnMut(u64, Record<'_>) -> Result<Flow, BagError>,
) -> Result<WalkEnd, BagError> {
    let mut pos = MAGIC.len();
    loop {
        read_up_to(pos);
        if pos == buf.len() {
            return Ok(WalkEnd::Truncated {
                offset: pos as u64,
                reason: "the file ends without a footer".into(),
            });
        }
        let Some((op, body)) = record_at(buf, pos) else {
            let left = buf.len() - pos;
            let reason = if left < RECORD_PREFIX {
                format!("the file ends {left} bytes into a record header")
            } else {
                let len = u64::from_le_bytes(buf[pos + 1..pos + 9].try_into().unwrap_or_default());
                format!(
                    "record of opcode {:#04x} claims {len} bytes, {} remain",
                    buf[pos],
                    left - RECORD_PREFIX
                )
            };
            // A recorder killed mid-chunk leaves the chunk's first records intact: keep them.
            if buf[pos] == records::op::CHUNK && left > RECORD_PREFIX {
                if let Flow::Stop =
                    walk_unfinished_chunk(&buf[pos + RECORD_PREFIX..], pos as u64, visit)?
                {
                    return Ok(WalkEnd::Complete);
                }
            }
            return Ok(WalkEnd::Truncated {
                offset: pos as u64,
                reason,
            });
        };
        let offset = pos as u64;
        pos += RECORD_PREFIX + body.len();
        let rec = parse(op, body).map_err(|reason| BagError::Corrupt {
            path: path.to_path_buf(),
            offset,
            reason,
        })?;
        match rec {
            Record::Chunk { header, data } => {
                let data: &[u8] = &data;
                let plain = decompress_chunk(path, offset, &header, data, true)?;
                if let Flow::Stop = walk_chunk(path, offset, &plain, visit)? {
                    return Ok(WalkEnd::Complete);
                }
            }
            Record::Footer(f) => {
                if let Flow::Stop = visit(offset, Record::Footer(f))? {
                    return Ok(WalkEnd::Complete);
                }
                return Ok(if buf[pos..].starts_with(MAGIC) {
                    WalkEnd::Complete
                } else {
                    WalkEnd::Truncated {
                        offset: pos as u64,
                        reason: "no end magic after the footer".into(),
                    }
                });
            }
            rec => {
                if let Flow::Stop = visit(offset, rec)? {
                    return Ok(WalkEnd::Complete);
                }
            }
        }
    }
}

/// The complete records at the start of a chunk cut short by the end of the file.
fn walk_unfinished_chunk(
    partial: &[u8],
    offset: u64,
    visit: &mut dyn FnMut(u64, Record<'_>) -> Result<Flow, BagError>,
) -> Result<Flow, BagError> {
    let Some((compression, data)) = unfinished_chunk_parts(partial) else {
        return Ok(Flow::Continue);
    };
    let plain: Cow<'_, [u8]> = match compression {
        "" => Cow::Borrowed(data),
        "zstd" | "lz4" => {
            let mut buf = Vec::new();
            // Whatever decompresses before the cut is kept; the error at the cut is expected.
            let _ = if compression == "zstd" {
                zstd::stream::read::Decoder::with_buffer(data)
                    .and_then(|mut d| d.read_to_end(&mut buf))
            } else {
                lz4::Decoder::new(data).and_then(|mut d| d.read_to_end(&mut buf))
            };
            Cow::Owned(buf)
        }
        _ => return Ok(Flow::Continue),
    };
    let mut pos = 0;
    while let Some((op, body)) = record_at(&plain, pos) {
        pos += RECORD_PREFIX + body.len();
        let Ok(rec) = parse(op, body) else {
            break;
        };
        if let Flow::Stop = visit(offset, rec)? {
            return Ok(Flow::Stop);
        }
    }
    Ok(Flow::Continue)
}

/// Compression and the records bytes present of a chunk body cut short.
fn unfinished_chunk_parts(body: &[u8]) -> Option<(&str, &[u8])> {
    // start time, end time, uncompressed size (u64 each), uncompressed crc (u32)
    let mut at = 8 * 3 + 4;
    let name_len = u32::from_le_bytes(body.get(at..at + 4)?.try_into().ok()?) as usize;
    at += 4;
    let name = std::str::from_utf8(body.get(at..at.checked_add(name_len)?)?).ok()?;
    at += name_len;
    let size = u64::from_le_bytes(body.get(at..at + 8)?.try_into().ok()?);
    at += 8;
    let rest = body.get(at..)?;
    let end = rest.len().min(usize::try_from(size).unwrap_or(usize::MAX));
    Some((name, &rest[..end]))
}

/// Walks the records inside one decompressed chunk; `offset` is the chunk's in the file.
fn walk_chunk(
    path: &Path,
    offset: u64,
    data: &[u8],
    visit: &mut dyn FnMut(u64, Record<'_>) -> Result<Flow, BagError>,
) -> Result<Flow, BagError> {
    let mut pos = 0;
    while pos < data.len() {
        let (op, body) = record_at(data, pos).ok_or_else(|| BagError::Corrupt {
            path: path.to_path_buf(),
            offset,
            reason: format!("chunk ends inside a record at chunk byte {pos}"),
        })?;
        let rec = parse(op, body).map_err(|reason| BagError::Corrupt {
            path: path.to_path_buf(),
            offset,
            reason: format!("{reason} (at chunk byte {pos})"),
        })?;
        pos += RECORD_PREFIX + body.len();
        if let Flow::Stop = visit(offset, rec)? {
            return Ok(Flow::Stop);
        }
    }
    Ok(Flow::Continue)
}

/// A chunk's records: borrowed when stored plain, else decompressed into a buffer that can
/// never grow past the size the chunk declares (nor past what the input really expands to);
/// its CRC checked when `check_crc` (and the writer stored one).
fn decompress_chunk<'a>(
    path: &Path,
    offset: u64,
    header: &records::ChunkHeader,
    data: &'a [u8],
    check_crc: bool,
) -> Result<Cow<'a, [u8]>, BagError> {
    let corrupt = |reason: String| BagError::Corrupt {
        path: path.to_path_buf(),
        offset,
        reason,
    };
    let size = header.uncompressed_size;
    if size > MAX_CHUNK {
        return Err(corrupt(format!(
            "chunk claims {size} bytes uncompressed (more than 1 GiB)"
        )));
    }
    let out: Cow<'a, [u8]> = match header.compression.as_str() {
        "" => Cow::Borrowed(data),
        c @ ("zstd" | "lz4") => {
            let mut buf = Vec::new();
            // Reserve what the input could plausibly expand to, not what a header claims.
            let plausible = (data.len() as u64)
                .saturating_mul(32)
                .saturating_add(1 << 16);
            buf.reserve(size.min(plausible) as usize);
            let limit = size.saturating_add(1);
            let read = if c == "zstd" {
                zstd::stream::read::Decoder::with_buffer(data)
                    .and_then(|d| d.take(limit).read_to_end(&mut buf))
            } else {
                lz4::Decoder::new(data).and_then(|d| d.take(limit).read_to_end(&mut buf))
            };
            read.map_err(|e| corrupt(format!("{c} chunk does not decompress: {e}")))?;
            Cow::Owned(buf)
        }
        other => return Err(corrupt(format!("unsupported chunk compression `{other}`"))),
    };
    if out.len() as u64 != size {
        return Err(corrupt(format!(
            "chunk declares {size} bytes uncompressed, holds {}",
            out.len()
        )));
    }
    if check_crc && header.uncompressed_crc != 0 {
        let crc = crc32fast::hash(&out);
        if crc != header.uncompressed_crc {
            return Err(corrupt(format!(
                "chunk CRC mismatch (stored {:08x}, computed {crc:08x})",
                header.uncompressed_crc
            )));
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_string_longer_than_its_record_is_refused_before_parsing() {
        // A Header record claiming a 3 GB profile string in 12 bytes (found by fuzzing: the
        // mcap crate would reserve the 3 GB).
        let mut body = (3_000_000_000u32).to_le_bytes().to_vec();
        body.extend([b'x'; 8]);
        assert!(!lengths_fit(records::op::HEADER, &body));
        assert!(parse(records::op::HEADER, &body)
            .unwrap_err()
            .contains("exceeds"));
        let mut ok = 1u32.to_le_bytes().to_vec();
        ok.push(b'p');
        ok.extend(0u32.to_le_bytes());
        assert!(lengths_fit(records::op::HEADER, &ok));
        assert!(parse(records::op::HEADER, &ok).is_ok());
    }
}
