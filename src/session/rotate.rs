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

/// `--record FILE.mcap` (a file) rather than a directory.
fn is_file(base: &Path) -> bool {
    base.extension().is_some_and(|e| e == "mcap")
}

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
        let current = if is_file(base) {
            McapRecorder::create(&path, &meta)?
        } else {
            McapRecorder::create_free(&path, &meta)?
        };
        let path = current.path.clone();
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

    /// The next file: in a directory, named by its start time (the first free one of
    /// `gyro-..._HHMMSS.mcap`, `_002`, `_003`, ...); for FILE.mcap, `FILE_002.mcap`,
    /// `FILE_003.mcap`, ... (zero-padded: the parts sort in play order).
    fn next_file(&self, rx_ns: i64) -> std::io::Result<McapRecorder<BufWriter<std::fs::File>>> {
        if is_file(&self.base) {
            let part = self.files.len() + 1;
            let stem = self.base.file_stem().unwrap_or_default().to_string_lossy();
            let path = self.base.with_file_name(format!("{stem}_{part:03}.mcap"));
            return McapRecorder::create(&path, &self.meta);
        }
        let first = super::record_path(&self.base, rx_ns.div_euclid(1_000_000_000))?;
        McapRecorder::create_free(&first, &self.meta)
    }

    fn rotate(&mut self, rx_ns: i64) -> std::io::Result<()> {
        let mut next = self.next_file(rx_ns)?;
        let path = next.path.clone();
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::{Event, Output};

    fn meta() -> SessionMeta {
        SessionMeta {
            version: "test".into(),
            framing: Default::default(),
            estimator: None,
            send_results_hz: None,
            board_toml: None,
            link: None,
        }
    }

    /// Issue 14, item 3: two recordings started in the same second into one directory get
    /// a file each; an existing FILE.mcap is refused, never overwritten.
    #[test]
    fn recordings_started_in_the_same_second_never_share_or_overwrite_a_file() {
        let dir = tempfile::tempdir().unwrap();
        let t = 1_797_275_707;
        let mut a = RotatingRecorder::create(dir.path(), t, meta(), Rotation::default()).unwrap();
        let mut b = RotatingRecorder::create(dir.path(), t, meta(), Rotation::default()).unwrap();
        assert_ne!(a.path(), b.path());
        for r in [&mut a, &mut b] {
            r.event(&Event::LinkRead {
                rx_ns: t * 1_000_000_000,
                now_s: 0.0,
                bytes: b"x",
            })
            .unwrap();
            Output::finish(r).unwrap();
        }
        let mut names: Vec<String> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        assert_eq!(
            names,
            [
                "gyro-2026-12-14_191507.mcap",
                "gyro-2026-12-14_191507_002.mcap"
            ]
        );
        let file = dir.path().join("s.mcap");
        std::fs::write(&file, b"keep me").unwrap();
        let e = RotatingRecorder::create(&file, t, meta(), Rotation::default())
            .err()
            .expect("an existing file is refused");
        assert!(e.to_string().contains("never overwrites"), "{e}");
        assert_eq!(std::fs::read(&file).unwrap(), b"keep me");
    }

    #[test]
    fn rotated_parts_of_a_file_sort_in_play_order_past_nine() {
        let dir = tempfile::tempdir().unwrap();
        let base = dir.path().join("run.mcap");
        let rotation = Rotation {
            max_bytes: None,
            max_ns: Some(1),
        };
        let mut r = RotatingRecorder::create(&base, 0, meta(), rotation).unwrap();
        for k in 0..12i64 {
            r.event(&Event::LinkRead {
                rx_ns: k * 1_000,
                now_s: 0.0,
                bytes: b"x",
            })
            .unwrap();
        }
        Output::finish(&mut r).unwrap();
        let mut sorted = r.files.clone();
        sorted.sort();
        assert_eq!(sorted, r.files);
        assert_eq!(r.files.len(), 12);
    }
}
