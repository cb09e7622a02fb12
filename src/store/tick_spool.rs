//! A recording's ticks kept in a file while its bag is imported, so that memory holds a
//! block of them and not the recording: pass one appends each tick as it is made, and the
//! store reads them back a block at a time when it commits the recording.
//!
//! The file is unnamed (unlinked as soon as it is made, where the system allows): nothing
//! is left behind by a crash, and it lives on the disk of the directory it was made in
//! (an import makes it beside its dataset), not in memory as a tmpfs `/tmp` would hold it.

use std::fs::File;
use std::io::{Read, Seek, SeekFrom, Write};
use std::ops::Range;
use std::path::{Path, PathBuf};

use super::{StoreError, TickBlocks, TickRows};
use crate::joints::JOINT_COUNT;
use crate::recording::{GameState, Tick, Ticks};

/// Bytes of one tick in the file: its time, both joint sets, the quaternion, roll, pitch
/// (little-endian) and the game state (one byte).
const ROW_BYTES: usize = 8 + 8 * (2 * JOINT_COUNT + 4 + 2) + 1;

/// The game states by their byte in the file.
const GAME_STATES: [GameState; 4] = [
    GameState::Playing,
    GameState::Positioning,
    GameState::Stopped,
    GameState::Unknown,
];

/// Ticks, the first `on_disk` of them in a file and the rest in memory.
pub struct TickSpool {
    /// Where a file is made, once a block is full; `None`: every tick stays in memory.
    dir: Option<PathBuf>,
    /// The file and the name it was made with (for errors; unlinked already on Unix).
    file: Option<(File, PathBuf)>,
    on_disk: usize,
    /// The ticks after those in the file.
    tail: Ticks,
    /// How many ticks the tail holds before they are written out.
    block: usize,
}

impl TickSpool {
    /// Ticks written out 512 at a time (190 kB, ten seconds at 50 Hz).
    pub const BLOCK: usize = 512;

    /// A spool writing to a file in `dir` every `block` ticks, or keeping them all in memory
    /// (`None`).
    pub fn new(dir: Option<PathBuf>, block: usize) -> TickSpool {
        TickSpool {
            dir,
            file: None,
            on_disk: 0,
            tail: Ticks::default(),
            block: block.max(1),
        }
    }

    pub fn len(&self) -> usize {
        self.on_disk + self.tail.len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Whether some ticks are in the file (else all are in memory).
    pub fn is_on_disk(&self) -> bool {
        self.on_disk > 0
    }

    pub fn push(&mut self, tick: &Tick) -> Result<(), StoreError> {
        self.tail.push(tick);
        if self.dir.is_some() && self.tail.len() >= self.block {
            self.write_out()?;
        }
        Ok(())
    }

    /// Keeps the first `n` ticks.
    pub fn truncate(&mut self, n: usize) {
        if n >= self.on_disk {
            self.tail.truncate(n - self.on_disk);
        } else {
            self.tail = Ticks::default();
            self.on_disk = n;
        }
    }

    /// Every tick, in memory.
    pub fn into_ticks(mut self) -> Result<Ticks, StoreError> {
        if !self.is_on_disk() {
            return Ok(std::mem::take(&mut self.tail));
        }
        self.read(0..self.len())
    }

    /// Appends the tail to the file (making it first).
    fn write_out(&mut self) -> Result<(), StoreError> {
        if self.file.is_none() {
            let dir = self.dir.as_deref().unwrap_or(Path::new("."));
            self.file = Some(make_file(dir)?);
        }
        let Some((file, path)) = &mut self.file else {
            return Ok(());
        };
        let mut bytes = Vec::with_capacity(self.tail.len() * ROW_BYTES);
        for k in 0..self.tail.len() {
            encode(&self.tail.tick(k), &mut bytes);
        }
        let at = (self.on_disk * ROW_BYTES) as u64;
        file.seek(SeekFrom::Start(at))
            .and_then(|_| file.write_all(&bytes))
            .map_err(StoreError::io(path))?;
        self.on_disk += self.tail.len();
        self.tail = Ticks::default();
        Ok(())
    }

    /// Ticks `rows`, from the file and the tail.
    fn read(&self, rows: Range<usize>) -> Result<Ticks, StoreError> {
        let mut out = Ticks::default();
        let from_disk = rows.start..rows.end.min(self.on_disk);
        if let (Some((file, path)), false) = (&self.file, from_disk.is_empty()) {
            let mut bytes = vec![0u8; from_disk.len() * ROW_BYTES];
            let mut f = file;
            f.seek(SeekFrom::Start((from_disk.start * ROW_BYTES) as u64))
                .and_then(|_| f.read_exact(&mut bytes))
                .map_err(StoreError::io(path))?;
            for (k, row) in bytes.chunks_exact(ROW_BYTES).enumerate() {
                let tick = decode(row).ok_or_else(|| StoreError::Invalid {
                    path: path.clone(),
                    reason: format!("tick {}: no such game state", from_disk.start + k),
                })?;
                out.push(&tick);
            }
        }
        for k in rows.start.max(self.on_disk)..rows.end {
            out.push(&self.tail.tick(k - self.on_disk));
        }
        Ok(out)
    }
}

/// Every tick in memory.
impl Default for TickSpool {
    fn default() -> Self {
        TickSpool::new(None, TickSpool::BLOCK)
    }
}

impl TickRows for TickSpool {
    fn len(&self) -> usize {
        TickSpool::len(self)
    }

    fn with_rows(&self, rows: Range<usize>, f: &mut TickBlocks<'_>) -> Result<(), StoreError> {
        let block = self.read(rows)?;
        f(&block, 0..block.len())
    }
}

/// A new file in `dir`, unlinked at once where the system allows (Unix keeps it while open).
fn make_file(dir: &Path) -> Result<(File, PathBuf), StoreError> {
    static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let n = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let path = dir.join(format!(".ticks-{}-{n}.spool", std::process::id()));
    let file = File::options()
        .read(true)
        .write(true)
        .create_new(true)
        .open(&path)
        .map_err(StoreError::io(&path))?;
    // Where unlinking an open file fails (Windows), `Drop` removes it.
    let _ = std::fs::remove_file(&path);
    Ok((file, path))
}

impl Drop for TickSpool {
    fn drop(&mut self) {
        if let Some((_, path)) = &self.file {
            let _ = std::fs::remove_file(path);
        }
    }
}

fn encode(t: &Tick, out: &mut Vec<u8>) {
    out.extend_from_slice(&t.time_ns.to_le_bytes());
    let floats = t
        .joint_state
        .iter()
        .chain(&t.joint_command)
        .chain(&t.orientation)
        .chain([&t.roll, &t.pitch]);
    for v in floats {
        out.extend_from_slice(&v.to_le_bytes());
    }
    let game = GAME_STATES.iter().position(|g| *g == t.game_state);
    out.push(game.unwrap_or(GAME_STATES.len()) as u8);
}

/// A tick from its `ROW_BYTES` bytes; `None` for an unknown game state byte.
fn decode(row: &[u8]) -> Option<Tick> {
    let mut words = row
        .chunks_exact(8)
        .map(|w| <[u8; 8]>::try_from(w).unwrap_or_default());
    let time_ns = i64::from_le_bytes(words.next()?);
    let mut float = || words.next().map(f64::from_le_bytes).unwrap_or_default();
    let mut tick = Tick {
        time_ns,
        joint_state: std::array::from_fn(|_| float()),
        joint_command: std::array::from_fn(|_| float()),
        orientation: std::array::from_fn(|_| float()),
        roll: 0.0,
        pitch: 0.0,
        game_state: GameState::Unknown,
    };
    tick.roll = float();
    tick.pitch = float();
    tick.game_state = *GAME_STATES.get(usize::from(*row.last()?))?;
    Some(tick)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::SplitMix;

    fn random_ticks(n: usize, seed: u64) -> Ticks {
        let mut rng = SplitMix(seed);
        let mut t = Ticks::default();
        for k in 0..n {
            let mut f = || rng.uniform(-4.0, 4.0);
            let tick = Tick {
                time_ns: 1_000_000_000 + 20_000_000 * k as i64,
                joint_state: std::array::from_fn(|_| f()),
                joint_command: std::array::from_fn(|_| f()),
                orientation: std::array::from_fn(|_| f()),
                roll: f(),
                pitch: f(),
                game_state: GAME_STATES[k % GAME_STATES.len()],
            };
            t.push(&tick);
        }
        t
    }

    fn blocks(rows: &dyn TickRows, size: usize) -> Vec<Ticks> {
        let mut out = Vec::new();
        rows.each_block(size, &mut |t, r| {
            let mut b = Ticks::default();
            r.for_each(|k| b.push(&t.tick(k)));
            out.push(b);
            Ok(())
        })
        .expect("blocks");
        out
    }

    /// Spooled to a file and read back, cut anywhere, in blocks of any size: the same ticks,
    /// bit for bit, as kept in memory.
    #[test]
    fn spooled_ticks_read_back_as_kept() {
        let dir = std::env::temp_dir().join(format!("soccerdata-spool-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let all = random_ticks(300, 7);
        for (block, cut) in [
            (16, 300),
            (16, 37),
            (16, 64),
            (7, 299),
            (300, 300),
            (512, 5),
        ] {
            let mut spool = TickSpool::new(Some(dir.clone()), block);
            for k in 0..all.len() {
                spool.push(&all.tick(k)).expect("push");
            }
            assert_eq!(spool.is_on_disk(), block <= all.len());
            spool.truncate(cut);
            let mut kept = all.clone();
            kept.truncate(cut);
            assert_eq!(spool.len(), cut);
            for size in [1, 10, 3000] {
                assert_eq!(
                    blocks(&spool, size),
                    blocks(&kept, size),
                    "{block} {cut} {size}"
                );
            }
            assert_eq!(spool.into_ticks().expect("read"), kept);
        }
        // Unlinked at once: the directory holds nothing.
        let left = std::fs::read_dir(&dir).expect("dir").count();
        let _ = std::fs::remove_dir(&dir);
        assert_eq!(left, 0);
    }

    #[test]
    fn an_unknown_game_state_byte_is_refused() {
        let t = random_ticks(1, 1);
        let mut bytes = Vec::new();
        encode(&t.tick(0), &mut bytes);
        assert_eq!(bytes.len(), ROW_BYTES);
        assert_eq!(decode(&bytes), Some(t.tick(0)));
        *bytes.last_mut().expect("a byte") = 9;
        assert_eq!(decode(&bytes), None);
    }
}
