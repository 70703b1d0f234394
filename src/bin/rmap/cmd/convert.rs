//! `rmap convert`: a map from one file format to another (`.rmap`, OctoMap's `.bt`, `.ot`).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use rmap_io::{AtomicFile, OctomapFormat, OctomapTree};
use rmap_map::{OccupancyMap, SensorModel, Structure};

use crate::usage;

/// Arguments of `rmap convert`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The map to read: `.rmap`, `.bt` or `.ot`.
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

/// Read a map file of any kind rmap knows (OctoMap's told by name or first line).
pub fn read_map_file(path: &Path) -> anyhow::Result<MapFile> {
    let octomap = OctomapFormat::is_octomap_file(path);
    let bytes = std::fs::read(path).with_context(|| path.display().to_string())?;
    if octomap {
        let (tree, _) = rmap_io::read_octomap(&bytes, &path.display().to_string())?;
        return Ok(MapFile::Octomap(tree));
    }
    Ok(MapFile::Rmap(OccupancyMap::from_bytes(&bytes, path)?))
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
