//! ASPRS LAS and LAZ through the `las` crate (feature `laz`).
//!
//! Coordinates are `raw * scale + offset` in the file's unit, which LAS names only inside
//! its CRS records (GeoTIFF ProjLinearUnitsGeoKey 3076 / VerticalUnitsGeoKey 4099, or a
//! WKT `UNIT[name, metres]`). A file in feet is converted to metres (a warning says so;
//! [`ReadOptions::keep_units`] keeps the file's unit), since everything downstream (cell
//! sizes, volumes, ray lengths) is in metres. A file that names no unit (`simple.las`
//! here, though it is a cut of the same survey as `autzen_trim.las`, in feet) is taken as
//! metres, with a warning. The choice is in the details (`units`, `coordinates`).
//!
//! `las` needs `Read + Seek`: a stream (stdin) is copied to a temporary file first
//! (`.rmap-tmp-*` in the system's temp folder, removed when done), never to memory.

use std::io::{BufReader, Read, Seek, SeekFrom};

use rmap_geom::Point3;
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};

use crate::reader::{Backend, Chunk, Ctx, Details, Input, ScanInfo};
use crate::{Location, ReadOptions, Result};

/// Readers `las` accepts, boxed: a file, or a temporary copy of a stream.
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
    /// Points handed out before `pending` (for the index of a rejected point).
    before: u64,
    /// Byte offset of point 0 and the record size (uncompressed), for error locations.
    start: u64,
    record: u64,
    compressed: bool,
    done: bool,
    scans: Vec<ScanInfo>,
    details: Details,
}

impl LasBackend {
    pub(crate) fn open(input: Input, ctx: Ctx, opts: &ReadOptions) -> Result<LasBackend> {
        let chunk_size = opts.chunk_size;
        // `las` needs `Seek`: a stream goes to a temporary file first (bounded memory).
        let mut source: Box<dyn Source> =
            Box::new(BufReader::with_capacity(1 << 20, input.into_file(&ctx)?));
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
        if raw.point_data_record_format & 0x80 != 0 {
            check_laz_chunk_table(&mut source, start, len, &ctx)?;
        }
        // The point records end where the extended VLRs start (LAS 1.3+), else at the end.
        let data_end = raw
            .evlr
            .as_ref()
            .map(|e| e.start_of_first_evlr)
            .filter(|&e| e >= start && e <= len)
            .unwrap_or(len);
        let (header_tx, header_rx) = sync_channel::<Result<Opened>>(1);
        let (tx, queue) = sync_channel(QUEUE);
        let worker_ctx = ctx.clone();
        let keep_units = opts.keep_units;
        std::thread::Builder::new()
            .name("rmap-las".to_owned())
            .spawn(move || {
                decode(
                    source,
                    worker_ctx,
                    chunk_size.max(1) as u64,
                    start,
                    record,
                    keep_units,
                    header_tx,
                    tx,
                )
            })
            .map_err(|e| ctx.io(e))?;
        let opened = header_rx
            .recv()
            .map_err(|_| ctx.invalid(Location::Byte(0), "the LAS decoding thread stopped"))??;
        let total = opened.total;
        if !opened.compressed {
            let whole = data_end.saturating_sub(start) / record.max(1);
            // A header promising more records than the file holds: say so before reading.
            let end = start.saturating_add(total.saturating_mul(record));
            if end > len {
                return Err(ctx.invalid(
                    Location::Byte(len),
                    format!(
                        "truncated: the header declares {total} points of {record} bytes from byte {start}, \
                         the file ends after {whole} of them"
                    ),
                ));
            }
            // Fewer declared than held: the rest would be dropped without a word.
            if whole > total {
                let msg = format!(
                    "the header declares {total} points but the file holds {whole} records of {record} bytes; \
                     reading the {total} declared"
                );
                if ctx.strict {
                    return Err(ctx.invalid(
                        Location::Byte(start + total * record),
                        format!("{msg} (--strict)"),
                    ));
                }
                ctx.warn(msg);
            }
        }
        if let Some(note) = &opened.unit_note {
            ctx.warn(note);
        }
        let scans = vec![ScanInfo::unknown_origin(&ctx.name)];
        Ok(LasBackend {
            ctx,
            queue,
            pending: Vec::new(),
            taken: 0,
            before: 0,
            start,
            record,
            compressed: opened.compressed,
            done: false,
            scans,
            details: opened.details,
        })
    }
}

/// What the decoding thread reports once the header is read.
struct Opened {
    total: u64,
    compressed: bool,
    details: Details,
    /// The one line to say about units (converted, or none named).
    unit_note: Option<String>,
}

/// The decoding thread: open the reader, report the header, then send chunks until the
/// points run out, an error occurs, or the backend is dropped (the send fails).
#[allow(clippy::too_many_arguments)]
fn decode(
    source: Box<dyn Source>,
    ctx: Ctx,
    chunk: u64,
    start: u64,
    record: u64,
    keep_units: bool,
    header_tx: SyncSender<Result<Opened>>,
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
    let unit = units(header);
    let (scale, coordinates, unit_note) = match (unit.to_metres, keep_units) {
        (Some(f), false) if f != [1.0, 1.0] => (
            f,
            "m (converted from the file's unit)",
            Some(format!(
                "coordinates in {}: converted to metres (--keep-units keeps the file's unit)",
                unit.text
            )),
        ),
        (Some(_), _) => ([1.0, 1.0], "file unit", None),
        (None, true) => ([1.0, 1.0], "file unit", None),
        (None, false) => (
            [1.0, 1.0],
            "m (taken as metres)",
            Some(format!("{}: coordinates taken as metres", unit.note)),
        ),
    };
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
        ("units".to_owned(), unit.text.clone()),
        ("coordinates".to_owned(), coordinates.to_owned()),
        ("system".to_owned(), header.system_identifier().trim().to_owned()),
        ("software".to_owned(), header.generating_software().trim().to_owned()),
    ];
    let mut data = las::PointDataBuilder::new().for_header(header).build();
    let opened = Opened { total, compressed: format.is_compressed, details, unit_note };
    if header_tx.send(Ok(opened)).is_err() {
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
                    .map(|((x, y), z)| Point3::new(x * scale[0], y * scale[0], z * scale[1]))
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
/// Refuse a LAZ chunk table that declares more chunks than the file has bytes, before the
/// `laz` crate sees it: laz 0.13 (`ChunkTable::read`) reserves 16 bytes per declared chunk up
/// front, so a lying count of ~4 billion aborted the process on a 64 GB allocation (found by
/// fuzzing). Every chunk takes at least one byte, so such a count is always a lie.
///
/// Where laz looks: the `i64` at the start of the point data gives the table's offset; when
/// it does not point past there (a writer that could not seek back), the file's last 8 bytes
/// do. The table starts with a `u32` version, then the `u32` chunk count.
fn check_laz_chunk_table(source: &mut dyn Source, start: u64, len: u64, ctx: &Ctx) -> Result<()> {
    let mut read_at = |at: u64, buf: &mut [u8]| -> Result<bool> {
        if at.saturating_add(buf.len() as u64) > len {
            return Ok(false);
        }
        source.seek(SeekFrom::Start(at)).map_err(|e| ctx.io(e))?;
        source.read_exact(buf).map_err(|e| ctx.io(e))?;
        Ok(true)
    };
    let mut b8 = [0u8; 8];
    if !read_at(start, &mut b8)? {
        return Ok(()); // laz reports the truncation itself
    }
    let mut table = i64::from_le_bytes(b8);
    if table <= start as i64 {
        if len < 8 || !read_at(len - 8, &mut b8)? {
            return Ok(());
        }
        table = i64::from_le_bytes(b8);
    }
    let Ok(table) = u64::try_from(table) else { return Ok(()) };
    if read_at(table.saturating_add(4), &mut b8[..4])? {
        let count = u32::from_le_bytes([b8[0], b8[1], b8[2], b8[3]]);
        if u64::from(count) > len {
            return Err(ctx.invalid(
                Location::Byte(table + 4),
                format!(
                    "the LAZ chunk table declares {count} chunks, more than the file's {len} bytes"
                ),
            ));
        }
    }
    source.seek(SeekFrom::Start(0)).map_err(|e| ctx.io(e))?;
    Ok(())
}

fn las_error(ctx: &Ctx, e: las::Error, at: Location) -> crate::Error {
    let msg = match &e {
        las::Error::Io(io) if io.kind() == std::io::ErrorKind::UnexpectedEof => {
            format!("truncated: the input ends early ({e})")
        }
        _ => format!("bad LAS/LAZ data: {e}"),
    };
    ctx.invalid(at, msg)
}

/// The unit a file's CRS records name.
struct Unit {
    /// What was found, e.g. `foot, 0.3048 m (EPSG 9002, GeoTIFF)`.
    text: String,
    /// Why the unit is unknown, for the warning.
    note: &'static str,
    /// Metres per unit, horizontal and vertical; `None` when no unit is named (or one
    /// that is not recognised).
    to_metres: Option<[f64; 2]>,
}

/// Metres per unit of an EPSG linear unit code.
fn epsg_unit(code: u16) -> Option<(f64, &'static str)> {
    match code {
        9001 => Some((1.0, "metre")),
        9002 => Some((0.3048, "foot")),
        9003 => Some((1200.0 / 3937.0, "US survey foot")),
        _ => None,
    }
}

/// The unit the CRS records name (GeoTIFF keys first, then WKT).
fn units(header: &las::Header) -> Unit {
    if let Ok(Some(geotiff)) = header.get_geotiff_crs() {
        let key = |id: u16| {
            geotiff.entries.iter().find(|e| e.id == id).and_then(|e| match &e.data {
                las::crs::GeoTiffData::U16(v) => Some(*v),
                _ => None,
            })
        };
        // ProjLinearUnitsGeoKey (3076); VerticalUnitsGeoKey (4099), else the same.
        if let Some(code) = key(3076) {
            let Some((h, name)) = epsg_unit(code) else {
                return Unit {
                    text: format!("unrecognised GeoTIFF linear unit code {code}"),
                    note: "the GeoTIFF unit code is not one rmap knows (metre 9001, foot 9002, US survey foot 9003)",
                    to_metres: None,
                };
            };
            let v = key(4099).and_then(epsg_unit).map_or(h, |(v, _)| v);
            return Unit {
                text: format!("{name}, {h} m (EPSG {code}, GeoTIFF)"),
                note: "",
                to_metres: Some([h, v]),
            };
        }
    }
    if let Some(wkt) = header.get_wkt_crs_bytes() {
        let wkt = String::from_utf8_lossy(wkt);
        // A compound CRS ends with its vertical CRS; the projected CRS's own UNIT is the
        // last one before it.
        let vert = wkt.find("VERT_CS").or_else(|| wkt.find("VERTCRS"));
        let (horizontal, vertical) = match vert {
            Some(v) => (&wkt[..v], Some(&wkt[v..])),
            None => (&wkt[..], None),
        };
        if let Some((name, h)) = wkt_unit(horizontal) {
            let v = vertical.and_then(wkt_unit).map_or(h, |(_, v)| v);
            return Unit {
                text: format!("{name}, {h} m (WKT)"),
                note: "",
                to_metres: Some([h, v]),
            };
        }
    }
    Unit {
        text: "unknown (no CRS records name a unit)".to_owned(),
        note: "the file names no unit (no GeoTIFF or WKT CRS record)",
        to_metres: None,
    }
}

/// The last `UNIT["name", metres]` (or `LENGTHUNIT`) of a WKT text.
fn wkt_unit(wkt: &str) -> Option<(String, f64)> {
    let pos = wkt.rfind("UNIT[")?;
    let body: String = wkt[pos + 5..].chars().take_while(|&c| c != ']').collect();
    let mut parts = body.split(',');
    let name = parts.next()?.trim().trim_matches('"').to_owned();
    let factor: f64 = parts.next()?.trim().parse().ok()?;
    (factor.is_finite() && factor > 0.0).then_some((name, factor))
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
                    self.before += self.pending.len() as u64;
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
        for (i, &p) in self.pending[self.taken..self.taken + n].iter().enumerate() {
            let index = self.before + (self.taken + i) as u64;
            let (start, record, compressed) = (self.start, self.record, self.compressed);
            let finite = p.x.is_finite() && p.y.is_finite() && p.z.is_finite();
            if !finite && self.ctx.strict {
                let at = if compressed {
                    Location::None
                } else {
                    Location::Byte(start + index * record)
                };
                return Err(self.ctx.invalid(
                    at,
                    format!("point record {index}: non-finite coordinate (NaN or Inf) rejected by --strict"),
                ));
            }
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
