//! Outputs that appear whole or not at all (see [`AtomicFile`]).

use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::os::unix::fs::{FileTypeExt, MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::{Duration, SystemTime};

use crate::{Error, Result};

/// The mark in a temporary file's name: `.<file>.rmap-tmp-<pid>-<random>`.
const TMP_MARK: &str = ".rmap-tmp-";

/// A temporary file whose process is alive is still left alone this long (its pid may
/// have been reused by another program).
const STALE_AFTER: Duration = Duration::from_secs(12 * 3600);

/// The temporary files this process has open, removed by [`remove_temp_files`] when a
/// signal ends it.
static PENDING: Mutex<Pending> = Mutex::new(Pending { files: Vec::new(), closing: false });

struct Pending {
    files: Vec<PathBuf>,
    /// Set by [`remove_temp_files`]: the process is ending, no new temporary file.
    closing: bool,
}

impl Pending {
    fn retain(&mut self, f: impl FnMut(&PathBuf) -> bool) {
        self.files.retain(f);
    }
}

fn pending() -> std::sync::MutexGuard<'static, Pending> {
    PENDING.lock().unwrap_or_else(|p| p.into_inner())
}

/// Remove every temporary file this process is writing, and refuse new ones (call it
/// from a signal-handling thread before the process ends: the targets keep what they
/// held).
pub fn remove_temp_files() {
    let mut p = pending();
    p.closing = true;
    for f in p.files.drain(..) {
        let _ = std::fs::remove_file(f);
    }
}

/// How an output is written.
enum Sink {
    /// Standard output, as it goes.
    Stdout,
    /// A device, FIFO or socket, written through as it goes (no rename is possible).
    Direct,
    /// A temporary file beside `target`, renamed over it at commit.
    Replace { tmp: PathBuf, target: PathBuf, file: File },
}

/// An output that appears whole or not at all.
///
/// A regular file (or a missing one) is written to a temporary file beside it,
/// `.<file>.rmap-tmp-<pid>-<random>`, renamed over it by [`AtomicFile::commit`]; dropped
/// without a commit (an error on the way), the temporary file is removed and the target
/// keeps what it held. A symbolic link is followed: its target is replaced, the link
/// stays. A device (`/dev/null`), FIFO or socket is written through directly, and `-`
/// is standard output.
///
/// A new file gets the mode `0666` less the umask; a replaced one keeps its mode (and,
/// where allowed, its owner). Creating an output removes stale temporary files of
/// earlier runs in the same folder (their process is gone, or they are older than
/// 12 hours). Write errors name the output.
pub struct AtomicFile {
    name: String,
    sink: Sink,
    out: BufWriter<Box<dyn Write + Send>>,
}

/// Where an output named `path` really goes: the last component's symbolic links
/// followed (a relative link is read from the link's folder).
pub fn resolve_output(path: &Path) -> PathBuf {
    let mut p = path.to_path_buf();
    for _ in 0..40 {
        match std::fs::symlink_metadata(&p) {
            Ok(m) if m.file_type().is_symlink() => match std::fs::read_link(&p) {
                Ok(link) => {
                    p = match p.parent() {
                        Some(dir) if link.is_relative() => dir.join(link),
                        _ => link,
                    }
                }
                Err(_) => break,
            },
            _ => break,
        }
    }
    p
}

/// True for a name of an open descriptor (`/dev/stdout`, `/dev/fd/N`, `/proc/self/fd/N`),
/// which must be written through, never replaced: a rename would miss what the
/// descriptor is open on.
fn names_descriptor(path: &Path) -> bool {
    ["/dev/stdout", "/dev/stderr", "/dev/fd/", "/proc/"].iter().any(|p| path.starts_with(p))
}

/// A key that is the same for two names of one output (`x`, `./x`, a link to `x`,
/// `-` and `/dev/stdout`), to refuse an output named twice.
pub fn output_key(path: &Path) -> PathBuf {
    let stdout = ["-", "/dev/stdout", "/dev/fd/1", "/proc/self/fd/1"];
    if stdout.iter().any(|s| path == Path::new(s)) {
        return PathBuf::from("/dev/stdout");
    }
    if names_descriptor(path) {
        return path.to_path_buf();
    }
    let p = resolve_output(path);
    if let Ok(c) = std::fs::canonicalize(&p) {
        return c;
    }
    // Not there yet: its folder's canonical path and its name.
    let dir = parent_dir(&p);
    match (std::fs::canonicalize(dir), p.file_name()) {
        (Ok(d), Some(f)) => d.join(f),
        _ => p,
    }
}

fn parent_dir(p: &Path) -> &Path {
    match p.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    }
}

/// A process id that is not running (as far as `/proc` tells; `false` without it).
fn pid_gone(pid: u32) -> bool {
    Path::new("/proc/self").exists() && !Path::new("/proc").join(pid.to_string()).exists()
}

/// Remove the temporary files of earlier runs in `dir` (best effort, errors ignored).
fn remove_stale(dir: &Path) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    let me = std::process::id();
    let now = SystemTime::now();
    for e in entries.flatten() {
        let name = e.file_name();
        let Some(name) = name.to_str() else { continue };
        let Some(at) = name.find(TMP_MARK) else { continue };
        if !name.starts_with('.') {
            continue;
        }
        let rest = &name[at + TMP_MARK.len()..];
        let pid = rest.split('-').next().and_then(|p| p.parse::<u32>().ok());
        let Ok(meta) = e.metadata() else { continue };
        if !meta.is_file() {
            continue;
        }
        let old = meta
            .modified()
            .ok()
            .and_then(|m| now.duration_since(m).ok())
            .is_some_and(|age| age > STALE_AFTER);
        let stale = match pid {
            Some(p) if p == me => false,
            Some(p) => pid_gone(p) || old,
            // The older `.rmap-tmp-XXXXXX` name of map files carried no pid.
            None => old,
        };
        if stale {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

/// Create `.<file>.rmap-tmp-<pid>-<random>` in `dir`, new (never an existing file), with
/// mode 0666 less the umask, as for any new file (tempfile's default is 0600). The caller
/// owns the path: [`AtomicFile`] renames it or removes it.
fn create_temp(dir: &Path, file_name: &str) -> std::io::Result<(File, PathBuf)> {
    let prefix = format!(".{file_name}{TMP_MARK}{}-", std::process::id());
    let tmp = tempfile::Builder::new()
        .prefix(&prefix)
        .rand_bytes(10)
        .permissions(std::fs::Permissions::from_mode(0o666))
        .tempfile_in(dir)?;
    tmp.keep().map_err(|e| e.error)
}

impl AtomicFile {
    /// Start writing `path` (`-` for standard output).
    ///
    /// Fails at once (before any work is spent) when the folder is missing or not
    /// writable or `path` is a folder.
    pub fn create(path: impl AsRef<Path>) -> Result<AtomicFile> {
        let path = path.as_ref();
        if path == Path::new("-") {
            return Ok(AtomicFile::stdout());
        }
        let name = path.display().to_string();
        // What the name finally points at (every link followed).
        let existing = std::fs::metadata(path).ok();
        let special = existing.as_ref().is_some_and(|m| {
            let ft = m.file_type();
            ft.is_char_device() || ft.is_block_device() || ft.is_fifo() || ft.is_socket()
        });
        if existing.as_ref().is_some_and(|m| m.is_dir()) {
            return Err(Error::io(
                &name,
                std::io::Error::new(std::io::ErrorKind::IsADirectory, "is a folder"),
            ));
        }
        let target = resolve_output(path);
        if special || names_descriptor(path) || names_descriptor(&target) {
            // Appending leaves what a shell's `>>` put there and is the same as
            // writing for a device, a FIFO or a file `>` just emptied.
            let file =
                OpenOptions::new().append(true).open(path).map_err(|e| Error::io(&name, e))?;
            return Ok(AtomicFile {
                name,
                sink: Sink::Direct,
                out: BufWriter::with_capacity(1 << 16, Box::new(file)),
            });
        }
        let existing = std::fs::metadata(&target).ok();
        let dir = parent_dir(&target);
        remove_stale(dir);
        let file_name =
            target.file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default();
        let (file, tmp) = create_temp(dir, &file_name).map_err(|e| Error::io(&name, e))?;
        {
            let mut p = pending();
            if p.closing {
                let _ = std::fs::remove_file(&tmp);
                return Err(Error::io(
                    &name,
                    std::io::Error::new(std::io::ErrorKind::Interrupted, "interrupted"),
                ));
            }
            p.files.push(tmp.clone());
        }
        if let Some(m) = &existing {
            // Keep what the replaced file had: its mode, and its owner where allowed.
            let _ = std::os::unix::fs::fchown(&file, Some(m.uid()), Some(m.gid()));
            if let Err(e) = file.set_permissions(std::fs::Permissions::from_mode(m.mode() & 0o7777))
            {
                let _ = std::fs::remove_file(&tmp);
                pending().retain(|p| p != &tmp);
                return Err(Error::io(&name, e));
            }
        }
        let writer = file.try_clone().map_err(|e| Error::io(&name, e))?;
        Ok(AtomicFile {
            name,
            sink: Sink::Replace { tmp, target, file },
            out: BufWriter::with_capacity(1 << 20, Box::new(writer)),
        })
    }

    /// [`AtomicFile::create`] `path` and write it with `body`, not committed: it appears
    /// when the caller commits it (alone, or with others through [`commit_all`]). A write
    /// error names the file.
    pub fn create_with(
        path: impl AsRef<Path>,
        body: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
    ) -> Result<AtomicFile> {
        let mut out = AtomicFile::create(path)?;
        body(&mut out).map_err(|e| Error::io(out.name(), e))?;
        Ok(out)
    }

    /// Standard output, buffered; its errors name `<stdout>`.
    pub fn stdout() -> AtomicFile {
        AtomicFile {
            name: "<stdout>".to_owned(),
            sink: Sink::Stdout,
            out: BufWriter::with_capacity(1 << 16, Box::new(std::io::stdout())),
        }
    }

    /// The output's display name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// True for a file that appears only at [`AtomicFile::commit`] (not stdout or a device).
    pub fn is_deferred(&self) -> bool {
        matches!(self.sink, Sink::Replace { .. })
    }

    /// Flush and sync: everything but the rename. After it, [`AtomicFile::commit`]
    /// can only fail on the rename itself.
    pub fn prepare(&mut self) -> Result<()> {
        self.out.flush().map_err(|e| Error::io(&self.name, e))?;
        if let Sink::Replace { file, .. } = &self.sink {
            file.sync_all().map_err(|e| Error::io(&self.name, e))?;
        }
        Ok(())
    }

    /// Finish: flush, then move the file into place.
    pub fn commit(mut self) -> Result<()> {
        self.prepare()?;
        self.rename()
    }

    fn rename(&mut self) -> Result<()> {
        if let Sink::Replace { tmp, target, .. } = &self.sink {
            std::fs::rename(tmp, target).map_err(|e| Error::io(&self.name, e))?;
            pending().retain(|p| p != tmp);
            self.sink = Sink::Direct;
        }
        Ok(())
    }
}

/// Commit several outputs together: all are flushed and synced first, and only when
/// every one succeeded are they renamed into place, so a failing output leaves every
/// target as it was.
pub fn commit_all(files: impl IntoIterator<Item = AtomicFile>) -> Result<()> {
    let mut files: Vec<AtomicFile> = files.into_iter().collect();
    for f in &mut files {
        f.prepare()?;
    }
    for f in &mut files {
        f.rename()?;
    }
    Ok(())
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if let Sink::Replace { tmp, .. } = &self.sink {
            let _ = std::fs::remove_file(tmp);
            pending().retain(|p| p != tmp);
        }
    }
}

impl AtomicFile {
    /// The error the [`Write`] impl returns: the kind kept (a closed pipe stays
    /// `BrokenPipe`), the message naming the output.
    fn named(&self, e: std::io::Error) -> std::io::Error {
        std::io::Error::new(e.kind(), Error::io(&self.name, e))
    }
}

impl Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.out.write(buf).map_err(|e| self.named(e))
    }

    fn write_all(&mut self, buf: &[u8]) -> std::io::Result<()> {
        self.out.write_all(buf).map_err(|e| self.named(e))
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush().map_err(|e| self.named(e))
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

    #[test]
    fn commit_all_renames_none_when_one_fails() {
        let dir = tempfile::tempdir().unwrap();
        let a = dir.path().join("a.csv");
        std::fs::write(&a, "old").unwrap();
        let mut fa = AtomicFile::create(&a).unwrap();
        fa.write_all(b"new").unwrap();
        // /dev/full takes the bytes into the buffer and fails at the flush.
        let mut full = AtomicFile::create("/dev/full").unwrap();
        full.write_all(b"x").unwrap();
        let err = commit_all([fa, full]).unwrap_err().to_string();
        assert!(err.contains("/dev/full"), "{err}");
        assert_eq!(std::fs::read_to_string(&a).unwrap(), "old");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1, "temp file left behind");
    }

    #[test]
    fn a_link_is_followed_and_kept() {
        let dir = tempfile::tempdir().unwrap();
        let real = dir.path().join("real.csv");
        std::fs::write(&real, "old").unwrap();
        let link = dir.path().join("link.csv");
        std::os::unix::fs::symlink("real.csv", &link).unwrap();
        assert_eq!(output_key(&link), output_key(&real));
        let mut f = AtomicFile::create(&link).unwrap();
        f.write_all(b"new").unwrap();
        f.commit().unwrap();
        assert!(std::fs::symlink_metadata(&link).unwrap().file_type().is_symlink());
        assert_eq!(std::fs::read_to_string(&real).unwrap(), "new");
    }

    #[test]
    fn stale_temp_files_go_live_ones_stay() {
        let dir = tempfile::tempdir().unwrap();
        // pid_max is at most 2^22 on Linux: this pid cannot be running.
        let dead = dir.path().join(".out.csv.rmap-tmp-4294967-abcdef");
        let live = dir.path().join(format!(".out.csv.rmap-tmp-{}-abcdef", std::process::id()));
        std::fs::write(&dead, "x").unwrap();
        std::fs::write(&live, "x").unwrap();
        AtomicFile::create(dir.path().join("out.csv")).unwrap().commit().unwrap();
        assert!(!dead.exists());
        assert!(live.exists());
    }

    #[test]
    fn a_folder_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let err = AtomicFile::create(dir.path()).err().unwrap().to_string();
        assert!(err.contains("is a folder"), "{err}");
    }
}
