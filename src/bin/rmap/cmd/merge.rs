//! `rmap merge`: maps of one resolution into one, cell by cell (tiles exactly).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use rmap_io::OctomapFormat;
use rmap_map::{MergePolicy, Merger, OccupancyMap, StreamingMerge, Structure};

use super::convert::read_map_file;
use crate::usage;

/// Arguments of `rmap merge`.
#[derive(Debug, clap::Args)]
#[command(after_help = "Examples:
  rmap merge day1.rmap day2.rmap --out both.rmap
  rmap merge tile-*.rmap --out city.rmap          # the tiles of rmap insert --tile I/N
  rmap merge old.bt new.rmap --policy newer --out map.ot")]
pub struct Args {
    /// The maps: `.rmap`, or OctoMap's `.bt`/`.ot`, all of one resolution.
    #[arg(required = true, num_args = 2.., value_name = "MAP")]
    pub inputs: Vec<PathBuf>,
    /// Write the merged map here, atomically (format by extension: `.rmap`, `.bt`, `.ot`).
    #[arg(long, value_name = "FILE", required = true)]
    pub out: PathBuf,
    /// A cell two maps know: `sum` adds the log-odds, then clamps; `max` keeps the larger;
    /// `newer` takes the later argument's.
    #[arg(long, value_name = "sum|max|newer", default_value = "sum")]
    pub policy: MergePolicy,
    /// Structure of the merged map [default: the first input's; octree for an OctoMap file].
    #[arg(long, value_parser = super::common::structure_parser())]
    pub structure: Option<Structure>,
}

/// Run `rmap merge`.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let out_format = OctomapFormat::from_path(&args.out);
    let is_rmap = args.out.extension().is_some_and(|e| e.eq_ignore_ascii_case("rmap"));
    if out_format.is_none() && !is_rmap {
        usage!("--out {}: the output must end in .rmap, .bt or .ot", args.out.display());
    }
    // Map files of version 3 or 4 into a map file stream block by block: memory is a block per
    // input, not the map. Other inputs (OctoMap files, older map files) are read whole.
    if is_rmap
        && !args.inputs.iter().any(|p| OctomapFormat::is_octomap_file(p))
        && let Some(merge) = StreamingMerge::open(args.policy, &args.inputs)?
    {
        warn_missing_tiles(merge.missing_tiles(), &args.out);
        merge.write(args.structure, &args.out)?;
        return Ok(ExitCode::SUCCESS);
    }
    let mut merger = Merger::new(args.policy);
    for path in &args.inputs {
        // One input at a time: what is held is the merge so far and this map. A `.rmap`'s
        // cells are taken as the file lists them (sorted), without building its structure.
        if OctomapFormat::is_octomap_file(path) {
            let map = read_map_file(path)?.into_map(args.structure.unwrap_or(Structure::Octree))?;
            merger.add(path, map)?;
        } else {
            let bytes = std::fs::read(path).with_context(|| path.display().to_string())?;
            let (map, cells) = OccupancyMap::from_bytes_unstored(&bytes, path)?;
            drop(bytes);
            merger.add_cells(path, map, cells)?;
        }
    }
    warn_missing_tiles(merger.missing_tiles(), &args.out);
    let Some(map) = merger.finish(args.structure)? else {
        usage!("no map to merge");
    };
    match out_format {
        Some(_) => map.save_octomap(&args.out, None)?,
        None => map.save(&args.out)?,
    }
    Ok(ExitCode::SUCCESS)
}

/// Warn when merged tiles (`count` in the split) lack some (`missing`).
fn warn_missing_tiles(tiles: Option<(u64, Vec<u64>)>, out: &Path) {
    let Some((count, missing)) = tiles else { return };
    if missing.is_empty() {
        return;
    }
    let list: Vec<String> = missing.iter().take(8).map(u64::to_string).collect();
    let more = if missing.len() > 8 { ", ..." } else { "" };
    eprintln!(
        "rmap: warning: {}: merged {} of {count} tiles; the map lacks tile {}{more}",
        out.display(),
        count as usize - missing.len(),
        list.join(", ")
    );
}
