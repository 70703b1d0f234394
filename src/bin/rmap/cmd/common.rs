//! Flags and helpers shared by the subcommands that read point clouds.

use std::ops::Range;
use std::path::{Path, PathBuf};

use clap::builder::{PossibleValuesParser, TypedValueParser};
use rmap_io::{AtomicFile, BinLayout, Format, PosesFormat, ReadOptions, Reader, Trajectory};
use rmap_map::{SensorModel, Structure};

pub use super::flag_values::{Clamp, parse_clamp, parse_floats, parse_range, parse_vec3};
use super::printer;
use crate::usage;

/// `--format` of a result the printer writes (stats, diff, the approximations' summaries).
#[derive(Debug, Clone, Copy, clap::Args)]
pub struct FormatArg {
    /// How the result is printed: aligned `key value` lines for people (`table`, also
    /// spelled `text`), one JSON object a line, or CSV (a header, then a row).
    #[arg(long, value_enum, default_value_t = printer::Format::Table)]
    pub format: printer::Format,
}

/// `--out` of a printed result (stats, diff, query).
#[derive(Debug, Clone, Default, clap::Args)]
pub struct OutArg {
    /// Write the result here instead of stdout, atomically (`-` = stdout).
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
}

impl OutArg {
    /// The output of a run reading `inputs`, opened (so checked) before the work: the file
    /// (refused when it names one of the inputs), or stdout.
    pub fn open<'a>(
        &self,
        inputs: impl IntoIterator<Item = &'a Path>,
    ) -> anyhow::Result<AtomicFile> {
        match &self.out {
            Some(p) => super::outputs::Outputs::reading(inputs).open("--out", p),
            None => Ok(AtomicFile::stdout()),
        }
    }
}

/// How inputs are read (shared by every subcommand that takes point clouds).
#[derive(Debug, Clone, Default, clap::Args)]
pub struct InputArgs {
    /// Input format, overriding the file extension (xyz, ply, pcd, las, kitti, uos,
    /// riegl_txt, graph, log). Needed for `-` (stdin) unless it is plain XYZ text.
    #[arg(long, value_name = "FORMAT")]
    pub input_format: Option<Format>,
    /// Make a non-finite point (NaN/Inf) an error instead of dropping and counting it;
    /// also make a header that declares fewer records than the file holds (PLY, PCD,
    /// .graph) or a PCD whose POINTS differs from WIDTH x HEIGHT an error, not a warning.
    #[arg(long)]
    pub strict: bool,
    /// For scan folders and graphs: the scan numbers to read, `A..B` (B excluded), `A..=B`
    /// or `A` (once spelled `--scans`, still accepted for this release).
    #[arg(long, alias = "scans", value_name = "A..B", value_parser = parse_range)]
    pub scan_range: Option<Range<usize>>,
    /// Raw `.bin` files: float32 values a record, x y z first: f32x4 (KITTI: x y z
    /// reflectance), f32x5 (nuScenes: x y z intensity ring), f32x6 (x y z r g b).
    /// Default: f32x5 for `*.pcd.bin`, else f32x4 checked against the file.
    #[arg(long, value_name = "f32xN", value_parser = BinLayout::parse_layout, conflicts_with = "bin_fields")]
    pub bin_layout: Option<BinLayout>,
    /// Raw `.bin` files: one name per float32 of a record, e.g. `x,y,z,_,_` or
    /// `intensity,x,y,z` (x, y, z once each; other names are skipped).
    #[arg(long, value_name = "x,y,z,...", value_parser = BinLayout::parse_fields)]
    pub bin_fields: Option<BinLayout>,
    /// LAS: keep the file's unit (feet) instead of converting to metres.
    #[arg(long)]
    pub keep_units: bool,
}

impl InputArgs {
    /// The reader options these flags ask for.
    pub fn read_options(&self) -> ReadOptions {
        ReadOptions {
            format: self.input_format,
            strict: self.strict,
            scans: self.scan_range.clone(),
            bin_layout: self.bin_layout.or(self.bin_fields),
            keep_units: self.keep_units,
            ..ReadOptions::default()
        }
    }
}

/// The point clouds a command reads, how, and where their scans stood (stats, insert,
/// approximate3d; compare's real inputs could take it too).
#[derive(Debug, Clone, clap::Args)]
pub struct CloudInputs {
    /// Point-cloud files, scan folders or `.graph` files (`-` reads stdin), read in this order.
    #[arg(required = true, value_name = "INPUT")]
    pub paths: Vec<PathBuf>,
    #[command(flatten)]
    pub read: InputArgs,
    #[command(flatten)]
    pub poses: PoseArgs,
}

impl CloudInputs {
    /// One set of reader options per input, `--poses` paired with the point clouds' scans
    /// (an OctoMap map file, which stats also takes, gets the plain options and no poses).
    /// Stdin named twice is a usage error: the second would read an exhausted stream.
    pub fn read_options(&self) -> anyhow::Result<Vec<ReadOptions>> {
        if self.paths.iter().filter(|p| p.as_path() == Path::new("-")).count() > 1 {
            usage!("`-` (stdin) is named more than once: stdin can be read only once");
        }
        let base = self.read.read_options();
        // Asked once a path: a file's head is read to tell.
        let is_map: Vec<bool> =
            self.paths.iter().map(|p| rmap_io::OctomapFormat::is_octomap_file(p)).collect();
        let clouds: Vec<&PathBuf> =
            self.paths.iter().zip(&is_map).filter(|(_, m)| !**m).map(|(p, _)| p).collect();
        let mut paired = self.poses.read_options(&clouds, base.clone())?.into_iter();
        Ok(is_map
            .iter()
            .map(|&m| if m { base.clone() } else { paired.next().unwrap_or(base.clone()) })
            .collect())
    }
}

/// A trajectory that places the scans (`--poses`; insert, stats, approximate3d, compare).
#[derive(Debug, Clone, Default, clap::Args)]
pub struct PoseArgs {
    /// Place the scans by this poses file instead of their own poses: TUM
    /// (`timestamp tx ty tz qx qy qz qw`), KITTI odometry (12 numbers a line) or Stanford
    /// `.conf` (`bmesh FILE tx ty tz qx qy qz qw`). TUM and KITTI poses pair with the scans
    /// in input order (a folder's in numeric order), a .conf by file name; each scan's
    /// points are read in its sensor frame and its origin is its pose's translation.
    #[arg(long, value_name = "FILE")]
    pub poses: Option<PathBuf>,
    /// The poses file's format (tum, kitti, conf), overriding detection by its content.
    #[arg(long, value_name = "FORMAT", requires = "poses")]
    pub poses_format: Option<PosesFormat>,
    /// KITTI poses: the calibration file (calib.txt) whose `Tr` (velodyne to camera)
    /// turns each camera pose P into the velodyne's, Tr⁻¹·P·Tr. Without it KITTI poses are
    /// taken as they are.
    #[arg(long, value_name = "FILE", requires = "poses")]
    pub calib: Option<PathBuf>,
}

impl PoseArgs {
    /// One set of reader options per input: `base`, with `--poses` paired with the
    /// inputs' scans (their counts are checked against the poses before any work).
    pub fn read_options(
        &self,
        inputs: &[impl AsRef<Path>],
        base: ReadOptions,
    ) -> anyhow::Result<Vec<ReadOptions>> {
        let Some(path) = &self.poses else { return Ok(vec![base; inputs.len()]) };
        if base.scans.is_some() {
            usage!(
                "--poses pairs its poses with all the scans of the inputs: --scans cannot pick some of them (cut the poses file instead)"
            );
        }
        let trajectory = Trajectory::read(path, self.poses_format, self.calib.as_deref())?;
        Ok(rmap_io::pair_inputs(trajectory, inputs, &base)?)
    }
}

/// The value parser of `--structure`: one of [`Structure::ALL`]'s names, listed in `--help`.
pub fn structure_parser() -> impl TypedValueParser<Value = Structure> {
    PossibleValuesParser::new(Structure::ALL.map(Structure::name))
        .map(|s| Structure::from_name(&s).expect("clap let through only a listed name"))
}

/// The sensor model's flags (insert; compare can take the same group): each one given
/// replaces the base model's value, and the result is checked in one place.
#[derive(Debug, Clone, Copy, Default, clap::Args)]
pub struct SensorModelArgs {
    /// Probability of a hit [default: 0.7].
    #[arg(long, value_name = "P")]
    pub p_hit: Option<f64>,
    /// Probability of a miss [default: 0.4].
    #[arg(long, value_name = "P")]
    pub p_miss: Option<f64>,
    /// Clamping probabilities `min,max` [default: 0.1192,0.971]; `0.05,0.95` is the thesis's.
    #[arg(long, value_name = "MIN,MAX", value_parser = parse_clamp)]
    pub clamp: Option<Clamp>,
    /// Occupied at a probability of at least this [default: 0.5].
    #[arg(long, value_name = "P")]
    pub occupied_threshold: Option<f64>,
}

impl SensorModelArgs {
    /// `base` with the flags given applied, validated (a bad value is a usage error).
    pub fn apply(&self, base: SensorModel) -> anyhow::Result<SensorModel> {
        let mut model = base;
        if let Some(p) = self.p_hit {
            model.p_hit = p;
        }
        if let Some(p) = self.p_miss {
            model.p_miss = p;
        }
        if let Some(c) = self.clamp {
            (model.clamp_min, model.clamp_max) = (c.min, c.max);
        }
        if let Some(p) = self.occupied_threshold {
            model.occupied_threshold = p;
        }
        if let Err(e) = model.validate() {
            usage!("{e}");
        }
        Ok(model)
    }
}

/// Print the one warning line for dropped non-finite points. An input of several scans
/// (a folder's files) names the scans they came from, the first few with their counts.
pub fn warn_skipped(reader: &Reader) {
    if let Some(line) = skipped_warning(
        reader.name(),
        reader.skipped(),
        &reader.skipped_by_scan(),
        reader.scans().len(),
    ) {
        eprintln!("rmap: warning: {line}");
    }
}

/// The text of [`warn_skipped`]'s line, `None` when nothing was dropped.
fn skipped_warning(
    name: &str,
    skipped: u64,
    by_scan: &[(&str, u64)],
    scans: usize,
) -> Option<String> {
    const NAMED: usize = 3;
    if skipped == 0 {
        return None;
    }
    let points = if skipped == 1 { "point" } else { "points" };
    let mut line = format!("{name}: dropped {skipped} non-finite {points} (NaN/Inf)");
    if scans > 1 && !by_scan.is_empty() {
        let named: Vec<String> =
            by_scan.iter().take(NAMED).map(|(scan, k)| format!("{scan} {k}")).collect();
        line += &format!(" in {} of {scans} scans: {}", by_scan.len(), named.join(", "));
        if by_scan.len() > NAMED {
            line += &format!(" and {} more", by_scan.len() - NAMED);
        }
    }
    line += "; --strict rejects them";
    Some(line)
}

/// After an input is read to its end, for commands that build something from its points:
/// its warnings, then an error when it gave no finite point (an empty map or cloud would
/// look like a result), else the count of dropped points.
pub fn end_of_input(reader: &Reader, warnings: Vec<String>) -> anyhow::Result<()> {
    print_warnings(warnings);
    if let Some(reason) = reader.no_points_reason() {
        anyhow::bail!("{reason}");
    }
    warn_skipped(reader);
    Ok(())
}

/// Print what a reader noticed (one `rmap: warning:` line each; the messages name the input).
pub fn print_warnings(warnings: Vec<String>) {
    for w in warnings {
        eprintln!("rmap: warning: {w}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn skipped_warnings_name_the_first_scans() {
        assert_eq!(skipped_warning("a.xyz", 0, &[], 1), None);
        let two = "a.xyz: dropped 2 non-finite points (NaN/Inf); --strict rejects them";
        assert_eq!(skipped_warning("a.xyz", 2, &[("a.xyz", 2)], 1).as_deref(), Some(two));
        let one = "a.xyz: dropped 1 non-finite point (NaN/Inf); --strict rejects them";
        assert_eq!(skipped_warning("a.xyz", 1, &[("a.xyz", 1)], 1).as_deref(), Some(one));
        let by = [("0.pcd", 1), ("2.pcd", 2), ("5.pcd", 3), ("7.pcd", 4), ("9.pcd", 5)];
        let many = "d/: dropped 15 non-finite points (NaN/Inf) in 5 of 10 scans: 0.pcd 1, \
                    2.pcd 2, 5.pcd 3 and 2 more; --strict rejects them";
        assert_eq!(skipped_warning("d/", 15, &by, 10).as_deref(), Some(many));
    }

    #[test]
    fn ranges() {
        assert_eq!(parse_range("0..2"), Ok(0..2));
        assert_eq!(parse_range("1..=3"), Ok(1..4));
        assert_eq!(parse_range("5"), Ok(5..6));
        assert!(parse_range("3..1").is_err());
        assert!(parse_range("a..b").is_err());
        // Found writing the cli_values fuzz target: `A + 1` overflowed (a panic in debug builds).
        let max = usize::MAX.to_string();
        assert!(parse_range(&max).is_err());
        assert!(parse_range(&format!("0..={max}")).is_err());
        assert_eq!(parse_range(&format!("0..{max}")), Ok(0..usize::MAX));
    }

    #[test]
    fn clamps() {
        assert_eq!(parse_clamp("0.05, 0.95"), Ok(Clamp { min: 0.05, max: 0.95 }));
        assert!(parse_clamp("0.05").is_err());
        assert!(parse_clamp("0.05,x").is_err());
        assert!(parse_clamp("0.05,0.9,1").is_err());
    }

    #[test]
    fn sensor_flags_replace_the_base_and_are_checked_once() {
        let thesis = SensorModel::thesis();
        assert_eq!(SensorModelArgs::default().apply(thesis).unwrap(), thesis);
        let flags = SensorModelArgs {
            p_hit: Some(0.8),
            clamp: Some(Clamp { min: 0.05, max: 0.95 }),
            ..SensorModelArgs::default()
        };
        let m = flags.apply(SensorModel::octomap()).unwrap();
        assert_eq!((m.p_hit, m.p_miss, m.clamp_min, m.clamp_max), (0.8, 0.4, 0.05, 0.95));
        // Reversed clamping parses (two numbers) and is refused as a usage error (exit 2).
        let reversed = SensorModelArgs { clamp: parse_clamp("0.9,0.1").ok(), ..flags };
        let e = reversed.apply(SensorModel::octomap()).unwrap_err();
        assert!(e.downcast_ref::<super::super::UsageError>().is_some(), "{e}");
    }

    #[test]
    fn vectors() {
        assert_eq!(parse_vec3("1, 2,3.5"), Ok([1.0, 2.0, 3.5]));
        assert!(parse_vec3("1,2").is_err());
        assert!(parse_vec3("1,2,nan").is_err());
    }
}
