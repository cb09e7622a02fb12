//! Recognising SQLite files by their header: a rosbag2 `.db3` (in `bag`) and a SQLite
//! dataset (in `store`) are told from MCAP files and directories the same way.

use std::io::Read;
use std::path::Path;

/// The first 16 bytes of every SQLite 3 database.
const MAGIC: &[u8; 16] = b"SQLite format 3\0";

/// Whether `path` starts with the SQLite header (false for directories and short files).
pub fn is_sqlite(path: &Path) -> std::io::Result<bool> {
    if path.is_dir() {
        return Ok(false);
    }
    let mut head = [0u8; 16];
    let n = std::fs::File::open(path)?.read(&mut head)?;
    Ok(head[..n] == MAGIC[..])
}
