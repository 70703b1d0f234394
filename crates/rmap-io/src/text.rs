//! Plain-text point clouds: one point per line, `x y z` first (or the columns a header
//! names), whitespace or comma separated, `#` comments, extra columns ignored.

use std::io::{BufRead, Read};

use rmap_geom::Point3;

use crate::reader::{Backend, Chunk, Ctx, Details, Input, ScanInfo};
use crate::{Location, Result};

/// Splits a text line into numeric fields and picks the x, y, z columns.
#[derive(Debug, Clone)]
pub(crate) struct LineParser {
    /// Column indices of x, y, z.
    cols: [usize; 3],
    /// The highest of `cols` (fields past it are not parsed).
    last: usize,
}

impl Default for LineParser {
    fn default() -> Self {
        LineParser { cols: [0, 1, 2], last: 2 }
    }
}

/// What a text line holds.
#[derive(Debug, PartialEq)]
pub(crate) enum Line {
    /// Empty or a comment.
    Blank,
    /// A point.
    Point(Point3),
    /// Not a point: the reason.
    Bad(&'static str),
}

#[inline]
pub(crate) fn is_sep(b: u8) -> bool {
    b == b' ' || b == b'\t' || b == b',' || b == b';' || b == b'\r'
}

/// The fields of a line (comment stripped), split at whitespace or commas.
pub(crate) fn fields(line: &[u8]) -> impl Iterator<Item = &[u8]> {
    let end = line.iter().position(|&b| b == b'#').unwrap_or(line.len());
    line[..end].split(|&b| is_sep(b)).filter(|f| !f.is_empty())
}

use crate::number::parse as parse_f64;

/// A column name of a header line: a letter or `_`, then letters, digits or `_ - . ( ) [ ] / :`;
/// never a number (`nan`, `inf` and `infinity` are values).
fn is_column_name(name: &str) -> bool {
    let mut chars = name.chars();
    let first_ok = chars.next().is_some_and(|c| c.is_alphabetic() || c == '_');
    first_ok
        && chars.all(|c| c.is_alphanumeric() || "_-.()[]/:".contains(c))
        && name.parse::<f64>().is_err()
}

impl LineParser {
    /// A parser taking x, y, z from the given columns.
    pub(crate) fn with_columns(cols: [usize; 3]) -> Self {
        LineParser { cols, last: cols.into_iter().max().unwrap_or(2) }
    }

    /// If `line` is a header, the parser it implies: columns named `x`, `y`, `z` (any
    /// case) are used, else the first three.
    ///
    /// A header is a line that starts with `//` (CloudCompare's `//X,Y,Z`) or whose
    /// fields are all column names (a letter or `_` first, not a number such as `nan`):
    /// `x y z`, `X,Y,Z,intensity`, `"x";"y";"z"`. Anything else is data, so a first line
    /// like `1.0 2.0 abc` is an error at line 1 instead of being dropped as a header.
    pub(crate) fn from_header(line: &[u8]) -> Option<LineParser> {
        let slashes = line.trim_ascii_start().starts_with(b"//");
        let names: Vec<String> = fields(line)
            .map(|f| {
                let f = String::from_utf8_lossy(f);
                let f = f.trim_matches(|c| c == '"' || c == '\'');
                f.trim_start_matches("//").to_lowercase()
            })
            .collect();
        if names.is_empty() || !(slashes || names.iter().all(|n| is_column_name(n))) {
            return None;
        }
        let find = |n: &str| names.iter().position(|c| c == n);
        Some(match (find("x"), find("y"), find("z")) {
            (Some(x), Some(y), Some(z)) => LineParser::with_columns([x, y, z]),
            _ => LineParser::default(),
        })
    }

    /// Parse one line.
    #[inline]
    pub(crate) fn parse(&self, line: &[u8]) -> Line {
        let mut v = [0.0f64; 3];
        let mut seen = 0usize;
        let mut n = 0usize;
        for (i, f) in fields(line).enumerate() {
            n = i + 1;
            for (k, &c) in self.cols.iter().enumerate() {
                if c == i {
                    match parse_f64(f) {
                        Some(x) => {
                            v[k] = x;
                            seen += 1;
                        }
                        None => return Line::Bad("a coordinate is not a number"),
                    }
                }
            }
            if i >= self.last {
                break;
            }
        }
        if n == 0 {
            Line::Blank
        } else if seen < 3 {
            Line::Bad("fewer than three coordinates")
        } else {
            Line::Point(Point3::new(v[0], v[1], v[2]))
        }
    }
}

/// The longest line a text reader takes, newline excluded. A longer one is an error, so
/// a file without line breaks (a binary file, `/dev/zero`) cannot fill memory.
pub(crate) const MAX_LINE_BYTES: usize = 1 << 20;

/// The byte-order mark some editors put at the start of UTF-8 text.
const BOM: &[u8] = b"\xEF\xBB\xBF";

/// Reads lines, counting them, rejecting binary data and lines longer than
/// [`MAX_LINE_BYTES`] (it never buffers more than that), dropping a UTF-8 byte-order mark
/// before the first line.
///
/// A line that lies whole in the reader's buffer is handed out in place (and consumed at the
/// next call); only the first line and one that straddles two fills are copied. Copying every
/// line through `read_until`, and its byte-at-a-time newline search, was a third of the
/// instructions of reading the 3DTK scans.
pub(crate) struct Lines {
    read: Box<dyn BufRead + Send>,
    buf: Vec<u8>,
    /// Bytes of the reader's buffer handed out as the last line, consumed at the next call.
    pending: usize,
    /// 1-based number of the line last handed out.
    pub(crate) line: u64,
}

impl Lines {
    pub(crate) fn new(read: Box<dyn BufRead + Send>) -> Lines {
        Lines { read, buf: Vec::with_capacity(256), pending: 0, line: 0 }
    }

    /// The next line (without its newline), or `None` at the end.
    pub(crate) fn next_line(&mut self, ctx: &Ctx) -> Result<Option<&[u8]>> {
        self.read.consume(std::mem::take(&mut self.pending));
        let whole = match self.read.fill_buf() {
            // The first newline or NUL: a line with a NUL is binary data either way.
            Ok(filled) if self.line > 0 => memchr::memchr2(b'\n', 0, filled),
            _ => None,
        };
        if let Some(n) = whole.filter(|&n| n <= MAX_LINE_BYTES) {
            // The buffer is not empty, so this returns it again without reading.
            let filled = self.read.fill_buf().map_err(|e| ctx.io(e))?;
            let line = filled.get(..n).ok_or_else(|| {
                ctx.invalid(Location::Line(self.line + 1), "the reader's buffer changed")
            })?;
            self.line += 1;
            if filled.get(n) == Some(&0) {
                return Err(binary_data(ctx, self.line));
            }
            self.pending = n + 1;
            return Ok(Some(line));
        }
        self.buf.clear();
        // One byte past the cap tells a line of exactly the cap (then its newline) from
        // a longer one, without reading further.
        let n = Read::take(&mut *self.read, MAX_LINE_BYTES as u64 + 1)
            .read_until(b'\n', &mut self.buf)
            .map_err(|e| ctx.io(e))?;
        if n == 0 {
            return Ok(None);
        }
        self.line += 1;
        if memchr::memchr(0, &self.buf).is_some() {
            return Err(binary_data(ctx, self.line));
        }
        if self.buf.last() == Some(&b'\n') {
            self.buf.pop();
        } else if self.buf.len() > MAX_LINE_BYTES {
            return Err(ctx.invalid(
                Location::Line(self.line),
                format!(
                    "line longer than {MAX_LINE_BYTES} bytes (1 MiB; not a text file? see --input-format)"
                ),
            ));
        }
        if self.line == 1 && self.buf.starts_with(BOM) {
            self.buf.drain(..BOM.len());
        }
        Ok(Some(&self.buf))
    }
}

fn binary_data(ctx: &Ctx, line: u64) -> crate::Error {
    ctx.invalid(
        Location::Line(line),
        "binary data in a text file (wrong format? see --input-format)",
    )
}

/// The XYZ/CSV/TXT/DAT backend: one scan, sensor at the origin.
pub(crate) struct XyzBackend {
    ctx: Ctx,
    lines: Lines,
    parser: Option<LineParser>,
    scans: Vec<ScanInfo>,
    header: Option<String>,
    /// Whether any point line was seen (an input without one is an error).
    seen_point: bool,
    done: bool,
}

impl XyzBackend {
    pub(crate) fn open(input: Input, ctx: Ctx) -> Result<XyzBackend> {
        let lines = Lines::new(input.into_read(&ctx)?);
        let scans = vec![ScanInfo::unknown_origin(&ctx.name)];
        Ok(XyzBackend {
            ctx,
            lines,
            parser: None,
            scans,
            header: None,
            seen_point: false,
            done: false,
        })
    }
}

impl Backend for XyzBackend {
    fn read_chunk(&mut self, chunk: &mut Chunk, max: usize) -> Result<bool> {
        chunk.scan = 0;
        let mut any = false;
        while chunk.points.len() < max && !self.done {
            // The number of the line about to be read (the borrow of `line` below
            // keeps `self.lines` from being asked).
            let n = self.lines.line + 1;
            let Some(line) = self.lines.next_line(&self.ctx)? else {
                self.done = true;
                if !self.seen_point {
                    let at = Location::Line(n - 1);
                    let why = match &self.header {
                        // `hello world again` reads as column names: say what was taken.
                        Some(h) => format!("no points after the header line {h:?}"),
                        None => "no points (empty file?)".to_owned(),
                    };
                    return Err(self.ctx.invalid(at, why));
                }
                break;
            };
            let first = self.parser.is_none();
            let parser = match &self.parser {
                Some(p) => p,
                None => {
                    // The first non-blank line may be a header.
                    if fields(line).next().is_none() {
                        continue;
                    }
                    let header = LineParser::from_header(line);
                    let is_header = header.is_some();
                    if is_header {
                        self.header = Some(String::from_utf8_lossy(line).trim().to_owned());
                    }
                    self.parser = Some(header.unwrap_or_default());
                    if is_header {
                        continue;
                    }
                    self.parser.as_ref().expect("set above")
                }
            };
            match parser.parse(line) {
                Line::Blank => {}
                Line::Point(p) => {
                    any = true;
                    self.seen_point = true;
                    chunk.push(p, &self.ctx, || Location::Line(n))?;
                }
                Line::Bad(why) if first => {
                    let msg = format!(
                        "{why}, and not a header either (a header holds only column names, like \"x y z\")"
                    );
                    return Err(self.ctx.invalid(Location::Line(n), msg));
                }
                Line::Bad(why) => return Err(self.ctx.invalid(Location::Line(n), why)),
            }
        }
        Ok(any || !chunk.points.is_empty() || chunk.skipped > 0)
    }

    fn scans(&self) -> &[ScanInfo] {
        &self.scans
    }

    fn details(&self) -> Details {
        let mut d = vec![("lines".to_owned(), self.lines.line.to_string())];
        if let Some(h) = &self.header {
            d.push(("header".to_owned(), h.clone()));
        }
        d
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_separators_and_comments() {
        let p = LineParser::default();
        assert_eq!(p.parse(b"1 2 3"), Line::Point(Point3::new(1.0, 2.0, 3.0)));
        assert_eq!(p.parse(b"1,2,3,9,9"), Line::Point(Point3::new(1.0, 2.0, 3.0)));
        assert_eq!(p.parse(b"\t1.5\t-2e3  3 # c"), Line::Point(Point3::new(1.5, -2000.0, 3.0)));
        assert_eq!(p.parse(b"  # only a comment"), Line::Blank);
        assert_eq!(p.parse(b""), Line::Blank);
        assert!(matches!(p.parse(b"1 2"), Line::Bad(_)));
        assert!(matches!(p.parse(b"1 x 3"), Line::Bad(_)));
        // NaN parses: the reader drops and counts it.
        assert!(matches!(p.parse(b"nan 1 2"), Line::Point(_)));
    }

    /// Every line as `split('\n')` gives it (a final newline ends the last line), whatever
    /// the reader's buffer size: lines inside one fill are handed out in place, the first line
    /// and those that straddle two fills are copied.
    #[test]
    fn lines_are_the_same_across_buffer_sizes() {
        let text = "\u{feff}first 1 2\n\n  second\r\nthird, 3\n# c\nlast without newline";
        let want: Vec<&str> = text.trim_start_matches('\u{feff}').split('\n').collect();
        let ctx = Ctx { name: "t".into(), strict: false, warnings: Default::default() };
        for cap in [1, 2, 3, 5, 8, 13, 64, 8192] {
            let read = std::io::BufReader::with_capacity(cap, std::io::Cursor::new(text));
            let mut lines = Lines::new(Box::new(read));
            let mut got = Vec::new();
            while let Some(l) = lines.next_line(&ctx).unwrap() {
                got.push(String::from_utf8(l.to_vec()).unwrap());
            }
            assert_eq!(got, want, "buffer of {cap} bytes");
            assert_eq!(lines.line, want.len() as u64);
        }
        // A NUL is binary data at its own line, in place or copied.
        for cap in [1, 4, 8192] {
            let read =
                std::io::BufReader::with_capacity(cap, std::io::Cursor::new(b"1 2 3\n4 \x005 6\n"));
            let mut lines = Lines::new(Box::new(read));
            assert!(lines.next_line(&ctx).unwrap().is_some());
            let e = lines.next_line(&ctx).unwrap_err().to_string();
            assert!(e.contains("line 2") && e.contains("binary data"), "{e}");
        }
    }

    /// A `BufRead` that breaks its contract (a second `fill_buf` without a `consume` in
    /// between returns less): an error naming the line, not a panic or a wrong line.
    #[test]
    fn a_reader_whose_buffer_shrinks_is_an_error() {
        struct Shrinking {
            data: &'static [u8],
            fills: usize,
        }
        impl std::io::Read for Shrinking {
            fn read(&mut self, _: &mut [u8]) -> std::io::Result<usize> {
                unreachable!("Lines reads through fill_buf")
            }
        }
        impl BufRead for Shrinking {
            fn fill_buf(&mut self) -> std::io::Result<&[u8]> {
                self.fills += 1;
                // Fills 1 and 2 read the first line (copied through `read_until`), fill 3
                // finds the second in place; fill 4, which must return fill 3's bytes
                // again, returns none.
                Ok(if self.fills == 4 { &[] } else { self.data })
            }
            fn consume(&mut self, n: usize) {
                self.data = &self.data[n..];
            }
        }
        let ctx = Ctx { name: "t".into(), strict: false, warnings: Default::default() };
        let mut lines = Lines::new(Box::new(Shrinking { data: b"1 2 3\n4 5 6\n", fills: 0 }));
        assert_eq!(lines.next_line(&ctx).unwrap(), Some(&b"1 2 3"[..]));
        let e = lines.next_line(&ctx).unwrap_err().to_string();
        assert!(e.contains("line 2") && e.contains("buffer changed"), "{e}");
    }

    #[test]
    fn header_picks_columns() {
        let p = LineParser::from_header(b"id,X,Y,Z,intensity").unwrap();
        assert_eq!(p.parse(b"7,1,2,3,0.5"), Line::Point(Point3::new(1.0, 2.0, 3.0)));
        assert!(LineParser::from_header(b"1 2 3").is_none());
    }
}

#[cfg(test)]
mod proptests {
    use std::io::Cursor;

    use proptest::prelude::*;

    use crate::{Format, ReadOptions, Reader};

    fn read(bytes: Vec<u8>) -> crate::Result<u64> {
        let opts = ReadOptions { chunk_size: 7, ..ReadOptions::default() };
        let mut r = Reader::new(Cursor::new(bytes), "p.xyz", Format::Xyz, &opts)?;
        let mut c = crate::Chunk::default();
        while r.read_chunk(&mut c)? {}
        Ok(r.points_read())
    }

    proptest! {
        /// Any bytes at all: an answer, never a panic; errors name the input.
        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
            if let Err(e) = read(bytes) {
                prop_assert!(e.to_string().starts_with("p.xyz"));
            }
        }

        /// Well-formed lines in any mix of separators read back exactly, whatever the chunk size.
        #[test]
        fn points_round_trip(pts in proptest::collection::vec((-1e6f64..1e6, -1e6f64..1e6, -1e6f64..1e6), 1..50),
                             sep in prop_oneof![Just(" "), Just(","), Just("\t"), Just(" , ")]) {
            let text: String = pts.iter().map(|(x, y, z)| format!("{x}{sep}{y}{sep}{z}\n")).collect();
            let scans = Reader::new(Cursor::new(text), "p", Format::Xyz, &ReadOptions { chunk_size: 3, ..Default::default() })
                .unwrap().scans_iter().collect::<crate::Result<Vec<_>>>().unwrap();
            prop_assert_eq!(scans.len(), 1);
            let got: Vec<(f64, f64, f64)> = scans[0].points.iter().map(|p| (p.x, p.y, p.z)).collect();
            prop_assert_eq!(got, pts);
        }
    }
}
