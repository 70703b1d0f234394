//! ASPRS LAS and LAZ through the `las` crate (feature `laz`).
//!
//! Coordinates come out as `raw * scale + offset`, in the FILE's units: LAS files carry
//! their unit only inside the CRS records (GeoTIFF key 3076 or a WKT `UNIT[...]`), which
//! many files lack (`simple.las` here has none, though it is the same survey as
//! `autzen_trim.las`, which says US feet). Converting some files and not others would
//! mix units silently, so none is converted; the unit found is reported in the
//! details (`units`) for the user to act on.
//!
//! `las` needs `Read + Seek`: a stream (stdin) is buffered in memory first.

use std::io::{BufReader, Cursor, Read, Seek, SeekFrom};

use rmap_geom::Point3;
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};

use crate::reader::{Backend, Chunk, Ctx, Details, Input, ScanInfo};
use crate::{Location, Result};

/// Readers `las` accepts, boxed: a file or an in-memory copy of a stream.
trait Source: Read + Seek + Send + Sync {}
impl<T: Read + Seek + Send + Sync> Source for T {}

/// How many decoded chunks may wait between the decoding thread and the reader.
const QUEUE: usize = 2;

/// The LAS backend. `las::Reader` is not `Send`, and LAZ decoding is CPU work: the
/// reader lives on a decoding thread of its own that hands over chunks through a
/// bounded queue (so memory stays at a few chunks), in file order.
pub(crate) struct LasBackend {
    ctx: Ctx,
    queue: Receiver<Result<Vec<Point3>>>,
    pending: Vec<Point3>,
    taken: usize,
    done: bool,
    scans: Vec<ScanInfo>,
    details: Details,
}

impl LasBackend {
    pub(crate) fn open(input: Input, ctx: Ctx, chunk_size: usize) -> Result<LasBackend> {
        let mut source: Box<dyn Source> = match input {
            Input::Path(p) => {
                Box::new(BufReader::with_capacity(1 << 20, crate::reader::open(&p, &ctx)?))
            }
            Input::Stream(mut s) => {
                let mut bytes = Vec::new();
                s.read_to_end(&mut bytes).map_err(|e| ctx.io(e))?;
                Box::new(Cursor::new(bytes))
            }
        };
        let len = source.seek(SeekFrom::End(0)).map_err(|e| ctx.io(e))?;
        source.seek(SeekFrom::Start(0)).map_err(|e| ctx.io(e))?;
        if len == 0 {
            return Err(ctx.invalid(Location::Byte(0), "empty file"));
        }
        let raw = las::raw::Header::read_from(&mut source)
            .map_err(|e| las_error(&ctx, e, Location::Byte(0)))?;
        source.seek(SeekFrom::Start(0)).map_err(|e| ctx.io(e))?;
        let record = u64::from(raw.point_data_record_length);
        let start = u64::from(raw.offset_to_point_data);
        let (header_tx, header_rx) = sync_channel::<Result<(u64, bool, Details)>>(1);
        let (tx, queue) = sync_channel(QUEUE);
        let worker_ctx = ctx.clone();
        std::thread::Builder::new()
            .name("rmap-las".to_owned())
            .spawn(move || {
                decode(source, worker_ctx, chunk_size.max(1) as u64, start, record, header_tx, tx)
            })
            .map_err(|e| ctx.io(e))?;
        let (total, compressed, details) = header_rx
            .recv()
            .map_err(|_| ctx.invalid(Location::Byte(0), "the LAS decoding thread stopped"))??;
        if !compressed {
            // A header promising more records than the file holds: say so before reading.
            let end = start.saturating_add(total.saturating_mul(record));
            if end > len {
                let whole = len.saturating_sub(start) / record.max(1);
                return Err(ctx.invalid(
                    Location::Byte(len),
                    format!(
                        "truncated: the header declares {total} points of {record} bytes from byte {start}, \
                         the file ends after {whole} of them"
                    ),
                ));
            }
        }
        let scans = vec![ScanInfo {
            index: 0,
            name: ctx.name.clone(),
            origin: Point3::origin(),
            pose: None,
        }];
        Ok(LasBackend { ctx, queue, pending: Vec::new(), taken: 0, done: false, scans, details })
    }
}

/// The decoding thread: open the reader, report the header, then send chunks until the
/// points run out, an error occurs, or the backend is dropped (the send fails).
fn decode(
    source: Box<dyn Source>,
    ctx: Ctx,
    chunk: u64,
    start: u64,
    record: u64,
    header_tx: SyncSender<Result<(u64, bool, Details)>>,
    tx: SyncSender<Result<Vec<Point3>>>,
) {
    let mut reader = match las::Reader::new(source) {
        Ok(r) => r,
        Err(e) => {
            let _ = header_tx.send(Err(las_error(&ctx, e, Location::Byte(0))));
            return;
        }
    };
    let header = reader.header();
    let total = header.number_of_points();
    let format = *header.point_format();
    let t = header.transforms();
    let version = header.version();
    let details = vec![
        ("las_version".to_owned(), format!("{}.{}", version.major, version.minor)),
        (
            "point_format".to_owned(),
            format!(
                "{}{}",
                format.to_u8().map(|f| f.to_string()).unwrap_or_else(|_| "?".to_owned()),
                if format.is_compressed { " (laz)" } else { "" }
            ),
        ),
        ("points_declared".to_owned(), total.to_string()),
        ("scale".to_owned(), format!("{} {} {}", t.x.scale, t.y.scale, t.z.scale)),
        ("offset".to_owned(), format!("{} {} {}", t.x.offset, t.y.offset, t.z.offset)),
        ("units".to_owned(), units(header)),
        ("system".to_owned(), header.system_identifier().trim().to_owned()),
        ("software".to_owned(), header.generating_software().trim().to_owned()),
    ];
    let mut data = las::PointDataBuilder::new().for_header(header).build();
    if header_tx.send(Ok((total, format.is_compressed, details))).is_err() {
        return;
    }
    let chunk = crate::binio::records_per_read(chunk, record as usize);
    let mut index = 0u64;
    while index < total {
        let n = chunk.min(total - index);
        let at = Location::Byte(start + index * record);
        let batch = match reader.fill_points(n, &mut data) {
            Ok(0) => Err(ctx.invalid(at, format!("truncated: no point {index} of {total}"))),
            Ok(got) => {
                index += got;
                Ok(data
                    .x()
                    .zip(data.y())
                    .zip(data.z())
                    .map(|((x, y), z)| Point3::new(x, y, z))
                    .collect())
            }
            Err(e) => Err(las_error(&ctx, e, at)),
        };
        let failed = batch.is_err();
        if tx.send(batch).is_err() || failed {
            return;
        }
    }
}
/// Map a `las` error; an early end of the data is a truncation at `at`.
fn las_error(ctx: &Ctx, e: las::Error, at: Location) -> crate::Error {
    let msg = match &e {
        las::Error::Io(io) if io.kind() == std::io::ErrorKind::UnexpectedEof => {
            format!("truncated: the input ends early ({e})")
        }
        _ => format!("bad LAS/LAZ data: {e}"),
    };
    ctx.invalid(at, msg)
}

/// The horizontal unit the CRS records name, or why it is unknown. Never converted.
fn units(header: &las::Header) -> String {
    const NOTE: &str = "coordinates kept in file units";
    if let Ok(Some(geotiff)) = header.get_geotiff_crs() {
        // ProjLinearUnitsGeoKey (3076), EPSG unit codes.
        if let Some(e) = geotiff.entries.iter().find(|e| e.id == 3076) {
            let code = match &e.data {
                las::crs::GeoTiffData::U16(v) => Some(*v),
                _ => None,
            };
            let unit = match code {
                Some(9001) => "metre (EPSG 9001)",
                Some(9002) => "foot, 0.3048 m (EPSG 9002)",
                Some(9003) => "US survey foot, 0.3048006 m (EPSG 9003)",
                _ => "unrecognised GeoTIFF linear unit",
            };
            return format!("{unit}; {NOTE}");
        }
    }
    if let Some(wkt) = header.get_wkt_crs_bytes() {
        let wkt = String::from_utf8_lossy(wkt);
        // The projected CRS's own UNIT is the last one at the top level: take the last.
        if let Some(pos) = wkt.rfind("UNIT[") {
            let unit: String = wkt[pos + 5..].chars().take_while(|&c| c != ']').collect();
            return format!("{unit} (WKT); {NOTE}");
        }
    }
    format!("unknown (no CRS records); {NOTE}")
}

impl Backend for LasBackend {
    fn read_chunk(&mut self, chunk: &mut Chunk, max: usize) -> Result<bool> {
        chunk.scan = 0;
        if self.taken == self.pending.len() {
            if self.done {
                return Ok(false);
            }
            match self.queue.recv() {
                Ok(batch) => {
                    self.pending = batch?;
                    self.taken = 0;
                }
                // The thread hung up: every point has been sent.
                Err(_) => {
                    self.done = true;
                    return Ok(false);
                }
            }
        }
        let n =
            (self.pending.len() - self.taken).min(max.saturating_sub(chunk.points.len()).max(1));
        chunk.points.reserve(n);
        for &p in &self.pending[self.taken..self.taken + n] {
            chunk.push(p, &self.ctx, || Location::None)?;
        }
        self.taken += n;
        Ok(true)
    }

    fn scans(&self) -> &[ScanInfo] {
        &self.scans
    }

    fn details(&self) -> Details {
        self.details.clone()
    }
}
