//! KITTI Velodyne `.bin`: little-endian float32 records `x y z reflectance`, no header.

use std::io::BufRead;

use rmap_geom::Point3;

use crate::binio::read_full;
use crate::reader::{Backend, Chunk, Ctx, Details, Input, ScanInfo};
use crate::{Location, Result};

const RECORD: usize = 16;

pub(crate) struct KittiBackend {
    ctx: Ctx,
    read: Box<dyn BufRead + Send>,
    offset: u64,
    scans: Vec<ScanInfo>,
    buf: Vec<u8>,
    done: bool,
}

impl KittiBackend {
    pub(crate) fn open(input: Input, ctx: Ctx) -> Result<KittiBackend> {
        let read = input.into_read(&ctx)?;
        let scans = vec![ScanInfo {
            index: 0,
            name: ctx.name.clone(),
            origin: Point3::origin(),
            pose: None,
        }];
        Ok(KittiBackend { ctx, read, offset: 0, scans, buf: Vec::new(), done: false })
    }
}

impl Backend for KittiBackend {
    fn read_chunk(&mut self, chunk: &mut Chunk, max: usize) -> Result<bool> {
        chunk.scan = 0;
        if self.done {
            return Ok(false);
        }
        let want = (max - chunk.points.len().min(max)).max(1) * RECORD;
        self.buf.resize(want, 0);
        let n = read_full(&mut self.read, &mut self.buf).map_err(|e| self.ctx.io(e))?;
        if n < want {
            self.done = true;
        }
        if n % RECORD != 0 {
            let at = self.offset + (n - n % RECORD) as u64;
            return Err(self.ctx.invalid(
                Location::Byte(at),
                format!("truncated record: {} of {RECORD} bytes", n % RECORD),
            ));
        }
        if n == 0 && self.offset == 0 {
            return Err(self.ctx.invalid(Location::Byte(0), "empty file"));
        }
        chunk.points.reserve(n / RECORD);
        for (i, rec) in self.buf[..n].chunks_exact(RECORD).enumerate() {
            let f = |k: usize| f32::from_le_bytes([rec[k], rec[k + 1], rec[k + 2], rec[k + 3]]);
            let p = Point3::new(f(0) as f64, f(4) as f64, f(8) as f64);
            let at = self.offset + (i * RECORD) as u64;
            chunk.push(p, &self.ctx, || Location::Byte(at))?;
        }
        self.offset += n as u64;
        Ok(n > 0)
    }

    fn scans(&self) -> &[ScanInfo] {
        &self.scans
    }

    fn details(&self) -> Details {
        vec![
            ("record_bytes".to_owned(), RECORD.to_string()),
            ("fields".to_owned(), "x y z reflectance (float32 LE)".to_owned()),
        ]
    }
}

#[cfg(test)]
mod tests {
    use std::io::Cursor;

    use proptest::prelude::*;

    use crate::{Chunk, Format, ReadOptions, Reader};

    fn record(x: f32, y: f32, z: f32) -> Vec<u8> {
        [x, y, z, 0.5].iter().flat_map(|v| v.to_le_bytes()).collect()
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
