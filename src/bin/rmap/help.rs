//! The examples under each subcommand's `--help`, and the defaults that differ between the
//! subcommands sharing a flag group.

/// The help text of a flag with `[default: <value>]` added, for a flag group that two
/// subcommands share with different defaults (simulate's and compare's city and sensor).
pub fn default_shown(value: &'static str) -> impl FnOnce(clap::Arg) -> clap::Arg {
    move |arg| {
        let help = arg.get_help().map(ToString::to_string).unwrap_or_default();
        arg.help(format!("{help} [default: {value}]"))
    }
}

pub const STATS: &str = "\
Examples:
  rmap stats scan.pcd
  rmap stats ../shared/data/uos_3dtk --scan-range 0..2 --format json
  rmap stats ../shared/data/pcl/ map.bt --format csv > clouds.csv
  rmap stats map.rmap

A map file (`.rmap`) shows its version, structure, cell size, sensor model, scans and points
integrated, blocks, cells (occupied, free), the world boxes of its cells and of its occupied
cells, offset, tile, and its size on disk and in memory once loaded.";

pub const INSERT: &str = "\
Examples:
  rmap insert ../shared/data/uos_3dtk --res 0.1 --out map.rmap
  rmap insert cloud.pcd --origin 0,0,1.5 --structure hash --out map.bt
  rmap insert scans/ --scan-range 2..5 --out map.rmap --append --metrics runs.csv

Without --metrics, the metrics row (CSV header and one row) is printed on stdout, or on
stderr when stdout carries the map or the dump (--out - or --dump -).";

pub const QUERY: &str = "\
Examples:
  rmap query map.rmap --at 1,2,0.5 --at 3,0,1
  rmap query map.rmap --box 0,0,0,5,5,2 --format json
  rmap query map.rmap --ray 0,0,1,1,0,0 --max-range 30 --at 4,0,1
  rmap insert scan.bin --out - | rmap query - --at 10,0,0
  rmap query rects.csv --at 1,2,0.5 --inflate 0.3";

pub const APPROXIMATE3D: &str = "\
Examples:
  rmap approximate3d cloud.pcd --epsilon 0.98 --out rects.csv
  rmap approximate3d ../shared/data/uos_3dtk --out boxes.ply --undefined rest.ply --format json";

pub const APPROXIMATE_POLY: &str = "\
Examples:
  rmap approximate-poly --polygons walls.json --zeta 0.95 --out rects.csv
  rmap approximate-poly room.pcd --mode density --out rects.ply --hulls hulls.csv";

pub const COMPARE: &str = "\
Examples:
  rmap compare --out results
  rmap compare ../shared/data/uos_3dtk --res 0.2 --structures octree,rtree --no-plots
  rmap compare --full --out thesis        (the thesis's whole grid: minutes to hours)";

pub const SIMULATE: &str = "\
Examples:
  rmap simulate --out scans
  rmap simulate --out scans --format ply --max-scans 5 --size block --seed 7";

pub const CONVERT: &str = "\
Examples:
  rmap convert map.rmap map.bt
  rmap convert map.ot map.rmap --structure hash
  rmap convert map.rmap site.ot --crop 0,0,0,20,20,5";

pub const DIFF: &str = "\
Examples:
  rmap diff a.rmap b.bt
  rmap diff a.rmap b.rmap --tolerance 0.01 --format json";
