//! Files from outside, read with care: only regular files (a FIFO would block for ever, a
//! device such as `/dev/zero` never ends), and configuration files capped in size. The
//! errors leave the path to the caller, which names it.

use std::io::{Error, ErrorKind};
use std::path::Path;

/// Largest configuration file read (a board.toml, a noise model, a segments file), bytes:
/// 1 MiB, far above any real one.
pub const CONFIG_MAX_BYTES: u64 = 1 << 20;

/// The size of `path` if it is a regular file of at most `max` bytes (`None`: any size).
pub fn check(path: &Path, max: Option<u64>) -> std::io::Result<u64> {
    let m = std::fs::metadata(path)?;
    let t = m.file_type();
    if !t.is_file() {
        let what = if t.is_dir() {
            "a directory"
        } else {
            "not a regular file (a FIFO, a socket or a device)"
        };
        return Err(Error::new(ErrorKind::InvalidInput, format!("is {what}")));
    }
    if let Some(max) = max
        && m.len() > max
    {
        return Err(Error::new(
            ErrorKind::InvalidInput,
            format!(
                "is {} bytes, over the {max} a configuration file may have",
                m.len()
            ),
        ));
    }
    Ok(m.len())
}

/// A configuration file's text (a regular file of at most [`CONFIG_MAX_BYTES`], UTF-8).
pub fn config_text(path: &Path) -> std::io::Result<String> {
    check(path, Some(CONFIG_MAX_BYTES))?;
    std::fs::read_to_string(path)
}

/// A data file's bytes (a regular file, any size).
pub fn data(path: &Path) -> std::io::Result<Vec<u8>> {
    check(path, None)?;
    std::fs::read(path)
}

/// A data file's text (a regular file, any size, UTF-8).
pub fn data_text(path: &Path) -> std::io::Result<String> {
    check(path, None)?;
    std::fs::read_to_string(path)
}

/// The 1-based line of byte `at` of `text` (for errors that name a place in a file).
pub fn line_of(text: &str, at: usize) -> usize {
    text[..at.min(text.len())].matches('\n').count() + 1
}

/// The key written on the line holding byte `at`, if that line reads `key = ...` (a TOML
/// error's span points at the value; the message names no key).
pub fn key_at(text: &str, at: usize) -> Option<String> {
    let at = at.min(text.len());
    let start = text[..at].rfind('\n').map_or(0, |i| i + 1);
    let line = text[start..].lines().next().unwrap_or("");
    let key: String = line
        .trim_start()
        .chars()
        .take_while(|c| c.is_ascii_alphanumeric() || *c == '_' || *c == '-')
        .collect();
    (!key.is_empty()).then_some(key)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn devices_directories_and_oversized_configs_are_refused() {
        let e = config_text(Path::new("/dev/zero")).unwrap_err();
        assert!(e.to_string().contains("not a regular file"), "{e}");
        let dir = tempfile::tempdir().unwrap();
        assert!(
            data(dir.path())
                .unwrap_err()
                .to_string()
                .contains("a directory")
        );
        let big = dir.path().join("big.toml");
        std::fs::write(&big, vec![b'#'; (CONFIG_MAX_BYTES + 1) as usize]).unwrap();
        assert!(
            config_text(&big)
                .unwrap_err()
                .to_string()
                .contains("over the")
        );
        assert_eq!(data_text(&big).unwrap().len() as u64, CONFIG_MAX_BYTES + 1);
    }
}
