//! Output files that never destroy an input: a command refuses an output that is one of its
//! inputs (or another of its outputs), and writes a file it makes whole beside the final
//! path, renaming it into place only when complete: a command that fails half-way or is
//! stopped leaves the old file (or none), never a truncated one.

use anyhow::Context;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Whether `a` and `b` name one file: the same file on disk (however reached: links, `..`),
/// or, for paths not made yet, the same absolute path.
fn same(a: &Path, b: &Path) -> bool {
    if same_file::is_same_file(a, b).unwrap_or(false) {
        return true;
    }
    matches!(
        (std::path::absolute(a), std::path::absolute(b)),
        (Ok(x), Ok(y)) if x == y
    )
}

/// The (flag, path) pairs of the options given.
pub fn given<'a>(options: &[(&'a str, Option<&'a Path>)]) -> Vec<(&'a str, &'a Path)> {
    options.iter().filter_map(|&(f, p)| Some((f, p?))).collect()
}

/// Refuses outputs (flag, path) that are one of the inputs (flag, path) or one another.
pub fn distinct(inputs: &[(&str, &Path)], outputs: &[(&str, &Path)]) -> anyhow::Result<()> {
    for (k, (oflag, o)) in outputs.iter().enumerate() {
        for (iflag, i) in inputs {
            anyhow::ensure!(
                !same(o, i),
                "{oflag} {}: that is the input ({iflag}); a command never writes over its own input",
                o.display()
            );
        }
        for (flag, other) in &outputs[..k] {
            anyhow::ensure!(
                !same(o, other),
                "{oflag} and {flag} are both {}: give each output its own file",
                o.display()
            );
        }
    }
    Ok(())
}

/// A file written beside `path` and renamed onto it by [`commit`](NewFile::commit);
/// dropped before that, it is removed and `path` is untouched.
pub struct NewFile {
    tmp: tempfile::NamedTempFile,
    path: PathBuf,
}

impl NewFile {
    /// Starts `path` (its directory must exist).
    pub fn create(path: &Path) -> anyhow::Result<NewFile> {
        let dir = match path.parent() {
            Some(d) if !d.as_os_str().is_empty() => d,
            _ => Path::new("."),
        };
        let name = path.file_name().unwrap_or_default().to_string_lossy();
        let tmp = tempfile::Builder::new()
            .prefix(&format!(".{name}."))
            .suffix(".part")
            .tempfile_in(dir)
            .with_context(|| format!("cannot create {}", path.display()))?;
        Ok(NewFile {
            tmp,
            path: path.to_path_buf(),
        })
    }

    /// The temporary file's path (for a writer that opens files by name).
    pub fn tmp_path(&self) -> &Path {
        self.tmp.path()
    }

    /// A handle to write through (the same open file).
    pub fn writer(&self) -> anyhow::Result<std::fs::File> {
        self.tmp
            .as_file()
            .try_clone()
            .with_context(|| format!("cannot write {}", self.path.display()))
    }

    /// Puts the complete file in place (over an older one).
    pub fn commit(self) -> anyhow::Result<()> {
        let path = self.path;
        self.tmp
            .as_file()
            .sync_all()
            .with_context(|| format!("cannot write {}", path.display()))?;
        self.tmp
            .persist(&path)
            .map_err(|e| anyhow::anyhow!("cannot write {}: {}", path.display(), e.error))?;
        Ok(())
    }
}

/// Writes `bytes` to `path` whole or not at all.
pub fn write_whole(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    let f = NewFile::create(path)?;
    f.writer()?
        .write_all(bytes)
        .with_context(|| format!("cannot write {}", path.display()))?;
    f.commit()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_output_that_is_an_input_is_refused_however_it_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let s = dir.path().join("s.mcap");
        std::fs::write(&s, b"x").unwrap();
        let other = dir.path().join("sub/../s.mcap");
        std::fs::create_dir(dir.path().join("sub")).unwrap();
        let e = distinct(&[("SESSION", &s)], &[("--csv", &other)]).unwrap_err();
        assert!(e.to_string().contains("that is the input (SESSION)"), "{e}");
        let new = dir.path().join("new.csv");
        let e = distinct(&[], &[("--csv", &new), ("--candump", &new)]).unwrap_err();
        assert!(e.to_string().contains("--candump and --csv"), "{e}");
        assert!(distinct(&[("SESSION", &s)], &[("--csv", &new)]).is_ok());
    }

    #[test]
    fn a_new_file_replaces_the_old_only_when_committed() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("m.toml");
        std::fs::write(&p, b"old").unwrap();
        let f = NewFile::create(&p).unwrap();
        f.writer().unwrap().write_all(b"half").unwrap();
        drop(f);
        assert_eq!(std::fs::read(&p).unwrap(), b"old");
        assert_eq!(
            std::fs::read_dir(dir.path()).unwrap().count(),
            1,
            "no temporary left"
        );
        write_whole(&p, b"new").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"new");
    }
}
