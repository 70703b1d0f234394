//! Stanford PLY: ascii, binary_little_endian, binary_big_endian.
//!
//! The header is parsed by `ply-rs-bw`; the vertex records are read here, in chunks,
//! straight into points. `ply-rs-bw` can only hand out whole elements (`read_payload`
//! builds a `Vec` of hash-map elements for the entire file), which is neither bounded
//! in memory nor fast; since the header fixes every record's layout, reading the
//! records directly is a few lines. Elements before `vertex` are skipped on open, the
//! ones after it (faces, range_grid...) at the end, so a file cut short anywhere is
//! reported as truncated.
//!
//! The sensor origin: PLY has no field for it. rmap reads (and `rmap simulate` writes)
//! a header line `comment sensor_origin X Y Z` (world frame, metres); `comment origin X Y
//! Z` (what rmap simulate wrote before) is read too. Without one the origin is unknown.

use std::io::BufRead;

use ply_rs_bw::parser::{Parser, Reader as PlyReader};
use ply_rs_bw::ply::{DefaultElement, ElementDef, Encoding, PropertyType, ScalarType};
use rmap_geom::Point3;

use crate::binio::{self, HeaderText, Scalar};
use crate::reader::{Backend, Chunk, Ctx, Details, Input, ScanInfo};
use crate::text::{Line, LineParser, Lines, fields};
use crate::{Location, Result};

/// The property types PLY defines (both spellings), for naming an unknown one.
const KNOWN_TYPES: [&str; 16] = [
    "char", "uchar", "short", "ushort", "int", "uint", "float", "double", "int8", "uint8", "int16",
    "uint16", "int32", "uint32", "float32", "float64",
];

fn scalar(t: &ScalarType) -> Scalar {
    match t {
        ScalarType::Char => Scalar::I8,
        ScalarType::UChar => Scalar::U8,
        ScalarType::Short => Scalar::I16,
        ScalarType::UShort => Scalar::U16,
        ScalarType::Int => Scalar::I32,
        ScalarType::UInt => Scalar::U32,
        ScalarType::Float => Scalar::F32,
        ScalarType::Double => Scalar::F64,
    }
}

fn type_name(t: &PropertyType) -> String {
    let s = |t: &ScalarType| match t {
        ScalarType::Char => "char",
        ScalarType::UChar => "uchar",
        ScalarType::Short => "short",
        ScalarType::UShort => "ushort",
        ScalarType::Int => "int",
        ScalarType::UInt => "uint",
        ScalarType::Float => "float",
        ScalarType::Double => "double",
    };
    match t {
        PropertyType::Scalar(t) => s(t).to_owned(),
        PropertyType::List(i, t) => format!("list {} {}", s(i), s(t)),
    }
}

/// One property of an element, as the record reader needs it.
#[derive(Debug, Clone, Copy)]
enum Prop {
    Scalar(Scalar),
    /// A list: the count's type, then the items' type.
    List(Scalar, Scalar),
}

/// How to read one element's records.
#[derive(Debug, Clone)]
struct Layout {
    name: String,
    count: u64,
    props: Vec<Prop>,
    /// The byte size of a record when it has no list (the fast path).
    fixed: Option<usize>,
    /// Property index of x, y, z (vertex only).
    xyz: [usize; 3],
}

impl Layout {
    fn new(def: &ElementDef) -> Layout {
        let props: Vec<Prop> = def
            .properties
            .values()
            .map(|p| match &p.data_type {
                PropertyType::Scalar(t) => Prop::Scalar(scalar(t)),
                PropertyType::List(i, t) => Prop::List(scalar(i), scalar(t)),
            })
            .collect();
        let fixed = props
            .iter()
            .map(|p| match p {
                Prop::Scalar(s) => Some(s.size()),
                Prop::List(..) => None,
            })
            .sum();
        Layout { name: def.name.clone(), count: def.count as u64, props, fixed, xyz: [0, 1, 2] }
    }

    /// Byte offsets of x, y, z in a fixed-size record, with their types.
    fn fixed_xyz(&self) -> Option<[(usize, Scalar); 3]> {
        self.fixed?;
        let mut offsets = Vec::with_capacity(self.props.len());
        let mut at = 0;
        for p in &self.props {
            let Prop::Scalar(s) = p else { return None };
            offsets.push((at, *s));
            at += s.size();
        }
        Some(self.xyz.map(|i| offsets.get(i).copied().unwrap_or((0, Scalar::U8))))
    }
}

/// The PLY backend: one scan, the `vertex` element's x, y, z.
pub(crate) struct PlyBackend {
    ctx: Ctx,
    read: Box<dyn BufRead + Send>,
    encoding: Encoding,
    vertex: Layout,
    /// Elements after `vertex`, skipped once the vertices are read.
    after: Vec<Layout>,
    /// The header's last element: what any data after the end would be more of.
    last: Layout,
    /// Vertices read so far.
    index: u64,
    /// Byte offset of the stream position (binary) and line reader (ascii).
    offset: u64,
    lines: Option<Lines>,
    buf: Vec<u8>,
    scans: Vec<ScanInfo>,
    details: Details,
    done: bool,
}

impl PlyBackend {
    pub(crate) fn open(input: Input, ctx: Ctx) -> Result<PlyBackend> {
        let mut read = input.into_read(&ctx)?;
        let text = binio::read_header(&mut read, &ctx, "PLY", |l| l == "end_header")?;
        if text.line(1).as_deref().map(str::trim) != Some("ply") {
            return Err(
                ctx.invalid(Location::Line(1), "not a PLY file (the first line is not \"ply\")")
            );
        }
        let header = parse_header(&text, &ctx)?;
        let Some(vpos) = header.elements.get_index_of("vertex") else {
            return Err(ctx.invalid(Location::None, "PLY header declares no \"vertex\" element"));
        };
        let layouts: Vec<Layout> = header.elements.values().map(Layout::new).collect();
        let mut vertex = layouts[vpos].clone();
        let vdef = &header.elements[vpos];
        for (k, axis) in ["x", "y", "z"].into_iter().enumerate() {
            let Some(i) = vdef.properties.get_index_of(axis) else {
                return Err(ctx.invalid(
                    Location::None,
                    format!("PLY vertex element has no \"{axis}\" property"),
                ));
            };
            if let Prop::List(..) = vertex.props[i] {
                return Err(ctx.invalid(
                    Location::None,
                    format!("PLY vertex property \"{axis}\" is a list, not a number"),
                ));
            }
            vertex.xyz[k] = i;
        }
        let details = describe(&header, vdef);
        let mut scan = ScanInfo::unknown_origin(&ctx.name);
        if let Some(origin) = sensor_origin(&text, &ctx)? {
            scan.origin = origin;
            scan.origin_known = true;
        }
        let scans = vec![scan];
        let lines = match header.encoding {
            Encoding::Ascii => {
                let mut lines = Lines::new(read);
                lines.line = text.lines;
                read = Box::new(std::io::empty());
                Some(lines)
            }
            _ => None,
        };
        let mut backend = PlyBackend {
            ctx,
            read,
            encoding: header.encoding,
            vertex,
            after: layouts[vpos + 1..].to_vec(),
            last: layouts[layouts.len() - 1].clone(),
            index: 0,
            offset: text.bytes.len() as u64,
            lines,
            buf: Vec::new(),
            scans,
            details,
            done: false,
        };
        for before in &layouts[..vpos] {
            backend.skip_element(before)?;
        }
        Ok(backend)
    }

    /// After the last element: data the header does not declare is a warning naming
    /// both counts (an error under `--strict`), not silently ignored.
    fn check_end(&mut self) -> Result<()> {
        let last = &self.last;
        if let Some(lines) = &mut self.lines {
            let first = lines.line + 1;
            let mut extra = 0u64;
            while let Some(line) = lines.next_line(&self.ctx)? {
                if fields(line).next().is_some() {
                    extra += 1;
                }
            }
            if extra > 0 {
                let msg = format!(
                    "the header declares {} {} records, the file holds {} lines of them ({extra} after the last declared one, ignored)",
                    last.count,
                    last.name,
                    last.count + extra
                );
                self.ctx.lying_header(Location::Line(first), msg)?;
            }
            return Ok(());
        }
        let extra = binio::skip(&mut self.read, u64::MAX).map_err(|e| self.ctx.io(e))?;
        if extra > 0 {
            let msg = match last.fixed {
                Some(size) if extra % size as u64 == 0 => format!(
                    "the header declares {} {} records, the file holds {} ({extra} bytes after the last declared one, ignored)",
                    last.count,
                    last.name,
                    last.count + extra / size as u64
                ),
                _ => format!(
                    "{extra} bytes follow the last of the {} {} records the header declares (ignored)",
                    last.count, last.name
                ),
            };
            self.ctx.lying_header(Location::Byte(self.offset), msg)?;
        }
        Ok(())
    }

    fn big_endian(&self) -> bool {
        self.encoding == Encoding::BinaryBigEndian
    }

    fn truncated_bytes(&self, at: u64, layout: &Layout, index: u64) -> crate::Error {
        self.ctx.invalid(
            Location::Byte(at),
            format!(
                "truncated: the input ends in {} record {index} of the {} the header declares",
                layout.name, layout.count
            ),
        )
    }

    fn truncated_line(&self, layout: &Layout, index: u64) -> crate::Error {
        let line = self.lines.as_ref().map_or(0, |l| l.line);
        self.ctx.invalid(
            Location::Line(line + 1),
            format!(
                "truncated: the input ends after {index} of the {} {} records the header declares",
                layout.count, layout.name
            ),
        )
    }

    /// Read past every record of an element that is not the vertices.
    fn skip_element(&mut self, layout: &Layout) -> Result<()> {
        if let Some(lines) = &mut self.lines {
            let mut seen = 0;
            while seen < layout.count {
                match lines.next_line(&self.ctx)? {
                    None => return Err(self.truncated_line(layout, seen)),
                    Some(l) if fields(l).next().is_none() => {}
                    Some(_) => seen += 1,
                }
            }
            return Ok(());
        }
        if let Some(size) = layout.fixed {
            let want = layout.count.saturating_mul(size as u64);
            let got = binio::skip(&mut self.read, want).map_err(|e| self.ctx.io(e))?;
            if got < want {
                let at = self.offset + got;
                return Err(self.truncated_bytes(at, layout, got / size.max(1) as u64));
            }
            self.offset += got;
            return Ok(());
        }
        for i in 0..layout.count {
            self.read_record_generic(layout, i, None)?;
        }
        Ok(())
    }

    /// Read one binary record property by property (for elements with lists); returns
    /// the vertex coordinates when `xyz` is given.
    fn read_record_generic(
        &mut self,
        layout: &Layout,
        index: u64,
        xyz: Option<[usize; 3]>,
    ) -> Result<[f64; 3]> {
        let big = self.big_endian();
        let mut v = [0.0; 3];
        let mut word = [0u8; 8];
        for (i, p) in layout.props.iter().enumerate() {
            let (count_ty, item_ty) = match *p {
                Prop::Scalar(s) => (None, s),
                Prop::List(c, t) => (Some(c), t),
            };
            let items = match count_ty {
                None => 1,
                Some(c) => {
                    let n = c.size();
                    let got = binio::read_full(&mut self.read, &mut word[..n])
                        .map_err(|e| self.ctx.io(e))?;
                    if got < n {
                        return Err(self.truncated_bytes(self.offset + got as u64, layout, index));
                    }
                    let at = self.offset;
                    self.offset += n as u64;
                    c.decode_count(&word[..n], big).ok_or_else(|| {
                        self.ctx.invalid(
                            Location::Byte(at),
                            format!("bad list length in {} record {index}", layout.name),
                        )
                    })?
                }
            };
            if count_ty.is_none() && xyz.is_some_and(|a| a.contains(&i)) {
                let n = item_ty.size();
                let got =
                    binio::read_full(&mut self.read, &mut word[..n]).map_err(|e| self.ctx.io(e))?;
                if got < n {
                    return Err(self.truncated_bytes(self.offset + got as u64, layout, index));
                }
                self.offset += n as u64;
                let value = item_ty.decode(&word[..n], big);
                for (k, &axis) in xyz.iter().flatten().enumerate() {
                    if axis == i {
                        v[k] = value;
                    }
                }
            } else {
                let want = items.saturating_mul(item_ty.size() as u64);
                let got = binio::skip(&mut self.read, want).map_err(|e| self.ctx.io(e))?;
                if got < want {
                    return Err(self.truncated_bytes(self.offset + got, layout, index));
                }
                self.offset += got;
            }
        }
        Ok(v)
    }

    fn read_binary(&mut self, chunk: &mut Chunk, n: u64) -> Result<()> {
        let big = self.big_endian();
        let vertex = self.vertex.clone();
        let Some(xyz) = vertex.fixed_xyz() else {
            for _ in 0..n {
                let i = self.index;
                let at = self.offset;
                let [x, y, z] = self.read_record_generic(&vertex, i, Some(vertex.xyz))?;
                self.index += 1;
                chunk.push(Point3::new(x, y, z), &self.ctx, || Location::Byte(at))?;
            }
            return Ok(());
        };
        let size = vertex.fixed.unwrap_or(0).max(1);
        let n = binio::records_per_read(n, size);
        self.buf.resize(n as usize * size, 0);
        let got = binio::read_full(&mut self.read, &mut self.buf).map_err(|e| self.ctx.io(e))?;
        let whole = got / size;
        chunk.points.reserve(whole);
        for (i, rec) in self.buf[..whole * size].chunks_exact(size).enumerate() {
            let [(ox, tx), (oy, ty), (oz, tz)] = xyz;
            let p = Point3::new(
                tx.decode(rec.get(ox..).unwrap_or_default(), big),
                ty.decode(rec.get(oy..).unwrap_or_default(), big),
                tz.decode(rec.get(oz..).unwrap_or_default(), big),
            );
            let at = self.offset + (i * size) as u64;
            chunk.push(p, &self.ctx, || Location::Byte(at))?;
        }
        if got < self.buf.len() {
            let index = self.index + whole as u64;
            return Err(self.truncated_bytes(self.offset + got as u64, &vertex, index));
        }
        self.offset += got as u64;
        self.index += n;
        Ok(())
    }

    fn read_ascii(&mut self, chunk: &mut Chunk, n: u64) -> Result<()> {
        let Some(lines) = &mut self.lines else { return Ok(()) };
        let vertex = &self.vertex;
        // Without lists, x, y, z sit in fixed columns; with lists, walk the fields.
        let parser = vertex.fixed.map(|_| LineParser::with_columns(vertex.xyz));
        let leading = parser.is_some() && vertex.xyz == [0, 1, 2];
        let mut read = 0;
        while read < n {
            let at = lines.line + 1;
            let Some(line) = lines.next_line(&self.ctx)? else {
                return Err(self.ctx.invalid(
                    Location::Line(at),
                    format!(
                        "truncated: the input ends after {} of the {} vertex records the header declares",
                        self.index, vertex.count
                    ),
                ));
            };
            let parsed = match &parser {
                _ if leading => parse_leading_xyz(line),
                Some(p) => p.parse(line),
                None => parse_ascii_with_lists(line, vertex),
            };
            match parsed {
                Line::Blank => continue,
                Line::Point(p) => chunk.push(p, &self.ctx, || Location::Line(at))?,
                Line::Bad(why) => {
                    return Err(self
                        .ctx
                        .invalid(Location::Line(at), format!("vertex {}: {why}", self.index)));
                }
            }
            read += 1;
            self.index += 1;
        }
        Ok(())
    }
}

/// The sensor origin a header states in `comment sensor_origin X Y Z` (or `comment origin
/// X Y Z`); a malformed one is an error naming its line, not a silent `(0,0,0)`.
fn sensor_origin(text: &HeaderText, ctx: &Ctx) -> Result<Option<Point3>> {
    for n in 1..=text.lines {
        let Some(line) = text.line(n) else { break };
        let mut words = line.split_whitespace();
        if words.next() != Some("comment") {
            continue;
        }
        let Some(key) = words.next().filter(|k| matches!(*k, "sensor_origin" | "origin")) else {
            continue;
        };
        let v: Vec<f64> = words.map_while(|w| w.parse::<f64>().ok()).collect();
        if v.len() != 3 || v.iter().any(|x| !x.is_finite()) {
            return Err(ctx.invalid(
                Location::Line(n),
                format!("\"comment {key}\" needs three finite numbers X Y Z, got \"{line}\""),
            ));
        }
        return Ok(Some(Point3::new(v[0], v[1], v[2])));
    }
    Ok(None)
}

/// Parse a line whose first three numbers are x, y, z: one pass with fast-float2,
/// about twice as fast as splitting then std-parsing (the common PLY/PCD layout).
#[inline]
pub(crate) fn parse_leading_xyz(line: &[u8]) -> Line {
    match crate::uos::leading_numbers::<3>(line) {
        Ok((v, 3, _)) => Line::Point(Point3::new(v[0], v[1], v[2])),
        Ok((_, 0, _)) => Line::Blank,
        Ok(_) => Line::Bad("fewer than three coordinates"),
        Err(why) => Line::Bad(why),
    }
}

/// Parse an ascii vertex line whose properties include lists.
fn parse_ascii_with_lists(line: &[u8], vertex: &Layout) -> Line {
    let mut f = fields(line);
    let mut v = [0.0; 3];
    let mut any = false;
    for (i, p) in vertex.props.iter().enumerate() {
        let items = match p {
            Prop::Scalar(_) => 1,
            Prop::List(..) => {
                let Some(n) =
                    f.next().and_then(|c| std::str::from_utf8(c).ok()?.parse::<u64>().ok())
                else {
                    return if any {
                        Line::Bad("a list length is missing or not a count")
                    } else {
                        Line::Blank
                    };
                };
                any = true;
                for _ in 0..n {
                    if f.next().is_none() {
                        return Line::Bad("fewer values than the header declares");
                    }
                }
                continue;
            }
        };
        for _ in 0..items {
            let Some(field) = f.next() else {
                return if any {
                    Line::Bad("fewer values than the header declares")
                } else {
                    Line::Blank
                };
            };
            any = true;
            if let Some(k) = vertex.xyz.iter().position(|&a| a == i) {
                match std::str::from_utf8(field).ok().and_then(|s| s.parse::<f64>().ok()) {
                    Some(x) => v[k] = x,
                    None => return Line::Bad("a coordinate is not a number"),
                }
            }
        }
    }
    Line::Point(Point3::new(v[0], v[1], v[2]))
}

/// Parse the header text with `ply-rs-bw`, naming an unknown property type when that
/// is what it stumbled on.
fn parse_header(text: &HeaderText, ctx: &Ctx) -> Result<ply_rs_bw::ply::Header> {
    let parser = Parser::<DefaultElement>::new();
    let mut reader = PlyReader::new(&text.bytes[..]);
    parser.read_header(&mut reader).map_err(|e| {
        let line = e.line().map(|l| l as u64);
        let at = line.map_or(Location::None, Location::Line);
        let content = line.and_then(|l| text.line(l)).unwrap_or_default();
        let words: Vec<&str> = content.split_whitespace().collect();
        if words.first() == Some(&"property") {
            let types: &[&str] = if words.get(1) == Some(&"list") {
                words.get(2..4).unwrap_or_default()
            } else {
                words.get(1..2).unwrap_or_default()
            };
            if let Some(bad) = types.iter().find(|t| !KNOWN_TYPES.contains(t)) {
                return ctx.invalid(
                    at,
                    format!("unknown PLY property type \"{bad}\" (in \"{content}\")"),
                );
            }
        }
        let first = e.to_string();
        let first = first.lines().next().unwrap_or_default();
        ctx.invalid(at, format!("bad PLY header line \"{content}\" ({first})"))
    })
}

fn describe(header: &ply_rs_bw::ply::Header, vertex: &ElementDef) -> Details {
    let encoding = match header.encoding {
        Encoding::Ascii => "ascii",
        Encoding::BinaryLittleEndian => "binary_little_endian",
        Encoding::BinaryBigEndian => "binary_big_endian",
    };
    let props: Vec<String> = vertex
        .properties
        .values()
        .map(|p| format!("{}:{}", p.name, type_name(&p.data_type)))
        .collect();
    let elements: Vec<String> =
        header.elements.values().map(|e| format!("{} {}", e.name, e.count)).collect();
    vec![
        (
            "ply_format".to_owned(),
            format!("{encoding} {}.{}", header.version.major, header.version.minor),
        ),
        ("vertex_count".to_owned(), vertex.count.to_string()),
        ("vertex_properties".to_owned(), props.join(" ")),
        ("elements".to_owned(), elements.join(", ")),
    ]
}

impl Backend for PlyBackend {
    fn read_chunk(&mut self, chunk: &mut Chunk, max: usize) -> Result<bool> {
        chunk.scan = 0;
        if self.done {
            return Ok(false);
        }
        let left = self.vertex.count - self.index;
        if left == 0 {
            self.done = true;
            for layout in std::mem::take(&mut self.after) {
                self.skip_element(&layout)?;
            }
            self.check_end()?;
            return Ok(false);
        }
        let room = max.saturating_sub(chunk.points.len()).max(1) as u64;
        let n = left.min(room);
        match self.encoding {
            Encoding::Ascii => self.read_ascii(chunk, n)?,
            _ => self.read_binary(chunk, n)?,
        }
        Ok(true)
    }

    fn scans(&self) -> &[ScanInfo] {
        &self.scans
    }

    fn details(&self) -> Details {
        self.details.clone()
    }
}
