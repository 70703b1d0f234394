/*!
Point-cloud input and output for rmap.

# Brief overview
* [`Reader`] reads every format rmap knows — XYZ/CSV text, PLY, PCD, LAS/LAZ, KITTI
  `.bin`, 3DTK/Osnabrück scan folders, OctoMap scan graphs — in [`Chunk`]s, so a huge file
  never sits in memory whole. Points come out in metres, right-handed, z up, in the world
  frame (each scan's pose applied), and each scan keeps its sensor origin ([`ScanInfo`]).
* [`Trajectory`] reads TUM, KITTI and Stanford `.conf` poses files; [`pair_inputs`] gives
  each input the [`ReadOptions::poses`] that place its scans by them (`--poses`).
* [`read_all`] collects an input into whole [`Scan`]s.
* [`read_octomap`] and [`OctomapTree`] read and write OctoMap's own `.bt` and `.ot` map
  files byte for byte.
* [`AtomicFile`] is an output that appears whole or not at all; [`commit_all`] commits
  several together. Every file rmap writes goes through it.
* Writers: [`TableWriter`] (CSV, PLY tables), [`write_scans`] (scan folders: PLY, PCD,
  3DTK), [`write_voxel_ply`], the rectangle files ([`write_cuboids`]).
* [`Error`] names the input and the line or byte offset of every problem.

# Example
```
use std::io::Cursor;
use rmap_io::{Format, ReadOptions, Reader};
let text = "# x y z\n1 2 3\n4,5,6\nnan 0 0\n";
let reader = Reader::new(Cursor::new(text), "inline", Format::Xyz, &ReadOptions::default())?;
let scans: Vec<_> = reader.scans_iter().collect::<Result<_, _>>()?;
assert_eq!(scans[0].points.len(), 2);
assert_eq!(scans[0].skipped, 1); // the NaN point is dropped and counted
# Ok::<(), rmap_io::Error>(())
```
*/
// A dependency no target uses is a warning (CI: an error); dev-dependencies that only the
// integration tests or benches use are named in `#[cfg(test)] use x as _;` below.
#![warn(unused_crate_dependencies)]
#![deny(missing_docs)]

// Used by the integration tests and benches only (see unused_crate_dependencies above).
#[cfg(test)]
use criterion as _;

mod atomic;
mod backends;
mod binio;
mod error;
mod files;
mod folder;
mod format;
mod graph;
mod kitti;
mod las;
mod number;
mod octomap_file;
mod pcd;
mod ply;
mod poses;
mod reader;
mod rect_files;
mod riegl;
mod scan_files;
mod text;
mod uos;
mod voxels;
mod write;

pub use atomic::{AtomicFile, commit_all, output_key, remove_temp_files, resolve_output};
pub use error::{Error, Location, Result};
pub use format::Format;
pub use octomap_file::{
    BT_HEADER, OCTOMAP_DEPTH, OCTOMAP_KEY_OFFSET, OT_HEADER, OctomapCounts, OctomapFormat,
    OctomapLeaf, OctomapNode, OctomapTree, OctomapTreeId, cpp_double, default_clamping,
    read_octomap,
};
pub use poses::{
    MIN_QUATERNION_NORM, ORTHONORMAL_TOLERANCE, PoseProblem, PoseRecord, PosesFormat, RawPose,
    RawRecord, ScanPoses, Trajectory, count_scans, pair_inputs, parse_poses, read_kitti_calib,
    write_kitti, write_tum,
};
pub use reader::{
    BinLayout, Chunk, Details, ReadOptions, Reader, Scan, ScanInfo, ScanIter, file_head,
    locate_point, read_all,
};
pub use rect_files::{
    CuboidRecord, PlanarRectRecord, PlaneRecord, RectFormat, load_polygons, load_rects,
    load_rects_csv, polygons_from_csv, polygons_from_json, read_rects_csv, read_rects_json,
    write_boxes_ply, write_cuboids, write_planar_rects, write_undefined_points,
};
pub use scan_files::{POSES_FILES, ScanFormat, ScanFrame, ScanToWrite, write_scans};
pub use voxels::{Voxel, ramp, write_voxel_ply, write_voxel_ply_to};
pub use write::{Column, ColumnType, PointWriter, TableWriter, Value, WriteFormat, write_points};
