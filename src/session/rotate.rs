//! A recording split into files by size or duration, without losing or repeating a message.
//!
//! The switch happens only at a link read (before it is written), so every file holds whole
//! link reads, the samples decoded from them, and what followed; a frame split across two
//! reads belongs to the file of its second half. Every file starts with the same `gyrobridge`
//! metadata and, once known, the `board` record. `replay A B C` of the parts in order is the
//! whole run again.

use super::{McapRecorder, SessionMeta};
use crate::pipeline::{Event, Output};
use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// When a new file starts.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Rotation {
    /// After the file reached this size, bytes (it grows a chunk, at most 0.5 s, at a time).
    pub max_bytes: Option<u64>,
    /// After this much host time since the file's first link read, ns.
    pub max_ns: Option<i64>,
}

/// Records into one file, or a sequence of them under [`Rotation`].
pub struct RotatingRecorder {
    base: PathBuf,
    meta: SessionMeta,
    rotation: Rotation,
    board: Option<crate::board::Board>,
    current: McapRecorder<BufWriter<std::fs::File>>,
    /// Host time of the current file's first link read, ns.
    file_start_ns: Option<i64>,
    /// Every file written, in order.
    pub files: Vec<PathBuf>,
    done_messages: u64,
}

impl RotatingRecorder {
    /// Starts recording at `--record PATH` (a directory or FILE.mcap; see
    /// [`super::record_path`]) at UNIX time `unix_s`.
    pub fn create(
        base: &Path,
        unix_s: i64,
        meta: SessionMeta,
        rotation: Rotation,
    ) -> std::io::Result<RotatingRecorder> {
        let path = super::record_path(base, unix_s)?;
        let current = McapRecorder::create(&path, &meta)?;
        Ok(RotatingRecorder {
            base: base.to_path_buf(),
            meta,
            rotation,
            board: None,
            current,
            file_start_ns: None,
            files: vec![path],
            done_messages: 0,
        })
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        &self.current.path
    }

    /// Messages written over all files.
    pub fn messages(&self) -> u64 {
        self.done_messages + self.current.messages
    }

    fn due(&self, rx_ns: i64) -> bool {
        let Some(start) = self.file_start_ns else {
            return false;
        };
        if self.rotation.max_ns.is_some_and(|d| rx_ns - start >= d) {
            return true;
        }
        self.rotation
            .max_bytes
            .is_some_and(|b| std::fs::metadata(&self.current.path).is_ok_and(|m| m.len() >= b))
    }

    /// The next file's path: a directory gets a name by the start time (with `_2`, `_3`, ...
    /// when that second is taken); FILE.mcap gets `FILE_002.mcap`, `FILE_003.mcap`, ...
    fn next_path(&self, rx_ns: i64) -> std::io::Result<PathBuf> {
        let part = self.files.len() + 1;
        if self.base.extension().is_some_and(|e| e == "mcap") {
            let stem = self.base.file_stem().unwrap_or_default().to_string_lossy();
            return Ok(self.base.with_file_name(format!("{stem}_{part:03}.mcap")));
        }
        let first = super::record_path(&self.base, rx_ns.div_euclid(1_000_000_000))?;
        let mut p = first.clone();
        let mut k = 2;
        while p.exists() || self.files.contains(&p) {
            let stem = first.file_stem().unwrap_or_default().to_string_lossy();
            p = first.with_file_name(format!("{stem}_{k}.mcap"));
            k += 1;
        }
        Ok(p)
    }

    fn rotate(&mut self, rx_ns: i64) -> std::io::Result<()> {
        let path = self.next_path(rx_ns)?;
        let mut next = McapRecorder::create(&path, &self.meta)?;
        if let Some(b) = &self.board {
            next.event(&Event::Board(b))?;
        }
        self.current.finish()?;
        let old = std::mem::replace(&mut self.current, next);
        self.done_messages += old.messages;
        self.files.push(path);
        self.file_start_ns = None;
        Ok(())
    }
}

impl Output for RotatingRecorder {
    fn event(&mut self, ev: &Event<'_>) -> std::io::Result<()> {
        match ev {
            Event::LinkRead { rx_ns, .. } => {
                if self.due(*rx_ns) {
                    self.rotate(*rx_ns)?;
                }
                self.file_start_ns.get_or_insert(*rx_ns);
            }
            Event::Board(b) => self.board = Some((*b).clone()),
            _ => {}
        }
        self.current.event(ev)
    }

    fn finish(&mut self) -> std::io::Result<()> {
        Output::finish(&mut self.current)
    }
}
