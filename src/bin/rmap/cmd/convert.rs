//! `rmap convert`: a map from one file format to another (`.rmap`, OctoMap's `.bt`, `.ot`).

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use rmap_io::{AtomicFile, OctomapFormat, OctomapTree};
use rmap_map::{OccupancyMap, SensorModel, Structure};

use crate::usage;

/// Arguments of `rmap convert`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The map to read: `.rmap`, `.bt` or `.ot` (`-` reads stdin, told by its first bytes).
    #[arg(value_name = "IN")]
    pub input: PathBuf,
    /// The map to write (format by extension: `.rmap`, `.bt`, `.ot`), atomically.
    #[arg(value_name = "OUT")]
    pub output: PathBuf,
    /// Structure of a `.rmap` written from an OctoMap file [default: octree].
    #[arg(long, value_parser = super::common::structure_parser())]
    pub structure: Option<Structure>,
    /// With a `.bt`/`.ot` output: keep only the cells inside this box (metres).
    #[arg(long, value_name = "X0,Y0,Z0,X1,Y1,Z1", allow_hyphen_values = true)]
    pub crop: Option<String>,
}

/// A map file as read: rmap's own, or an OctoMap tree.
pub enum MapFile {
    /// A `.rmap` map.
    Rmap(OccupancyMap),
    /// A `.bt` or `.ot` tree (its layout does not matter once read).
    Octomap(OctomapTree),
}

/// Read a map file of any kind rmap knows (OctoMap's told by name or first line); `-` reads
/// one from standard input (`rmap insert ... --out - | rmap query - ...`).
pub fn read_map_file(path: &Path) -> anyhow::Result<MapFile> {
    let (bytes, name) = read_map_bytes(path)?;
    if OctomapFormat::from_path(path).is_some() || OctomapFormat::is_octomap_header(&bytes) {
        let (tree, _) = rmap_io::read_octomap(&bytes, &name.display().to_string())?;
        return Ok(MapFile::Octomap(tree));
    }
    Ok(MapFile::Rmap(OccupancyMap::from_bytes(&bytes, &name)?))
}

/// The name messages give a map read from standard input.
pub const STDIN_NAME: &str = "<stdin>";

/// A map file's bytes, and the name messages give it: `-` is standard input, read to its
/// end and named [`STDIN_NAME`]. Maps are parsed from memory, so a stream costs nothing more
/// than a file.
pub fn read_map_bytes(path: &Path) -> anyhow::Result<(Vec<u8>, PathBuf)> {
    let (bytes, name) = if path == Path::new("-") {
        let mut bytes = Vec::new();
        std::io::stdin().lock().read_to_end(&mut bytes).context(STDIN_NAME)?;
        (bytes, PathBuf::from(STDIN_NAME))
    } else {
        let bytes = std::fs::read(path).with_context(|| path.display().to_string())?;
        (bytes, path.to_path_buf())
    };
    // Said apart from a bad header: an empty pipe is most often a command before it that
    // failed (its error is on the line above).
    if bytes.is_empty() {
        anyhow::bail!("{}: empty, not a map", name.display());
    }
    Ok((bytes, name))
}

/// The kinds of map file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MapKind {
    /// rmap's own (`RMAPOCC\0`, any version).
    Rmap,
    /// OctoMap's `.bt` or `.ot`.
    Octomap,
}

impl MapKind {
    /// The kind of map the first bytes `head` of a file start, if any.
    pub fn of_header(head: &[u8]) -> Option<MapKind> {
        if rmap_map::map_header_version(head).is_some() {
            Some(MapKind::Rmap)
        } else if OctomapFormat::is_octomap_header(head) {
            Some(MapKind::Octomap)
        } else {
            None
        }
    }

    /// The kind of map `path` holds, if any: by name (`.rmap`, `.bt`, `.ot`), else by the
    /// first bytes of a regular file ([`rmap_io::file_head`]: a pipe's are not taken from its
    /// reader); `-` by standard input's ([`MapKind::of_stdin`]). A file that cannot be read
    /// is none (its reader then names the error).
    pub fn of_path(path: &Path) -> Option<MapKind> {
        if path == Path::new("-") {
            return MapKind::of_stdin();
        }
        if OctomapFormat::from_path(path).is_some() {
            return Some(MapKind::Octomap);
        }
        if path.extension().is_some_and(|e| e.eq_ignore_ascii_case("rmap")) {
            return Some(MapKind::Rmap);
        }
        MapKind::of_header(&rmap_io::file_head(path, 16)?)
    }

    /// The kind of map standard input starts with, looked at without taking it: a point
    /// cloud on stdin is then read whole by its reader. Only what the first read brought
    /// is looked at (a pipe's first write; the map writer's first is a whole buffer).
    pub fn of_stdin() -> Option<MapKind> {
        use std::io::BufRead;
        MapKind::of_header(std::io::stdin().lock().fill_buf().ok()?)
    }
}

impl MapFile {
    /// As an rmap map of `structure` (an OctoMap tree's leaves become cells).
    pub fn into_map(self, structure: Structure) -> anyhow::Result<OccupancyMap> {
        Ok(match self {
            MapFile::Rmap(m) => m,
            MapFile::Octomap(t) => OccupancyMap::from_octomap_tree(&t, structure)?,
        })
    }
}

/// Run `rmap convert`.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let out_format = OctomapFormat::from_path(&args.output);
    let is_rmap = args.output.extension().is_some_and(|e| e.eq_ignore_ascii_case("rmap"));
    if out_format.is_none() && !is_rmap {
        usage!("{}: the output must end in .rmap, .bt or .ot", args.output.display());
    }
    let crop = match &args.crop {
        Some(_) if out_format.is_none() => {
            usage!("--crop: only an OctoMap output (.bt, .ot) is cropped")
        }
        Some(c) => Some(super::insert::parse_crop(c)?),
        None => None,
    };
    let input = read_map_file(&args.input)?;
    match (input, out_format) {
        // OctoMap to OctoMap: the tree as read, as convert_octree writes it.
        (MapFile::Octomap(tree), Some(f)) if crop.is_none() => {
            let bytes = rmap_map::octomap_bytes(tree, f, &SensorModel::default());
            let mut file = AtomicFile::create(&args.output)?;
            std::io::Write::write_all(&mut file, &bytes)
                .with_context(|| args.output.display().to_string())?;
            file.commit()?;
        }
        (input, Some(_)) => {
            let map = input.into_map(args.structure.unwrap_or(Structure::Octree))?;
            map.save_octomap(&args.output, crop.as_ref())?;
        }
        (input, None) => {
            let map = input.into_map(args.structure.unwrap_or(Structure::Octree))?;
            map.save(&args.output)?;
        }
    }
    Ok(ExitCode::SUCCESS)
}
