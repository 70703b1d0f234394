//! Scan folders: telling their layout apart, and listing their numbered scans.

use std::ops::Range;
use std::path::{Path, PathBuf};

use crate::{Error, Format, Location, Result};

/// The format of a scan folder, from the scan files in it.
pub(crate) fn detect(dir: &Path) -> Result<Format> {
    let name = dir.display().to_string();
    let entries = std::fs::read_dir(dir).map_err(|e| Error::io(&name, e))?;
    let (mut uos, mut riegl) = (false, false);
    for e in entries.flatten() {
        let f = e.file_name();
        let f = f.to_string_lossy();
        if scan_number(&f, "3d").is_some() {
            uos = true;
        } else if scan_number(&f, "txt").is_some() {
            riegl = true;
        }
    }
    match (uos, riegl) {
        (true, _) => Ok(Format::Uos),
        (false, true) => Ok(Format::RieglTxt),
        _ => Err(Error::invalid(
            &name,
            Location::None,
            "folder holds no scanNNN.3d (uos) or scanNNN.txt (riegl_txt) files",
        )),
    }
}

/// The number of a 3DTK scan file name `scanNNN.<ext>` (any count of digits).
pub(crate) fn scan_number(file_name: &str, ext: &str) -> Option<usize> {
    let digits = file_name.strip_prefix("scan")?.strip_suffix(ext)?.strip_suffix('.')?;
    if digits.is_empty() || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    digits.parse().ok()
}

/// One numbered scan file of a folder.
#[derive(Debug, Clone)]
pub(crate) struct ScanFile {
    /// The scan number (`NNN` of `scanNNN.<ext>`).
    pub number: usize,
    /// The data file.
    pub path: PathBuf,
}

impl ScanFile {
    /// A sibling file of the same scan with another extension (`scan000.pose`).
    pub(crate) fn sibling(&self, ext: &str) -> PathBuf {
        self.path.with_extension(ext)
    }

    /// The file stem, `scanNNN`, used as the scan's name.
    pub(crate) fn stem(&self) -> String {
        self.path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default()
    }
}

/// The `scanNNN.<ext>` files of `dir`, in numeric order, keeping only numbers in `range`.
///
/// Numeric (not lexical) order, so `scan1000` follows `scan999`. Two names with the same
/// number (`scan1.3d`, `scan001.3d`) are ambiguous and rejected.
pub(crate) fn list_scans(
    dir: &Path,
    ext: &str,
    range: Option<&Range<usize>>,
) -> Result<Vec<ScanFile>> {
    let name = dir.display().to_string();
    let entries = std::fs::read_dir(dir).map_err(|e| Error::io(&name, e))?;
    let mut files = Vec::new();
    for e in entries {
        let e = e.map_err(|e| Error::io(&name, e))?;
        let file_name = e.file_name();
        let Some(number) = scan_number(&file_name.to_string_lossy(), ext) else { continue };
        if range.is_none_or(|r| r.contains(&number)) {
            files.push(ScanFile { number, path: e.path() });
        }
    }
    files.sort_by(|a, b| a.number.cmp(&b.number).then_with(|| a.path.cmp(&b.path)));
    if let Some(w) = files.windows(2).find(|w| w[0].number == w[1].number) {
        return Err(Error::invalid(
            &name,
            Location::None,
            format!(
                "two files for scan {}: {} and {}",
                w[0].number,
                w[0].path.display(),
                w[1].path.display()
            ),
        ));
    }
    if files.is_empty() {
        return Err(no_scan_files(&name, &format!("scanNNN.{ext}"), range));
    }
    Ok(files)
}

/// The error for a folder with no scan file of the kind asked for (`what`: `scanNNN.3d`,
/// `.pcd`, ...), within `--scan-range` when one is given.
pub(crate) fn no_scan_files(name: &str, what: &str, range: Option<&Range<usize>>) -> Error {
    let which = match range {
        Some(r) => format!(" with a number in {}..{}", r.start, r.end),
        None => String::new(),
    };
    Error::invalid(name, Location::None, format!("no {what} files{which}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scan_numbers() {
        assert_eq!(scan_number("scan000.3d", "3d"), Some(0));
        assert_eq!(scan_number("scan1234.3d", "3d"), Some(1234));
        assert_eq!(scan_number("scan012.txt", "txt"), Some(12));
        assert_eq!(scan_number("scan.3d", "3d"), None);
        assert_eq!(scan_number("scan00a.3d", "3d"), None);
        assert_eq!(scan_number("scan000.pose", "3d"), None);
        assert_eq!(scan_number("xscan000.3d", "3d"), None);
        assert_eq!(scan_number("scan0003d", "3d"), None);
    }

    #[test]
    fn lists_in_numeric_order_within_range() {
        let dir = tempfile::tempdir().unwrap();
        for n in ["scan10.3d", "scan2.3d", "scan001.3d", "scan003.pose", "notes.txt"] {
            std::fs::write(dir.path().join(n), "").unwrap();
        }
        let all = list_scans(dir.path(), "3d", None).unwrap();
        assert_eq!(all.iter().map(|f| f.number).collect::<Vec<_>>(), [1, 2, 10]);
        let some = list_scans(dir.path(), "3d", Some(&(2..11))).unwrap();
        assert_eq!(some.iter().map(|f| f.number).collect::<Vec<_>>(), [2, 10]);
        assert!(list_scans(dir.path(), "3d", Some(&(20..30))).is_err());
        std::fs::write(dir.path().join("scan0002.3d"), "").unwrap();
        let err = list_scans(dir.path(), "3d", None).unwrap_err().to_string();
        assert!(err.contains("two files for scan 2"), "{err}");
    }
}
