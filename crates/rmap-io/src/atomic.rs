use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::{Error, Result};

/// An output that appears whole or not at all.
///
/// Writes go to a temporary file beside the target, which is renamed over it by
/// [`AtomicFile::commit`]. Dropped without a commit (an error on the way), the
/// temporary file is removed and whatever the target held is kept. `-` writes to
/// standard output instead.
pub struct AtomicFile {
    name: String,
    target: Option<PathBuf>,
    tmp: Option<tempfile::NamedTempFile>,
    out: Box<dyn Write + Send>,
}

impl AtomicFile {
    /// Start writing `path` (`-` for standard output).
    pub fn create(path: impl AsRef<Path>) -> Result<AtomicFile> {
        let path = path.as_ref();
        let name = path.display().to_string();
        if path == Path::new("-") {
            return Ok(AtomicFile {
                name: "<stdout>".to_owned(),
                target: None,
                tmp: None,
                out: Box::new(BufWriter::with_capacity(1 << 16, std::io::stdout())),
            });
        }
        let dir = match path.parent() {
            Some(d) if !d.as_os_str().is_empty() => d,
            _ => Path::new("."),
        };
        let file_name =
            path.file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default();
        let tmp = tempfile::Builder::new()
            .prefix(&format!(".{file_name}."))
            .suffix(".tmp")
            .tempfile_in(dir)
            .map_err(|e| Error::io(&name, e))?;
        let file: File = tmp.as_file().try_clone().map_err(|e| Error::io(&name, e))?;
        Ok(AtomicFile {
            name,
            target: Some(path.to_owned()),
            tmp: Some(tmp),
            out: Box::new(BufWriter::with_capacity(1 << 20, file)),
        })
    }

    /// The output's display name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Finish: flush, then move the file into place.
    pub fn commit(mut self) -> Result<()> {
        self.out.flush().map_err(|e| Error::io(&self.name, e))?;
        if let (Some(tmp), Some(target)) = (self.tmp.take(), self.target.take()) {
            tmp.as_file().sync_all().map_err(|e| Error::io(&self.name, e))?;
            tmp.persist(&target).map_err(|e| Error::io(&self.name, e.error))?;
        }
        Ok(())
    }
}

impl Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.out.write(buf)
    }

    fn write_all(&mut self, buf: &[u8]) -> std::io::Result<()> {
        self.out.write_all(buf)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn appears_only_on_commit() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("out.csv");
        std::fs::write(&target, "old").unwrap();
        {
            let mut f = AtomicFile::create(&target).unwrap();
            f.write_all(b"new").unwrap();
            // dropped without commit
        }
        assert_eq!(std::fs::read_to_string(&target).unwrap(), "old");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1, "temp file left behind");
        let mut f = AtomicFile::create(&target).unwrap();
        f.write_all(b"new").unwrap();
        f.commit().unwrap();
        assert_eq!(std::fs::read_to_string(&target).unwrap(), "new");
    }
}
