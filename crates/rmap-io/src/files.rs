//! Folders of single-scan files (`.pcd`, `.ply`, raw `.bin`): one scan a file, in natural
//! order of their names (`scan2` before `scan10`), each with its own sensor origin.
//!
//! `--scan-range A..B` keeps the files whose name's last run of digits (`scan007.pcd` → 7,
//! `000123.bin` → 123) lies in the range; a file with no digits counts by its position.

use std::cmp::Ordering;
use std::ops::Range;
use std::path::{Path, PathBuf};

use crate::reader::{Backend, Chunk, Ctx, Details, Input, ScanInfo};
use crate::{Error, Format, Location, ReadOptions, Result};

/// The formats a folder of single-scan files may hold, by extension.
fn file_format(path: &Path) -> Option<Format> {
    let name = path.file_name()?.to_str()?.to_ascii_lowercase();
    let ext = name.rsplit_once('.')?.1;
    match ext {
        "pcd" => Some(Format::Pcd),
        "ply" => Some(Format::Ply),
        "bin" => Some(Format::Kitti),
        "xyz" => Some(Format::Xyz),
        _ => None,
    }
}

/// The format of a folder of `.pcd`, `.ply`, `.bin` or `.xyz` scans; an error when it holds
/// none, or more than one of them (which one was meant is not clear).
pub(crate) fn detect(dir: &Path) -> Result<Format> {
    let name = dir.display().to_string();
    let mut found: Vec<Format> = Vec::new();
    for e in std::fs::read_dir(dir).map_err(|e| Error::io(&name, e))?.flatten() {
        if let Some(f) = file_format(&e.path()).filter(|_| e.path().is_file())
            && !found.contains(&f)
        {
            found.push(f);
        }
    }
    match found[..] {
        [f] => Ok(f),
        [] => Err(Error::invalid(
            &name,
            Location::None,
            "folder holds no scans: no scanNNN.3d (uos), scanNNN.txt (riegl_txt), .pcd, .ply, .bin or .xyz files",
        )),
        _ => Err(Error::invalid(
            &name,
            Location::None,
            format!(
                "folder mixes scan formats ({}): give one kind of file, or name the files",
                found.iter().map(|f| f.name()).collect::<Vec<_>>().join(", ")
            ),
        )),
    }
}

/// Compare file names in natural order: runs of digits by their value.
pub(crate) fn natural_cmp(a: &str, b: &str) -> Ordering {
    let (mut a, mut b) = (a.as_bytes(), b.as_bytes());
    loop {
        match (a.first(), b.first()) {
            (None, None) => return Ordering::Equal,
            (None, Some(_)) => return Ordering::Less,
            (Some(_), None) => return Ordering::Greater,
            (Some(x), Some(y)) if x.is_ascii_digit() && y.is_ascii_digit() => {
                let da = a.iter().take_while(|c| c.is_ascii_digit()).count();
                let db = b.iter().take_while(|c| c.is_ascii_digit()).count();
                let (na, nb) = (strip_zeros(&a[..da]), strip_zeros(&b[..db]));
                let ord = na.len().cmp(&nb.len()).then_with(|| na.cmp(nb));
                if ord != Ordering::Equal {
                    return ord;
                }
                a = &a[da..];
                b = &b[db..];
            }
            (Some(x), Some(y)) => {
                if x != y {
                    return x.cmp(y);
                }
                a = &a[1..];
                b = &b[1..];
            }
        }
    }
}

/// A run of digits without its leading zeros (`007` → `7`), for comparing by value.
fn strip_zeros(d: &[u8]) -> &[u8] {
    &d[d.iter().take_while(|&&c| c == b'0').count()..]
}

/// The number of a scan file: the last run of digits in its stem.
fn file_number(path: &Path) -> Option<usize> {
    let name = path.file_name()?.to_str()?;
    let stem = name.split('.').next()?;
    let end = stem.rfind(|c: char| c.is_ascii_digit())? + 1;
    let start = stem[..end].rfind(|c: char| !c.is_ascii_digit()).map_or(0, |i| i + 1);
    stem[start..end].parse().ok()
}

/// The files of `format` in `dir`, in natural order, within `range`.
fn list(dir: &Path, format: Format, range: Option<&Range<usize>>) -> Result<Vec<PathBuf>> {
    let name = dir.display().to_string();
    let mut files: Vec<PathBuf> = Vec::new();
    for e in std::fs::read_dir(dir).map_err(|e| Error::io(&name, e))? {
        let p = e.map_err(|e| Error::io(&name, e))?.path();
        if p.is_file() && file_format(&p) == Some(format) {
            files.push(p);
        }
    }
    let key = |p: &PathBuf| p.file_name().map(|n| n.to_string_lossy().into_owned());
    files.sort_by(|a, b| natural_cmp(&key(a).unwrap_or_default(), &key(b).unwrap_or_default()));
    if let Some(r) = range {
        let numbered: Vec<(usize, PathBuf)> =
            files.into_iter().enumerate().map(|(i, p)| (file_number(&p).unwrap_or(i), p)).collect();
        files = numbered.into_iter().filter(|(n, _)| r.contains(n)).map(|(_, p)| p).collect();
    }
    if files.is_empty() {
        return Err(crate::folder::no_scan_files(
            &name,
            &format!(".{}", format_ext(format)),
            range,
        ));
    }
    Ok(files)
}

fn format_ext(format: Format) -> &'static str {
    match format {
        Format::Kitti => "bin",
        f => f.name(),
    }
}

/// A folder of single-scan files, read one after the other.
pub(crate) struct FilesBackend {
    ctx: Ctx,
    format: Format,
    opts: ReadOptions,
    files: Vec<PathBuf>,
    next: usize,
    current: Option<Box<dyn Backend>>,
    scans: Vec<ScanInfo>,
}

impl FilesBackend {
    pub(crate) fn open(
        dir: &Path,
        format: Format,
        ctx: Ctx,
        opts: &ReadOptions,
    ) -> Result<FilesBackend> {
        let files = list(dir, format, opts.scans.as_ref())?;
        Ok(FilesBackend {
            ctx,
            format,
            opts: opts.clone(),
            files,
            next: 0,
            current: None,
            scans: Vec::new(),
        })
    }

    fn open_next(&mut self) -> Result<bool> {
        let Some(path) = self.files.get(self.next).cloned() else { return Ok(false) };
        self.next += 1;
        let name = path.display().to_string();
        let ctx = Ctx {
            name: name.clone(),
            strict: self.ctx.strict,
            warnings: self.ctx.warnings.clone(),
        };
        let backend =
            crate::backends::open(self.format, Input::Path(path.clone()), ctx, &self.opts)?;
        let mut info =
            backend.scans().first().cloned().unwrap_or_else(|| ScanInfo::unknown_origin(&name));
        info.index = self.scans.len();
        info.name = path.file_name().map_or(name, |n| n.to_string_lossy().into_owned());
        self.scans.push(info);
        self.current = Some(backend);
        Ok(true)
    }
}

impl Backend for FilesBackend {
    fn read_chunk(&mut self, chunk: &mut Chunk, max: usize) -> Result<bool> {
        loop {
            if self.current.is_none() && !self.open_next()? {
                return Ok(false);
            }
            let Some(cur) = self.current.as_mut() else { return Ok(false) };
            let more = cur.read_chunk(chunk, max)?;
            let index = self.scans.len() - 1;
            chunk.scan = index;
            if more {
                // This backend says its points are in the world frame: pose them here
                // (unless `--poses` places them: the reader does, from the file's frame).
                let own = self.scans[index].pose.filter(|_| self.opts.poses.is_none());
                if let Some(pose) = own.filter(|_| !cur.points_in_world_frame()) {
                    for p in &mut chunk.points {
                        *p = pose * *p;
                    }
                }
                return Ok(true);
            }
            self.current = None;
            // Points this file dropped at its very end are counted against it, not the next.
            if chunk.skipped > 0 {
                return Ok(true);
            }
        }
    }

    fn scans(&self) -> &[ScanInfo] {
        &self.scans
    }

    fn details(&self) -> Details {
        vec![
            ("files".to_owned(), self.files.len().to_string()),
            ("file_format".to_owned(), self.format.name().to_owned()),
        ]
    }

    fn points_in_world_frame(&self) -> bool {
        true
    }

    // `--scan-range` picks files by the numbers in their names, when listing them.
    fn applies_scan_range(&self) -> bool {
        true
    }

    fn scans_known(&self) -> Option<usize> {
        Some(self.files.len())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn natural_order_and_numbers() {
        let mut v = vec!["scan10.pcd", "scan2.pcd", "scan001.pcd", "a.pcd", "scan2b.pcd"];
        v.sort_by(|a, b| natural_cmp(a, b));
        assert_eq!(v, ["a.pcd", "scan001.pcd", "scan2.pcd", "scan2b.pcd", "scan10.pcd"]);
        assert_eq!(file_number(Path::new("d/scan007.pcd")), Some(7));
        assert_eq!(file_number(Path::new("000123.bin")), Some(123));
        assert_eq!(file_number(Path::new("n008-2018_12.pcd.bin")), Some(12));
        assert_eq!(file_number(Path::new("cloud.ply")), None);
    }
}
