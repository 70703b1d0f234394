//! OctoMap scan graphs: the binary `.graph` (ScanGraph::readBinary) and the plain-text
//! log (ScanGraph::readPlainASCII). Each node is one scan, its points in the sensor frame,
//! its pose mapping them to the world. OctoMap's frame is ours (metres, right-handed, z up).
//!
//! Binary layout (little-endian; octomap/src/ScanGraph.cpp, Pointcloud.cpp, math/*.cpp):
//! `u32 nodes`, per node `u32 n`, `n × (i32 3, f64 x y z)`, pose `i32 3, f64 t×3, i32 4,
//! f64 qw qx qy qz`, `u32 id`; then `u32 edges`, per edge `u32 u32`, pose, `f64 weight`.
//!
//! The pose follows the points, so a file is indexed first (skipping over the points
//! inside one read buffer) and then streamed; a stream (stdin) is first copied to a
//! temporary file, so memory stays bounded whatever its size.

use std::fs::File;
use std::io::{BufRead, BufReader, Read};

use nalgebra::{Quaternion, Translation3, UnitQuaternion};
use rmap_geom::{Point3, Pose};

use crate::reader::{Backend, Chunk, Ctx, Details, Input, ScanInfo};
use crate::text::{Line, Lines, fields};
use crate::uos::{parse_number, parse_xyz};
use crate::{Error, Location, ReadOptions, Result};

/// Bytes of one point record: `i32 3` + 3 × f64.
const POINT: u64 = 4 + 24;
/// Bytes of a pose record: `i32 3` + 3 × f64 + `i32 4` + 4 × f64.
const POSE: u64 = 4 + 24 + 4 + 32;
/// Bytes of an edge record: two ids, a pose, a weight.
const EDGE: u64 = 8 + POSE + 8;
/// The fewest bytes a node takes: its point count, pose and id.
const MIN_NODE: u64 = 4 + POSE + 4;

/// Where one node's points are.
struct Node {
    /// Byte offset of the first point record.
    points_at: u64,
    count: u64,
}

/// The binary `.graph` backend.
pub(crate) struct GraphBackend {
    ctx: Ctx,
    src: Source,
    nodes: Vec<Node>,
    scans: Vec<ScanInfo>,
    /// Nodes in the file, before `ReadOptions::scans` picks some.
    node_count: usize,
    edges: u64,
    /// The node being read, and how many of its points have been read.
    current: usize,
    done_in_current: u64,
    buf: Vec<u8>,
}

fn le_u32(b: &[u8]) -> u32 {
    let mut a = [0u8; 4];
    a.copy_from_slice(&b[..4]);
    u32::from_le_bytes(a)
}

fn le_f64(b: &[u8]) -> f64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[..8]);
    f64::from_le_bytes(a)
}

/// A buffered file and the offset of its position. Moving forward goes through
/// `BufReader::seek_relative`, which keeps the read buffer when the target is inside it:
/// `Seek::seek` drops it, and indexing 30,000 small nodes paid a system call and a
/// refill for each (7 s).
struct Source {
    file: BufReader<File>,
    at: u64,
    len: u64,
}

impl Source {
    fn seek_to(&mut self, to: u64) -> std::io::Result<()> {
        if to != self.at {
            let delta = i64::try_from(to).unwrap_or(i64::MAX) - i64::try_from(self.at).unwrap_or(0);
            self.file.seek_relative(delta)?;
            self.at = to;
        }
        Ok(())
    }

    fn read_exact(&mut self, buf: &mut [u8]) -> std::io::Result<()> {
        self.file.read_exact(buf)?;
        self.at += buf.len() as u64;
        Ok(())
    }
}

/// Reads records at known offsets, naming the offset in every error.
struct Cursorish<'a> {
    src: &'a mut Source,
    ctx: &'a Ctx,
}

impl Cursorish<'_> {
    fn at(&self) -> u64 {
        self.src.at
    }

    fn left(&self) -> u64 {
        self.src.len.saturating_sub(self.src.at)
    }

    fn read<const N: usize>(&mut self, what: &str) -> Result<[u8; N]> {
        let mut b = [0u8; N];
        if self.left() < N as u64 {
            return Err(self.ctx.invalid(
                Location::Byte(self.at()),
                format!("truncated: {what} needs {N} bytes, {} remain", self.left()),
            ));
        }
        self.src.read_exact(&mut b).map_err(|e| self.ctx.io(e))?;
        Ok(b)
    }

    fn u32(&mut self, what: &str) -> Result<u32> {
        Ok(u32::from_le_bytes(self.read::<4>(what)?))
    }

    /// An `i32` component count OctoMap writes before each vector and quaternion.
    fn marker(&mut self, want: u32, what: &str) -> Result<()> {
        let at = self.at();
        let got = self.u32(what)?;
        if got != want {
            return Err(self.ctx.invalid(
                Location::Byte(at),
                format!("{what}: component count {got}, expected {want} (not an OctoMap .graph?)"),
            ));
        }
        Ok(())
    }

    fn pose(&mut self, what: &str) -> Result<Pose> {
        let at = self.at();
        self.marker(3, what)?;
        let t: [u8; 24] = self.read(what)?;
        self.marker(4, what)?;
        let q: [u8; 32] = self.read(what)?;
        let t = [le_f64(&t[0..]), le_f64(&t[8..]), le_f64(&t[16..])];
        let q = [le_f64(&q[0..]), le_f64(&q[8..]), le_f64(&q[16..]), le_f64(&q[24..])];
        pose_from_parts(t, q).ok_or_else(|| {
            self.ctx.invalid(
                Location::Byte(at),
                format!("{what}: not a finite pose with a non-zero quaternion"),
            )
        })
    }

    /// Skip `bytes` (the caller has checked that they are there).
    fn skip(&mut self, bytes: u64) -> Result<()> {
        let to = self.at() + bytes;
        self.src.seek_to(to).map_err(|e| self.ctx.io(e))
    }
}

/// A pose from translation and OctoMap quaternion `(w, x, y, z)`, normalised.
fn pose_from_parts(t: [f64; 3], q: [f64; 4]) -> Option<Pose> {
    if t.iter().chain(&q).any(|v| !v.is_finite()) {
        return None;
    }
    let q = Quaternion::new(q[0], q[1], q[2], q[3]);
    let norm = q.norm();
    if norm <= 1e-9 {
        return None;
    }
    Some(Pose::from_parts(Translation3::new(t[0], t[1], t[2]), UnitQuaternion::new_normalize(q)))
}

impl GraphBackend {
    pub(crate) fn open(input: Input, ctx: Ctx, opts: &ReadOptions) -> Result<GraphBackend> {
        let file = input.into_file(&ctx)?;
        let len = file.metadata().map_err(|e| ctx.io(e))?.len();
        let mut src = Source { file: BufReader::with_capacity(1 << 20, file), at: 0, len };
        if len == 0 {
            return Err(ctx.invalid(Location::Byte(0), "empty file"));
        }
        let mut c = Cursorish { src: &mut src, ctx: &ctx };
        let node_count = c.u32("node count")?;
        // Checked before anything is allocated: a lying count cannot cost memory.
        if u64::from(node_count) * MIN_NODE > c.left() {
            return Err(ctx.invalid(
                Location::Byte(0),
                format!(
                    "truncated: {node_count} nodes need at least {} bytes, only {} remain",
                    u64::from(node_count) * MIN_NODE,
                    c.left()
                ),
            ));
        }
        let mut nodes = Vec::new();
        let mut scans = Vec::new();
        for i in 0..node_count {
            let count_at = c.at();
            let count = c.u32("point count")? as u64;
            let need = count * POINT;
            let left = c.left();
            if need > left {
                return Err(ctx.invalid(
                    Location::Byte(count_at),
                    format!("truncated: node {i} declares {count} points ({need} bytes), only {left} bytes remain"),
                ));
            }
            let points_at = c.at();
            c.skip(need)?;
            let pose = c.pose(&format!("pose of node {i}"))?;
            let id = c.u32("node id")?;
            if opts.scans.as_ref().is_none_or(|r| r.contains(&(i as usize))) {
                nodes.push(Node { points_at, count });
                scans.push(ScanInfo {
                    index: scans.len(),
                    name: format!("node {id}"),
                    origin: pose.translation.vector.into(),
                    pose: Some(pose),
                    origin_known: true,
                });
            }
        }
        let edges_at = c.at();
        let edges = c.u32("edge count")? as u64;
        let left = c.left();
        if edges * EDGE > left {
            return Err(ctx.invalid(
                Location::Byte(edges_at),
                format!(
                    "truncated: {edges} edges need {} bytes, only {left} bytes remain (or the file holds more than the {node_count} nodes its header declares)",
                    edges * EDGE
                ),
            ));
        }
        // The edges' component counts tell an edge list from the nodes of a header
        // that declares fewer than the file holds.
        for e in 0..edges {
            c.skip(8)?;
            let what = format!("edge {e} (after the {node_count} nodes the header declares)");
            c.marker(3, &what)?;
            c.skip(24)?;
            c.marker(4, &what)?;
            c.skip(32 + 8)?;
        }
        let end = c.at();
        if end < len {
            ctx.lying_header(
                Location::Byte(end),
                format!(
                    "{} bytes follow the {node_count} nodes and {edges} edges the file declares (ignored)",
                    len - end
                ),
            )?;
        }
        Ok(GraphBackend {
            ctx,
            src,
            nodes,
            scans,
            node_count: node_count as usize,
            edges,
            current: 0,
            done_in_current: 0,
            buf: Vec::new(),
        })
    }
}

impl Backend for GraphBackend {
    fn read_chunk(&mut self, chunk: &mut Chunk, max: usize) -> Result<bool> {
        loop {
            let Some(node) = self.nodes.get(self.current) else { return Ok(false) };
            let left = node.count - self.done_in_current;
            if left == 0 {
                self.current += 1;
                self.done_in_current = 0;
                continue;
            }
            let at = node.points_at + self.done_in_current * POINT;
            // Usually a short skip forward (the pose and id of the node before), inside
            // the read buffer.
            self.src.seek_to(at).map_err(|e| self.ctx.io(e))?;
            let room = max.saturating_sub(chunk.points.len()).max(1) as u64;
            let n = left.min(room).min(crate::binio::MAX_BUFFER_BYTES as u64 / POINT);
            self.buf.resize((n * POINT) as usize, 0);
            self.src.read_exact(&mut self.buf).map_err(|e| self.ctx.io(e))?;
            chunk.scan = self.current;
            chunk.points.reserve(n as usize);
            for (k, rec) in self.buf.chunks_exact(POINT as usize).enumerate() {
                let rec_at = at + k as u64 * POINT;
                if le_u32(rec) != 3 {
                    return Err(self.ctx.invalid(
                        Location::Byte(rec_at),
                        format!("point component count {}, expected 3", le_u32(rec)),
                    ));
                }
                let p = Point3::new(le_f64(&rec[4..]), le_f64(&rec[12..]), le_f64(&rec[20..]));
                chunk.push(p, &self.ctx, || Location::Byte(rec_at))?;
            }
            self.done_in_current += n;
            if self.done_in_current == node.count {
                self.current += 1;
                self.done_in_current = 0;
            }
            return Ok(true);
        }
    }

    fn scans(&self) -> &[ScanInfo] {
        &self.scans
    }

    fn applies_scan_range(&self) -> bool {
        true
    }

    fn scans_in_input(&self) -> Option<usize> {
        Some(self.node_count)
    }

    fn scans_known(&self) -> Option<usize> {
        Some(self.scans.len())
    }

    fn details(&self) -> Details {
        vec![
            ("nodes".to_owned(), self.nodes.len().to_string()),
            ("edges".to_owned(), self.edges.to_string()),
        ]
    }
}

/// The pose of an OctoMap log `NODE x y z roll pitch yaw` line: octomath::Pose6D with
/// Quaternion(roll, pitch, yaw), whose matrix is `Rz(yaw)·Ry(pitch)·Rx(roll)`
/// (octomap/src/math/Quaternion.cpp).
pub(crate) fn pose_from_rpy(t: [f64; 3], roll: f64, pitch: f64, yaw: f64) -> Pose {
    Pose::from_parts(
        Translation3::new(t[0], t[1], t[2]),
        UnitQuaternion::from_euler_angles(roll, pitch, yaw),
    )
}

/// The plain-text log backend (`NODE x y z roll pitch yaw`, then `x y z` point lines).
///
/// As ScanGraph::readPlainASCII, lines that are empty or start with `#` or a space are
/// skipped, and a point line needs three numbers (extra fields ignored).
pub(crate) struct GraphLogBackend {
    ctx: Ctx,
    lines: Lines,
    scans: Vec<ScanInfo>,
    /// Node position in the file (for `ReadOptions::scans`) and whether it is kept.
    node: Option<(usize, bool)>,
    range: Option<std::ops::Range<usize>>,
    seen_node: bool,
    points: u64,
}

impl GraphLogBackend {
    pub(crate) fn open(input: Input, ctx: Ctx, opts: &ReadOptions) -> Result<GraphLogBackend> {
        let read: Box<dyn BufRead + Send> = input.into_read(&ctx)?;
        Ok(GraphLogBackend {
            ctx,
            lines: Lines::new(read),
            scans: Vec::new(),
            node: None,
            range: opts.scans.clone(),
            seen_node: false,
            points: 0,
        })
    }

    fn node_line(&mut self, line: &[u8], at: u64) -> Result<()> {
        let mut v = [0.0; 6];
        let mut n = 0;
        for (i, f) in crate::text::fields(&line[4..]).enumerate() {
            if i < 6 {
                v[i] = parse_number(f).ok_or_else(|| {
                    self.ctx.invalid(Location::Line(at), "NODE: a value is not a number")
                })?;
            }
            n = i + 1;
        }
        if n < 6 {
            return Err(self.ctx.invalid(
                Location::Line(at),
                format!("NODE needs x y z roll pitch yaw, found {n} values"),
            ));
        }
        if v.iter().any(|x| !x.is_finite()) {
            return Err(self.ctx.invalid(Location::Line(at), "NODE: non-finite pose"));
        }
        let position = self.node.map_or(0, |(p, _)| p + 1);
        let keep = self.range.as_ref().is_none_or(|r| r.contains(&position));
        self.node = Some((position, keep));
        self.seen_node = true;
        if keep {
            let pose = pose_from_rpy([v[0], v[1], v[2]], v[3], v[4], v[5]);
            self.scans.push(ScanInfo {
                index: self.scans.len(),
                name: format!("node {position}"),
                origin: pose.translation.vector.into(),
                pose: Some(pose),
                origin_known: true,
            });
        }
        Ok(())
    }
}

impl GraphLogBackend {
    /// The error for a line before any NODE line, telling a 3DMatch / Redwood pose log
    /// (the other common `.log`: `i j n` lines, each followed by a 4×4 matrix) apart.
    fn before_first_node(&mut self, line: &[u8], at: u64) -> Error {
        let numbers = |l: &[u8]| fields(l).all(|f| parse_number(f).is_some());
        let integers = |l: &[u8]| fields(l).all(|f| f.iter().all(u8::is_ascii_digit));
        let mut looks_3dmatch = fields(line).count() == 3 && integers(line);
        if looks_3dmatch {
            // Read on: the block's matrix rows are four numbers each.
            for _ in 0..4 {
                match self.lines.next_line(&self.ctx) {
                    Ok(Some(l)) if fields(l).count() == 4 && numbers(l) => {}
                    _ => {
                        looks_3dmatch = false;
                        break;
                    }
                }
            }
        }
        let msg = if looks_3dmatch {
            "not an OctoMap log (it looks like a 3DMatch/Redwood pose log: `i j n` lines, each followed by a 4x4 matrix); an OctoMap log starts with a NODE line"
        } else {
            "a point before the first NODE line (not an OctoMap log?)"
        };
        self.ctx.invalid(Location::Line(at), msg)
    }
}

impl Backend for GraphLogBackend {
    fn read_chunk(&mut self, chunk: &mut Chunk, max: usize) -> Result<bool> {
        while chunk.points.len() < max {
            // The number of the line about to be read (`line` borrows `self.lines`).
            let at = self.lines.line + 1;
            let Some(line) = self.lines.next_line(&self.ctx)? else {
                if !self.seen_node {
                    return Err(self
                        .ctx
                        .invalid(Location::Line(at - 1), "no NODE line (empty log?)"));
                }
                break;
            };
            if line.is_empty() || line[0] == b'#' || line[0] == b' ' {
                continue;
            }
            if line.starts_with(b"NODE") {
                let had = !chunk.points.is_empty() || chunk.skipped > 0;
                let line = line.to_vec();
                self.node_line(&line, at)?;
                // A chunk holds one scan: hand back what the previous node gave.
                if had {
                    return Ok(true);
                }
                continue;
            }
            let Some((_, keep)) = self.node else {
                let line = line.to_vec();
                return Err(self.before_first_node(&line, at));
            };
            match parse_xyz(line) {
                Line::Point(p) => {
                    self.points += 1;
                    if keep {
                        chunk.scan = self.scans.len() - 1;
                        chunk.push(p, &self.ctx, || Location::Line(at))?;
                    }
                }
                Line::Blank => {}
                Line::Bad(why) => return Err(self.ctx.invalid(Location::Line(at), why)),
            }
        }
        Ok(!chunk.points.is_empty() || chunk.skipped > 0)
    }

    fn scans(&self) -> &[ScanInfo] {
        &self.scans
    }

    fn applies_scan_range(&self) -> bool {
        true
    }

    fn scans_in_input(&self) -> Option<usize> {
        Some(self.node.map_or(0, |(p, _)| p + 1))
    }

    // Nodes are met as the text is read.
    fn scans_known(&self) -> Option<usize> {
        None
    }

    fn details(&self) -> Details {
        vec![
            ("nodes".to_owned(), self.scans.len().to_string()),
            ("lines".to_owned(), self.lines.line.to_string()),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// octomap/src/math/Quaternion.cpp builds this matrix from roll, pitch, yaw.
    fn octomap_matrix(roll: f64, pitch: f64, yaw: f64) -> nalgebra::Matrix3<f64> {
        let (sr, cr) = roll.sin_cos();
        let (sp, cp) = pitch.sin_cos();
        let (sy, cy) = yaw.sin_cos();
        nalgebra::Matrix3::new(
            cy * cp,
            cy * sp * sr - sy * cr,
            cy * sp * cr + sy * sr,
            sy * cp,
            sy * sp * sr + cy * cr,
            sy * sp * cr - cy * sr,
            -sp,
            cp * sr,
            cp * cr,
        )
    }

    #[test]
    fn rpy_matches_octomap() {
        for (r, p, y) in [(0.1, 0.2, 0.3), (-1.0, 0.7, 2.9), (3.0, -1.2, -0.4)] {
            let pose = pose_from_rpy([0.0; 3], r, p, y);
            let m = pose.rotation.to_rotation_matrix();
            assert!((m.matrix() - octomap_matrix(r, p, y)).norm() < 1e-12);
        }
    }
}
