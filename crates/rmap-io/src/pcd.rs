//! Point Cloud Library PCD: ascii, binary, binary_compressed.
//!
//! The header is parsed by `pcd-rs` ([`pcd_rs::PcdMeta`]); the body is read here.
//! `pcd-rs`'s reader yields one `DynRecord` per point (a `Vec` of per-field `Vec`s:
//! several allocations a point) and, for binary_compressed, first transposes the whole
//! decompressed body into a second buffer; its LZF decoder is private. Since the header
//! fixes the record layout, the body is read directly: ascii and binary stream in
//! chunks; binary_compressed is one LZF block of structure-of-arrays columns, so it is
//! decompressed whole (memory = the uncompressed body) and its columns read in chunks.
//!
//! VIEWPOINT: PCL stores points in the cloud's own frame and never moves them by the
//! viewpoint; the viewpoint is the sensor's pose in that frame. So the scan's pose is
//! the viewpoint (origin = its translation) and the points come out exactly as stored:
//! they are already in the world frame, so the reader does not apply the pose to them.
//! An identity viewpoint (or none) gives `pose: None` and an unknown origin: PCL writes
//! `VIEWPOINT 0 0 0 1 0 0 0` whether or not it knew where the sensor was.

use std::io::BufRead;

use pcd_rs::{DataKind, PcdMeta, ValueKind};
use rmap_geom::{Point3, Pose};

use crate::binio::{self, Scalar};
use crate::reader::{Backend, Chunk, Ctx, Details, Input, ScanInfo};
use crate::text::{Line, LineParser, Lines};
use crate::{Location, Result};

/// A PCD record (one point) larger than this is a corrupt header.
const MAX_RECORD_BYTES: usize = 1 << 20;

fn scalar(k: ValueKind) -> Scalar {
    match k {
        ValueKind::U8 => Scalar::U8,
        ValueKind::U16 => Scalar::U16,
        ValueKind::U32 => Scalar::U32,
        ValueKind::U64 => Scalar::U64,
        ValueKind::I8 => Scalar::I8,
        ValueKind::I16 => Scalar::I16,
        ValueKind::I32 => Scalar::I32,
        ValueKind::I64 => Scalar::I64,
        ValueKind::F32 => Scalar::F32,
        ValueKind::F64 => Scalar::F64,
    }
}

fn type_code(k: ValueKind) -> String {
    let (t, s) = match k {
        ValueKind::U8 => ('U', 1),
        ValueKind::U16 => ('U', 2),
        ValueKind::U32 => ('U', 4),
        ValueKind::U64 => ('U', 8),
        ValueKind::I8 => ('I', 1),
        ValueKind::I16 => ('I', 2),
        ValueKind::I32 => ('I', 4),
        ValueKind::I64 => ('I', 8),
        ValueKind::F32 => ('F', 4),
        ValueKind::F64 => ('F', 8),
    };
    format!("{t}{s}")
}

/// Where the body's points come from.
enum Body {
    /// One line per point: x, y, z in these token columns.
    Ascii { lines: Lines, parser: LineParser, leading: bool },
    /// Fixed-size records streamed from the input.
    Binary { read: Box<dyn BufRead + Send>, buf: Vec<u8>, offset: u64 },
    /// The whole decompressed body, one column per field.
    Columns { data: Vec<u8> },
}

/// The PCD backend: one scan, posed by VIEWPOINT.
pub(crate) struct PcdBackend {
    ctx: Ctx,
    body: Body,
    points: u64,
    index: u64,
    record: usize,
    /// Per axis: byte offset in a record (binary) or of the column (compressed), and type.
    xyz: [(usize, Scalar); 3],
    scans: Vec<ScanInfo>,
    details: Details,
    /// Whether the data after the declared points has been looked at.
    end_checked: bool,
}

impl PcdBackend {
    pub(crate) fn open(input: Input, ctx: Ctx) -> Result<PcdBackend> {
        let mut read = input.into_read(&ctx)?;
        let text = binio::read_header(&mut read, &ctx, "PCD", |l| {
            l.split_whitespace().next().is_some_and(|k| k.eq_ignore_ascii_case("DATA"))
        })?;
        let meta = PcdMeta::from_reader(&text.bytes[..]).map_err(|e| {
            let at = match &e {
                pcd_rs::Error::ParseError { line, .. } => Location::Line(*line as u64),
                _ => Location::None,
            };
            ctx.invalid(at, format!("bad PCD header: {e}"))
        })?;
        let fields = &meta.field_defs.fields;
        let mut record = 0usize;
        let mut column = 0usize;
        let mut found: [Option<(usize, usize, Scalar)>; 3] = [None; 3];
        for f in fields {
            if let Some(k) = ["x", "y", "z"].iter().position(|a| *a == f.name) {
                found[k] = Some((record, column, scalar(f.kind)));
            }
            // Bound the record so no size arithmetic below can overflow.
            let size =
                usize::try_from(f.count).ok().and_then(|c| c.checked_mul(f.kind.byte_size()));
            match size.and_then(|s| record.checked_add(s)) {
                Some(r) if r <= MAX_RECORD_BYTES => record = r,
                _ => {
                    return Err(ctx.invalid(
                        Location::None,
                        format!("PCD records larger than {MAX_RECORD_BYTES} bytes (field {:?} COUNT {})", f.name, f.count),
                    ));
                }
            }
            column += f.count as usize;
        }
        let mut xyz = [(0, Scalar::F32); 3];
        let mut cols = [0usize; 3];
        for (k, axis) in ["x", "y", "z"].into_iter().enumerate() {
            let Some((byte, col, ty)) = found[k] else {
                return Err(ctx.invalid(Location::None, format!("PCD FIELDS has no \"{axis}\"")));
            };
            xyz[k] = (byte, ty);
            cols[k] = col;
        }
        let points = meta.num_points;
        // POINTS sizes the body (pcd-rs trusts it too); PCL rejects a file whose
        // WIDTH × HEIGHT differs. Warn with both, an error under --strict.
        let grid = meta.width.checked_mul(meta.height);
        if grid != Some(points) {
            let line = (1..=text.lines)
                .find(|&n| text.line(n).is_some_and(|l| l.trim_start().starts_with("POINTS")))
                .map_or(Location::None, Location::Line);
            let grid = grid.map_or("more than 2^64".to_owned(), |g| g.to_string());
            ctx.lying_header(
                line,
                format!(
                    "POINTS {points} but WIDTH {} x HEIGHT {} = {grid}; reading {points} points",
                    meta.width, meta.height
                ),
            )?;
        }
        let body_start = text.bytes.len() as u64;
        let body = match meta.data {
            DataKind::Ascii => {
                let mut lines = Lines::new(read);
                lines.line = text.lines;
                Body::Ascii {
                    lines,
                    parser: LineParser::with_columns(cols),
                    leading: cols == [0, 1, 2],
                }
            }
            DataKind::Binary => Body::Binary { read, buf: Vec::new(), offset: body_start },
            DataKind::BinaryCompressed => {
                let (data, end) = decompress_body(&mut read, &ctx, body_start, points, record)?;
                // PCL's writer pads the file with zeros after the compressed block
                // (a few kB in every PCL file at hand): padding, not more data.
                let (extra, zeros) = binio::rest_of(&mut read).map_err(|e| ctx.io(e))?;
                if extra > 0 && !zeros {
                    ctx.lying_header(
                        Location::Byte(end),
                        format!("{extra} bytes follow the compressed body of the {points} points the header declares (ignored)"),
                    )?;
                }
                // Column k starts after all the earlier fields' columns.
                for axis in &mut xyz {
                    axis.0 = axis.0.saturating_mul(points as usize);
                }
                Body::Columns { data }
            }
        };
        let vp = &meta.viewpoint;
        let pose = viewpoint_pose([vp.tx, vp.ty, vp.tz], [vp.qw, vp.qx, vp.qy, vp.qz]);
        let scans = vec![ScanInfo {
            index: 0,
            name: ctx.name.clone(),
            origin: pose.map_or(Point3::origin(), |p| p.translation.vector.into()),
            pose,
            origin_known: pose.is_some(),
        }];
        let data = match meta.data {
            DataKind::Ascii => "ascii",
            DataKind::Binary => "binary",
            DataKind::BinaryCompressed => "binary_compressed",
        };
        let details = vec![
            ("pcd_version".to_owned(), meta.version.clone()),
            ("data".to_owned(), data.to_owned()),
            (
                "fields".to_owned(),
                fields
                    .iter()
                    .map(|f| {
                        let n = if f.count == 1 { String::new() } else { format!("x{}", f.count) };
                        format!("{}:{}{n}", f.name, type_code(f.kind))
                    })
                    .collect::<Vec<_>>()
                    .join(" "),
            ),
            ("width".to_owned(), meta.width.to_string()),
            ("height".to_owned(), meta.height.to_string()),
            ("points_declared".to_owned(), points.to_string()),
            (
                "viewpoint".to_owned(),
                format!("{} {} {} {} {} {} {}", vp.tx, vp.ty, vp.tz, vp.qw, vp.qx, vp.qy, vp.qz),
            ),
        ];
        Ok(PcdBackend {
            ctx,
            body,
            points,
            index: 0,
            record: record.max(1),
            xyz,
            scans,
            details,
            end_checked: false,
        })
    }
}

/// The sensor pose a VIEWPOINT gives; `None` for the identity. Rejects a non-finite or
/// zero quaternion by treating it as no pose (PCL would not normalise it either).
fn viewpoint_pose(t: [f64; 3], q: [f64; 4]) -> Option<Pose> {
    let identity = t == [0.0; 3] && (q == [1.0, 0.0, 0.0, 0.0]);
    let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    if identity || !norm.is_finite() || norm == 0.0 || t.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let rotation = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        q[0], q[1], q[2], q[3],
    ));
    Some(Pose::from_parts(nalgebra::Translation3::new(t[0], t[1], t[2]), rotation))
}

/// Read and decompress a binary_compressed body: `u32 compressed, u32 uncompressed`, LZF.
fn decompress_body(
    read: &mut Box<dyn BufRead + Send>,
    ctx: &Ctx,
    start: u64,
    points: u64,
    record: usize,
) -> Result<(Vec<u8>, u64)> {
    let mut sizes = [0u8; 8];
    let got = binio::read_full(read, &mut sizes).map_err(|e| ctx.io(e))?;
    if got < 8 {
        return Err(ctx.invalid(
            Location::Byte(start + got as u64),
            "truncated: binary_compressed body ends inside its two size words",
        ));
    }
    let compressed = u32::from_le_bytes([sizes[0], sizes[1], sizes[2], sizes[3]]) as u64;
    let uncompressed = u32::from_le_bytes([sizes[4], sizes[5], sizes[6], sizes[7]]) as u64;
    let expected = points.saturating_mul(record as u64);
    if uncompressed != expected {
        return Err(ctx.invalid(
            Location::Byte(start + 4),
            format!(
                "binary_compressed body holds {uncompressed} bytes, but POINTS {points} x {record}-byte records need {expected}"
            ),
        ));
    }
    // LZF expands at most ~132x (a 2-byte back reference yields up to 264 bytes): a
    // larger claim is a lying header, not a reason to allocate gigabytes.
    if uncompressed > compressed.saturating_mul(264).saturating_add(64) {
        return Err(ctx.invalid(
            Location::Byte(start),
            format!("binary_compressed sizes are impossible: {compressed} bytes cannot decompress to {uncompressed}"),
        ));
    }
    let mut packed = Vec::new();
    let got = std::io::Read::read_to_end(&mut std::io::Read::take(read, compressed), &mut packed)
        .map_err(|e| ctx.io(e))?;
    if (got as u64) < compressed {
        return Err(ctx.invalid(
            Location::Byte(start + 8 + got as u64),
            format!(
                "truncated: the input ends {} bytes into a {compressed}-byte compressed body",
                got
            ),
        ));
    }
    let data = lzf_decompress(&packed, uncompressed as usize).map_err(|(at, why)| {
        ctx.invalid(Location::Byte(start + 8 + at as u64), format!("corrupt LZF data: {why}"))
    })?;
    Ok((data, start + 8 + compressed))
}

/// Decompress LZF (liblzf's format, as PCL writes it) into exactly `len` bytes.
///
/// Errors give the offset into `input` and the reason. Hand-written because `pcd-rs`
/// keeps its decoder private; the format is two opcodes (literal run, back reference).
pub(crate) fn lzf_decompress(
    input: &[u8],
    len: usize,
) -> std::result::Result<Vec<u8>, (usize, &'static str)> {
    let mut out = Vec::with_capacity(len);
    let mut i = 0;
    while i < input.len() {
        let ctrl = input[i] as usize;
        let op = i;
        i += 1;
        if ctrl < 32 {
            let run = ctrl + 1;
            let lit = input.get(i..i + run).ok_or((op, "literal run past the end of the data"))?;
            if out.len() + run > len {
                return Err((op, "output longer than declared"));
            }
            out.extend_from_slice(lit);
            i += run;
        } else {
            let mut n = ctrl >> 5;
            if n == 7 {
                n += *input.get(i).ok_or((op, "back reference cut off"))? as usize;
                i += 1;
            }
            n += 2;
            let lo = *input.get(i).ok_or((op, "back reference cut off"))? as usize;
            i += 1;
            let back = ((ctrl & 0x1f) << 8) + lo + 1;
            let from =
                out.len().checked_sub(back).ok_or((op, "back reference before the start"))?;
            if out.len() + n > len {
                return Err((op, "output longer than declared"));
            }
            // Overlapping copies repeat bytes: copy one at a time when they overlap.
            if back >= n {
                out.extend_from_within(from..from + n);
            } else {
                for k in 0..n {
                    let b = out[from + k];
                    out.push(b);
                }
            }
        }
    }
    if out.len() != len {
        return Err((input.len(), "output shorter than declared"));
    }
    Ok(out)
}

impl PcdBackend {
    fn push(&self, chunk: &mut Chunk, p: Point3, at: Location) -> Result<()> {
        chunk.push(p, &self.ctx, || at)
    }

    /// After the declared points: more data is a warning naming both counts (an error
    /// under `--strict`), not silently ignored. (binary_compressed is checked on open.)
    fn check_end(&mut self) -> Result<()> {
        let points = self.points;
        match &mut self.body {
            Body::Ascii { lines, .. } => {
                let first = lines.line + 1;
                let mut extra = 0u64;
                while let Some(line) = lines.next_line(&self.ctx)? {
                    if crate::text::fields(line).next().is_some() {
                        extra += 1;
                    }
                }
                if extra > 0 {
                    let msg = format!(
                        "the header declares POINTS {points}, the file holds {} point lines ({extra} after the last declared one, ignored)",
                        points + extra
                    );
                    self.ctx.lying_header(Location::Line(first), msg)?;
                }
            }
            Body::Binary { read, offset, .. } => {
                let extra = binio::skip(read, u64::MAX).map_err(|e| self.ctx.io(e))?;
                if extra > 0 {
                    let record = self.record as u64;
                    let msg = if extra % record == 0 {
                        format!(
                            "the header declares POINTS {points}, the file holds {} ({extra} bytes after the last declared point, ignored)",
                            points + extra / record
                        )
                    } else {
                        format!(
                            "{extra} bytes follow the last of the {points} points the header declares (ignored)"
                        )
                    };
                    self.ctx.lying_header(Location::Byte(*offset), msg)?;
                }
            }
            Body::Columns { .. } => {}
        }
        Ok(())
    }
}

impl Backend for PcdBackend {
    fn points_in_world_frame(&self) -> bool {
        true
    }

    fn read_chunk(&mut self, chunk: &mut Chunk, max: usize) -> Result<bool> {
        chunk.scan = 0;
        let left = self.points - self.index;
        if left == 0 {
            if !self.end_checked {
                self.end_checked = true;
                self.check_end()?;
            }
            return Ok(false);
        }
        let n = left.min(max.saturating_sub(chunk.points.len()).max(1) as u64) as usize;
        let [(ox, tx), (oy, ty), (oz, tz)] = self.xyz;
        let record = self.record;
        let mut body = std::mem::replace(&mut self.body, Body::Columns { data: Vec::new() });
        let result = (|| -> Result<()> {
            match &mut body {
                Body::Ascii { lines, parser, leading } => {
                    let parser_is_leading = *leading;
                    let mut read = 0;
                    while read < n {
                        let at = Location::Line(lines.line + 1);
                        let Some(line) = lines.next_line(&self.ctx)? else {
                            return Err(self.ctx.invalid(
                                at,
                                format!(
                                    "truncated: the input ends after {} of the {} points the header declares",
                                    self.index, self.points
                                ),
                            ));
                        };
                        let parsed = if parser_is_leading {
                            crate::ply::parse_leading_xyz(line)
                        } else {
                            parser.parse(line)
                        };
                        match parsed {
                            Line::Blank => continue,
                            Line::Point(p) => self.push(chunk, p, at)?,
                            Line::Bad(why) => {
                                return Err(self
                                    .ctx
                                    .invalid(at, format!("point {}: {why}", self.index)));
                            }
                        }
                        read += 1;
                        self.index += 1;
                    }
                }
                Body::Binary { read, buf, offset } => {
                    let n = binio::records_per_read(n as u64, record) as usize;
                    buf.resize(n * record, 0);
                    let got = binio::read_full(read, buf).map_err(|e| self.ctx.io(e))?;
                    let whole = got / record;
                    chunk.points.reserve(whole);
                    for (i, rec) in buf[..whole * record].chunks_exact(record).enumerate() {
                        let p = Point3::new(
                            tx.decode(rec.get(ox..).unwrap_or_default(), false),
                            ty.decode(rec.get(oy..).unwrap_or_default(), false),
                            tz.decode(rec.get(oz..).unwrap_or_default(), false),
                        );
                        self.push(chunk, p, Location::Byte(*offset + (i * record) as u64))?;
                    }
                    if got < buf.len() {
                        return Err(self.ctx.invalid(
                            Location::Byte(*offset + got as u64),
                            format!(
                                "truncated: the input ends in point {} of the {} the header declares",
                                self.index + whole as u64,
                                self.points
                            ),
                        ));
                    }
                    *offset += got as u64;
                    self.index += n as u64;
                }
                Body::Columns { data } => {
                    let first = self.index as usize;
                    chunk.points.reserve(n);
                    for i in first..first + n {
                        let at =
                            |o: usize, t: Scalar| data.get(o + i * t.size()..).unwrap_or_default();
                        let p = Point3::new(
                            tx.decode(at(ox, tx), false),
                            ty.decode(at(oy, ty), false),
                            tz.decode(at(oz, tz), false),
                        );
                        // The body is columns, so no one file offset holds the point:
                        // --strict names its index and where its first bad
                        // coordinate sits in the decompressed body.
                        if self.ctx.strict
                            && !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite())
                        {
                            let (o, t) = [(ox, tx), (oy, ty), (oz, tz)]
                                [[p.x, p.y, p.z].iter().position(|v| !v.is_finite()).unwrap_or(0)];
                            return Err(self.ctx.invalid(
                                Location::None,
                                format!(
                                    "point {i} (0-based, of {}): non-finite coordinate (NaN or Inf) at byte {} of the decompressed binary_compressed body, rejected by --strict",
                                    self.points,
                                    o + i * t.size()
                                ),
                            ));
                        }
                        self.push(chunk, p, Location::None)?;
                    }
                    self.index += n as u64;
                }
            }
            Ok(())
        })();
        self.body = body;
        result?;
        Ok(true)
    }

    fn scans(&self) -> &[ScanInfo] {
        &self.scans
    }

    fn details(&self) -> Details {
        self.details.clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lzf_literals_and_back_references() {
        // "abcabcabcX": literal "abc", back reference len 6 distance 3, literal "X".
        let packed = [2, b'a', b'b', b'c', (4 << 5), 2, 0, b'X'];
        assert_eq!(lzf_decompress(&packed, 10).unwrap(), b"abcabcabcX");
        assert!(lzf_decompress(&packed, 9).is_err());
        assert!(lzf_decompress(&[0x20, 5], 3).is_err(), "reference before start");
        assert!(lzf_decompress(&[5, b'a'], 6).is_err(), "cut literal");
    }

    #[test]
    fn identity_viewpoint_is_no_pose() {
        assert!(viewpoint_pose([0.0; 3], [1.0, 0.0, 0.0, 0.0]).is_none());
        let p = viewpoint_pose([0.0; 3], [0.0, 1.0, 0.0, 0.0]).unwrap();
        let q = p * Point3::new(1.0, 2.0, 3.0);
        assert!((q - Point3::new(1.0, -2.0, -3.0)).norm() < 1e-12);
    }
}
