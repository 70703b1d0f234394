use std::fmt;
use std::path::Path;
use std::str::FromStr;

use crate::{Error, Result};

/// A point-cloud format rmap reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum Format {
    /// Plain text `x y z` (whitespace or comma separated): `.xyz .csv .txt .dat .pts .asc`.
    Xyz,
    /// Stanford PLY, ascii or binary.
    Ply,
    /// Point Cloud Library PCD, ascii, binary or binary_compressed.
    Pcd,
    /// ASPRS LAS, or LAZ (compressed).
    Las,
    /// KITTI Velodyne `.bin` (float32 x y z reflectance).
    Kitti,
    /// 3DTK / Osnabrück `uos` scans: a folder of `scanNNN.3d` + `.pose`/`.frames`, or one `.3d`.
    Uos,
    /// 3DTK `riegl_txt` scans: a folder of `scanNNN.txt` + `scanNNN.dat` (4×4 pose).
    RieglTxt,
    /// OctoMap binary scan graph `.graph`.
    Graph,
    /// OctoMap plain-text scan graph log (`NODE x y z roll pitch yaw`, then points).
    GraphLog,
}

const KNOWN: &str =
    "xyz, csv, ply, pcd, las, laz, kitti, uos, uosr, uos_rgb, riegl_txt, graph, log";

impl Format {
    /// Every format, in a fixed order.
    pub const ALL: [Format; 9] = [
        Format::Xyz,
        Format::Ply,
        Format::Pcd,
        Format::Las,
        Format::Kitti,
        Format::Uos,
        Format::RieglTxt,
        Format::Graph,
        Format::GraphLog,
    ];

    /// The format's short name, as `stats` prints it and `--input-format` takes it.
    pub fn name(self) -> &'static str {
        match self {
            Format::Xyz => "xyz",
            Format::Ply => "ply",
            Format::Pcd => "pcd",
            Format::Las => "las",
            Format::Kitti => "kitti",
            Format::Uos => "uos",
            Format::RieglTxt => "riegl_txt",
            Format::Graph => "graph",
            Format::GraphLog => "log",
        }
    }

    /// Tell the format from a path: a folder by the scan files in it, a file by its extension.
    pub fn from_path(path: &Path) -> Result<Format> {
        let name = path.display().to_string();
        if path.is_dir() {
            // 3DTK folders first (scanNNN.3d, scanNNN.txt), then folders of .pcd/.ply/.bin.
            return crate::folder::detect(path).or_else(|_| crate::files::detect(path));
        }
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
            .unwrap_or_default();
        Ok(match ext.as_str() {
            "xyz" | "csv" | "txt" | "dat" | "pts" | "asc" => Format::Xyz,
            "ply" => Format::Ply,
            "pcd" => Format::Pcd,
            "las" | "laz" => Format::Las,
            "bin" => Format::Kitti,
            "3d" => Format::Uos,
            "graph" => Format::Graph,
            "log" => Format::GraphLog,
            _ => return Err(Error::UnknownFormat { name, known: KNOWN }),
        })
    }
}

impl fmt::Display for Format {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Format {
    type Err = String;

    fn from_str(s: &str) -> Result<Format, String> {
        Ok(match s.to_ascii_lowercase().as_str() {
            "xyz" | "csv" | "txt" | "dat" => Format::Xyz,
            "ply" => Format::Ply,
            "pcd" => Format::Pcd,
            "las" | "laz" => Format::Las,
            "kitti" | "bin" => Format::Kitti,
            "uos" | "uosr" | "uos_rgb" | "3d" => Format::Uos,
            "riegl_txt" | "riegl" => Format::RieglTxt,
            "graph" => Format::Graph,
            "log" | "graph-log" => Format::GraphLog,
            other => return Err(format!("unknown format {other:?} (one of {KNOWN})")),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip() {
        for f in Format::ALL {
            assert_eq!(f.name().parse::<Format>(), Ok(f));
        }
    }

    #[test]
    fn extensions() {
        assert_eq!(Format::from_path(Path::new("a/b.PLY")).unwrap(), Format::Ply);
        assert_eq!(Format::from_path(Path::new("scan.dat")).unwrap(), Format::Xyz);
        assert_eq!(Format::from_path(Path::new("x.laz")).unwrap(), Format::Las);
        assert!(Format::from_path(Path::new("x.docx")).is_err());
    }
}
