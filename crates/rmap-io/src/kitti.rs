//! Raw binary point files `.bin`: little-endian float32 records, no header.
//!
//! KITTI Velodyne frames hold `x y z reflectance` (4 floats); nuScenes `*.pcd.bin` sweeps
//! `x y z intensity ring` (5); mmdetection3d's ScanNet and SUN RGB-D `.bin` `x y z r g b`
//! (6). Nothing in the file says which, so a wrong layout reads as plausible-looking
//! garbage. The layout comes from [`ReadOptions::bin_layout`], else from the name
//! (`*.pcd.bin` → 5 floats), else KITTI's 4 floats, which is then checked against the
//! file: its size, the reflectance column's range, and whether another layout that fits
//! the size reads as a much smoother sequence of points (a scanner's points, and their
//! colours, change little from one record to the next; read with the wrong record size,
//! every column jumps between unrelated fields). A guess that cannot be checked (a
//! stream, a tiny file) is a warning.

use std::io::BufRead;
use std::path::Path;

use rmap_geom::Point3;

use crate::binio::read_full;
use crate::reader::{Backend, BinLayout, Chunk, Ctx, Details, Input, ScanInfo};
use crate::{Location, ReadOptions, Result};

/// Bytes read from the start of a file to check a guessed layout (a multiple of 16, 20
/// and 24, so every candidate layout sees whole records).
const SAMPLE_BYTES: usize = 240 * 400;
/// Fewer records than this cannot be judged.
const MIN_SAMPLE_RECORDS: usize = 32;
/// The flags that set the layout, for messages.
const FLAGS: &str = "--bin-layout f32xN or --bin-fields x,y,z,...";

pub(crate) struct KittiBackend {
    ctx: Ctx,
    read: Box<dyn BufRead + Send>,
    offset: u64,
    layout: BinLayout,
    /// How the layout was chosen, for `stats`.
    source: &'static str,
    scans: Vec<ScanInfo>,
    buf: Vec<u8>,
    done: bool,
    /// The file's size, when the input is a file (for [`Backend::points_ahead`]).
    len: Option<u64>,
}

/// Records read and converted at a time: the byte buffer (64 KiB of KITTI records) stays in
/// cache and costs few page faults, where one sized for a whole chunk (a megabyte) was
/// faulted in page by page for each file.
const PIECE_RECORDS: usize = 4096;

impl KittiBackend {
    pub(crate) fn open(input: Input, ctx: Ctx, opts: &ReadOptions) -> Result<KittiBackend> {
        // A regular file's first bytes, read once for the checks. A pipe's, once sampled,
        // would be gone for the reader: it is read as a stream, unchecked.
        let sample = match &input {
            Input::Path(p) if crate::reader::is_regular_file(p) => Some(read_sample(p, &ctx)?),
            Input::Path(_) | Input::Stream(_) => None,
        };
        if let Some(sample) = &sample
            && looks_like_text(&sample[..sample.len().min(TEXT_SAMPLE_BYTES)])
        {
            return Err(ctx.invalid(
                Location::Byte(0),
                "text in a binary float32 file (wrong format? see --input-format)",
            ));
        }
        let by_name = ctx.name.to_ascii_lowercase().ends_with(".pcd.bin");
        let (layout, source) = match (opts.bin_layout, by_name, &input, sample) {
            (Some(l), ..) => (l, "given"),
            (None, true, ..) => {
                (BinLayout::NUSCENES, "*.pcd.bin name (nuScenes: x y z intensity ring)")
            }
            (None, false, Input::Path(p), Some(sample)) => {
                check_kitti_guess(p, &sample, &ctx)?;
                (BinLayout::KITTI, "guessed as KITTI's x y z reflectance, checked")
            }
            (None, false, ..) => {
                ctx.warn(format!(
                    "record layout not checked (a stream): read as KITTI's f32x4 (x y z reflectance); {FLAGS} sets it"
                ));
                (BinLayout::KITTI, "guessed as KITTI's x y z reflectance, not checked")
            }
        };
        let len = match &input {
            Input::Path(p) => std::fs::metadata(p).ok().map(|m| m.len()),
            Input::Stream(_) => None,
        };
        // A file is read in pieces of the buffer's own size: the megabyte buffer readers get
        // elsewhere was filled (and faulted in) here only to be copied out again.
        let read = input.into_read_buffered(&ctx, PIECE_RECORDS * layout.record_bytes())?;
        let scans = vec![ScanInfo {
            index: 0,
            name: ctx.name.clone(),
            origin: Point3::origin(),
            pose: None,
            // KITTI and nuScenes sweeps are in the lidar's own frame: it stands at the
            // origin. Other layouts (ScanNet / SUN RGB-D x y z r g b) are reconstructions in a
            // scene frame, with no sensor position.
            origin_known: layout == BinLayout::KITTI || layout == BinLayout::NUSCENES,
        }];
        Ok(KittiBackend {
            ctx,
            read,
            offset: 0,
            layout,
            source,
            scans,
            buf: Vec::new(),
            done: false,
            len,
        })
    }
}

/// The first [`SAMPLE_BYTES`] of the file at `path` (all of a shorter one).
fn read_sample(path: &Path, ctx: &Ctx) -> Result<Vec<u8>> {
    let mut sample = vec![0u8; SAMPLE_BYTES];
    let mut f = crate::reader::open(path, ctx)?;
    let got = read_full(&mut f, &mut sample).map_err(|e| ctx.io(e))?;
    sample.truncate(got);
    Ok(sample)
}

/// Check that a file read as KITTI's 4 floats is plausibly one, from its size and `sample`
/// (its first bytes, [`read_sample`]); an error names the layouts that fit better, a
/// warning says when the check could not tell.
fn check_kitti_guess(path: &Path, sample: &[u8], ctx: &Ctx) -> Result<()> {
    let len = std::fs::metadata(path).map_err(|e| ctx.io(e))?.len();
    let fits: Vec<usize> = [4, 5, 6].into_iter().filter(|n| len % (4 * n) as u64 == 0).collect();
    let others: Vec<usize> = fits.iter().copied().filter(|&n| n != 4).collect();
    let names = |v: &[usize]| {
        v.iter()
            .map(|n| format!("f32x{n} ({} bytes a record)", 4 * n))
            .collect::<Vec<_>>()
            .join(" or ")
    };
    if len == 0 {
        return Ok(()); // the reader reports the empty file
    }
    if !fits.contains(&4) {
        if others.is_empty() {
            return Ok(()); // the reader reports the partial record at its offset
        }
        return Err(ctx.invalid(
            Location::Byte(len - len % 16),
            format!(
                "{len} bytes is not a whole number of KITTI's 16-byte records (x y z reflectance) but fits {}: set the layout with {FLAGS}",
                names(&others)
            ),
        ));
    }
    let floats: Vec<f32> =
        sample.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
    if floats.len() / 4 < MIN_SAMPLE_RECORDS {
        ctx.warn(format!(
            "record layout not checked ({} records are too few): read as KITTI's f32x4 (x y z reflectance); {FLAGS} sets it",
            floats.len() / 4
        ));
        return Ok(());
    }
    let reflectance: Vec<f32> =
        floats.chunks_exact(4).map(|r| r[3]).filter(|v| v.is_finite()).collect();
    let in_range = reflectance.iter().filter(|v| (0.0..=255.0).contains(*v)).count();
    let range_ok = in_range * 100 >= reflectance.len() * 99;
    let own = roughness(&floats, 4);
    let smoother: Vec<usize> =
        others.iter().copied().filter(|&n| roughness(&floats, n) < 0.5 * own).collect();
    if range_ok && smoother.is_empty() {
        return Ok(());
    }
    let why = if range_ok {
        format!(
            "read as {} its points are much smoother than as KITTI's x y z reflectance",
            names(&smoother)
        )
    } else {
        format!(
            "{} of {} reflectance values (4th float) lie outside 0..255",
            reflectance.len() - in_range,
            reflectance.len()
        )
    };
    if others.is_empty() {
        ctx.warn(format!(
            "does not look like a KITTI x y z reflectance file ({why}); read as f32x4 anyway: {FLAGS} sets the layout"
        ));
        return Ok(());
    }
    Err(ctx.invalid(
        Location::None,
        format!(
            "record layout unclear: {why}; the file size fits f32x4 (16 bytes a record) and {}: say which with {FLAGS}",
            names(&others)
        ),
    ))
}

/// Bytes of a file's start that must not all be text ([`looks_like_text`]).
const TEXT_SAMPLE_BYTES: usize = 4096;

/// Whether `bytes` (at least 16 of them) are text: printable ASCII, tabs and line ends only.
/// Float32 records are not: their bytes take all 256 values, and common ones hold zero bytes
/// (1.0 is `00 00 80 3f`); a text cloud read as floats would be plausible-looking garbage
/// (`1.0 ` is 1.5e-19).
fn looks_like_text(bytes: &[u8]) -> bool {
    bytes.len() >= 16 && bytes.iter().all(|&b| matches!(b, b'\t' | b'\n' | b'\r' | 0x20..=0x7e))
}

/// How much each column of `floats`, read as records of `n` values, jumps from one
/// record to the next, relative to its spread (mean over the columns; about 1.1 for
/// values in random order, near 0 for a smooth sequence).
fn roughness(floats: &[f32], n: usize) -> f64 {
    let records: Vec<&[f32]> =
        floats.chunks_exact(n).filter(|r| r.iter().all(|v| v.is_finite())).collect();
    if records.len() < 2 {
        return f64::INFINITY;
    }
    let mut total = 0.0;
    for c in 0..n {
        let v: Vec<f64> = records.iter().map(|r| f64::from(r[c])).collect();
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        let spread = v.iter().map(|x| (x - mean).abs()).sum::<f64>() / v.len() as f64;
        let step = v.windows(2).map(|w| (w[1] - w[0]).abs()).sum::<f64>() / (v.len() - 1) as f64;
        total += if spread > 0.0 { step / spread } else { 0.0 };
    }
    total / n as f64
}

impl Backend for KittiBackend {
    fn read_chunk(&mut self, chunk: &mut Chunk, max: usize) -> Result<bool> {
        chunk.scan = 0;
        let record = self.layout.record_bytes();
        let [ix, iy, iz] = self.layout.xyz.map(|i| i * 4);
        let mut left = (max - chunk.points.len().min(max)).max(1);
        let mut read_any = false;
        while left > 0 && !self.done {
            let want = left.min(PIECE_RECORDS) * record;
            self.buf.resize(want, 0);
            let n = read_full(&mut self.read, &mut self.buf).map_err(|e| self.ctx.io(e))?;
            if n < want {
                self.done = true;
            }
            if n % record != 0 {
                let at = self.offset + (n - n % record) as u64;
                return Err(self.ctx.invalid(
                    Location::Byte(at),
                    format!("truncated record: {} of {record} bytes", n % record),
                ));
            }
            if n == 0 && self.offset == 0 {
                return Err(self.ctx.invalid(Location::Byte(0), "empty file"));
            }
            chunk.points.reserve(n / record);
            for (i, rec) in self.buf[..n].chunks_exact(record).enumerate() {
                let f = |k: usize| f32::from_le_bytes([rec[k], rec[k + 1], rec[k + 2], rec[k + 3]]);
                let p = Point3::new(f(ix) as f64, f(iy) as f64, f(iz) as f64);
                let at = self.offset + (i * record) as u64;
                chunk.push(p, &self.ctx, || Location::Byte(at))?;
            }
            self.offset += n as u64;
            left -= n / record;
            read_any |= n > 0;
        }
        if self.done {
            // Nothing more to read: the buffers need not live on through what follows.
            self.buf = Vec::new();
            self.read = Box::new(std::io::empty());
        }
        Ok(read_any)
    }

    fn points_ahead(&self) -> Option<usize> {
        let left = self.len?.saturating_sub(self.offset);
        usize::try_from(left / self.layout.record_bytes() as u64).ok()
    }

    fn scans(&self) -> &[ScanInfo] {
        &self.scans
    }

    fn details(&self) -> Details {
        let fields = if self.layout == BinLayout::KITTI {
            "x y z reflectance (float32 LE)".to_owned()
        } else {
            format!("{} (float32 LE)", self.layout)
        };
        vec![
            ("record_bytes".to_owned(), self.layout.record_bytes().to_string()),
            ("fields".to_owned(), fields),
            ("layout".to_owned(), format!("{}: {}", self.layout, self.source)),
        ]
    }
}

#[cfg(test)]
mod tests {
    use std::io::Cursor;

    use proptest::prelude::*;

    use super::looks_like_text;
    use crate::{Chunk, Format, ReadOptions, Reader};

    fn record(x: f32, y: f32, z: f32) -> Vec<u8> {
        [x, y, z, 0.5].iter().flat_map(|v| v.to_le_bytes()).collect()
    }

    #[test]
    fn text_is_told_from_float_records() {
        assert!(looks_like_text(b"1.0 2.0 3.0\n4.0 5.0 6.0\n"));
        assert!(looks_like_text(b"x\ty\tz\r\n1\t2\t3\r\n10\t20\t30"));
        assert!(!looks_like_text(b"1.0 2.0 3.0\n")); // too short to judge
        assert!(!looks_like_text(&[record(1.0, 2.0, 3.0), record(4.0, 5.0, 6.0)].concat()));
        // Records of floats whose bytes are printable, with a reflectance whose are not.
        let printable = f32::from_le_bytes(*b"1.0 ");
        assert!(!looks_like_text(&record(printable, printable, printable)));
        assert!(looks_like_text(&printable.to_le_bytes().repeat(4)));
    }

    #[test]
    fn reads_records_and_drops_nan() {
        let mut bytes = record(1.0, 2.0, 3.0);
        bytes.extend(record(f32::NAN, 0.0, 0.0));
        bytes.extend(record(-1.0, -2.0, -3.5));
        let r = Reader::new(Cursor::new(bytes), "k.bin", Format::Kitti, &ReadOptions::default())
            .unwrap();
        let scans: Vec<_> = r.scans_iter().collect::<crate::Result<_>>().unwrap();
        assert_eq!(scans[0].points.len(), 2);
        assert_eq!(scans[0].skipped, 1);
        assert_eq!(scans[0].points[1].z, -3.5);
    }

    #[test]
    fn a_file_reads_in_pieces_into_one_buffer_of_its_size() {
        // Records over several pieces, some non-finite, and one cut short at the end.
        let n = 3 * super::PIECE_RECORDS + 17;
        let p = |i: usize| (i as f32 * 0.25, -(i as f32), 1.5);
        let mut bytes: Vec<u8> = (0..n)
            .flat_map(|i| {
                if i % 1000 == 3 {
                    record(f32::NAN, 0.0, 0.0)
                } else {
                    record(p(i).0, p(i).1, p(i).2)
                }
            })
            .collect();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("k.bin");
        std::fs::write(&path, &bytes).unwrap();
        for chunk_size in [5, 1 << 16] {
            let opts = ReadOptions { chunk_size, ..ReadOptions::default() };
            let scans: Vec<_> = Reader::from_path(&path, &opts)
                .unwrap()
                .scans_iter()
                .collect::<crate::Result<_>>()
                .unwrap();
            let s = &scans[0];
            let want: Vec<_> = (0..n).filter(|i| i % 1000 != 3).collect();
            assert_eq!((s.points.len(), s.skipped), (want.len(), (n - want.len()) as u64));
            assert!(want.iter().zip(&s.points).all(|(&i, q)| {
                (q.x, q.y, q.z) == (f64::from(p(i).0), f64::from(p(i).1), f64::from(p(i).2))
            }));
            // Sized once from the file's size (the non-finite records' room is left over).
            assert_eq!(s.points.capacity(), n, "chunk size {chunk_size}");
        }
        bytes.truncate(bytes.len() - 5);
        std::fs::write(&path, &bytes).unwrap();
        let err = Reader::from_path(&path, &ReadOptions::default())
            .unwrap()
            .scans_iter()
            .collect::<crate::Result<Vec<_>>>()
            .unwrap_err()
            .to_string();
        assert!(err.contains(&format!("byte {}", (n - 1) * 16)), "{err}");
    }

    proptest! {
        /// Cut anywhere: a whole number of records reads, anything else is a truncation error
        /// at the offset of the partial record.
        #[test]
        fn truncation_is_reported_at_its_offset(n in 1usize..40, cut in 0usize..16, chunk in 1usize..9) {
            let mut bytes: Vec<u8> = (0..n).flat_map(|i| record(i as f32, 0.0, 1.0)).collect();
            bytes.truncate(bytes.len() - cut);
            let opts = ReadOptions { chunk_size: chunk, ..ReadOptions::default() };
            let mut r = Reader::new(Cursor::new(bytes), "k.bin", Format::Kitti, &opts).unwrap();
            let mut c = Chunk::default();
            let res = (|| { while r.read_chunk(&mut c)? {} Ok::<_, crate::Error>(r.points_read()) })();
            if cut == 0 {
                prop_assert_eq!(res.unwrap(), n as u64);
            } else {
                let msg = res.unwrap_err().to_string();
                let expect = format!("byte {}", (n - 1) * 16);
                prop_assert!(msg.contains(&expect), "{}", msg);
            }
        }
    }
}
