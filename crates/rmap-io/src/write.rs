//! Writers: PLY (binary little endian, ascii) and CSV / XYZ text, for points and for
//! tables of named columns (cell dumps), always whole-or-nothing through [`AtomicFile`].
//!
//! Numbers are written in the shortest form that reads back to the same value
//! (`ryu`), so output is deterministic and lossless: `0.1`, `1.0`, `1e-7`, `NaN`.

use std::fmt;
use std::io::Write;
use std::path::Path;
use std::str::FromStr;

use rmap_geom::Point3;

use crate::{AtomicFile, Error, Location, Result};

/// A file format rmap writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum WriteFormat {
    /// Comma-separated values with a header line of column names.
    Csv,
    /// Space-separated values, the header as a `# name name ...` comment line.
    Xyz,
    /// PLY, `format ascii 1.0`.
    PlyAscii,
    /// PLY, `format binary_little_endian 1.0`.
    PlyBinary,
}

impl WriteFormat {
    /// The format's name as `--format` takes it.
    pub fn name(self) -> &'static str {
        match self {
            WriteFormat::Csv => "csv",
            WriteFormat::Xyz => "xyz",
            WriteFormat::PlyAscii => "ply-ascii",
            WriteFormat::PlyBinary => "ply",
        }
    }

    /// The format a file name implies (`.csv`, `.xyz`/`.txt`, `.ply` = binary PLY).
    pub fn from_path(path: impl AsRef<Path>) -> Option<WriteFormat> {
        let ext = path.as_ref().extension()?.to_str()?.to_ascii_lowercase();
        Some(match ext.as_str() {
            "csv" => WriteFormat::Csv,
            "xyz" | "txt" | "pts" => WriteFormat::Xyz,
            "ply" => WriteFormat::PlyBinary,
            _ => return None,
        })
    }

    fn is_ply(self) -> bool {
        matches!(self, WriteFormat::PlyAscii | WriteFormat::PlyBinary)
    }
}

impl fmt::Display for WriteFormat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for WriteFormat {
    type Err = String;

    fn from_str(s: &str) -> std::result::Result<WriteFormat, String> {
        Ok(match s.to_ascii_lowercase().as_str() {
            "csv" => WriteFormat::Csv,
            "xyz" | "txt" => WriteFormat::Xyz,
            "ply" | "ply-binary" | "binary_little_endian" => WriteFormat::PlyBinary,
            "ply-ascii" | "ascii" => WriteFormat::PlyAscii,
            other => {
                return Err(format!(
                    "unknown output format {other:?} (one of csv, xyz, ply, ply-ascii)"
                ));
            }
        })
    }
}

/// The type of a table column.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum ColumnType {
    /// 64-bit float (PLY `double`).
    F64,
    /// 32-bit float (PLY `float`).
    F32,
    /// Unsigned byte (PLY `uchar`).
    U8,
    /// Signed 32-bit integer (PLY `int`).
    I32,
    /// Text (CSV and XYZ only; PLY has no strings).
    Text,
}

impl ColumnType {
    fn ply_name(self) -> Option<&'static str> {
        Some(match self {
            ColumnType::F64 => "double",
            ColumnType::F32 => "float",
            ColumnType::U8 => "uchar",
            ColumnType::I32 => "int",
            ColumnType::Text => return None,
        })
    }
}

/// A named, typed table column.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct Column {
    /// The column name (a PLY property name: letters, digits, `_`).
    pub name: String,
    /// The column type.
    pub ty: ColumnType,
}

impl Column {
    /// A column `name` of type `ty`.
    pub fn new(name: impl Into<String>, ty: ColumnType) -> Column {
        Column { name: name.into(), ty }
    }
}

/// One value of a row; its variant must match its column's [`ColumnType`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Value<'a> {
    /// For [`ColumnType::F64`].
    F64(f64),
    /// For [`ColumnType::F32`].
    F32(f32),
    /// For [`ColumnType::U8`].
    U8(u8),
    /// For [`ColumnType::I32`].
    I32(i32),
    /// For [`ColumnType::Text`].
    Text(&'a str),
}

impl Value<'_> {
    fn ty(&self) -> ColumnType {
        match self {
            Value::F64(_) => ColumnType::F64,
            Value::F32(_) => ColumnType::F32,
            Value::U8(_) => ColumnType::U8,
            Value::I32(_) => ColumnType::I32,
            Value::Text(_) => ColumnType::Text,
        }
    }
}

/// Writes a table of named columns, row by row, as CSV, XYZ text or PLY.
///
/// The output appears only at [`TableWriter::finish`]; dropped before (an error on
/// the way), nothing is left behind. PLY needs the row count up front (its header
/// states it), and `finish` checks it was kept.
///
/// ```
/// use rmap_io::{Column, ColumnType, TableWriter, Value, WriteFormat};
/// let dir = tempfile::tempdir()?;
/// let path = dir.path().join("cells.csv");
/// let cols = vec![Column::new("x", ColumnType::F64), Column::new("state", ColumnType::Text)];
/// let mut w = TableWriter::create(&path, WriteFormat::Csv, cols, None)?;
/// w.write_row(&[Value::F64(0.25), Value::Text("occupied")])?;
/// w.finish()?;
/// assert_eq!(std::fs::read_to_string(&path)?, "x,state\n0.25,occupied\n");
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub struct TableWriter {
    out: AtomicFile,
    format: WriteFormat,
    columns: Vec<Column>,
    rows: Option<u64>,
    written: u64,
    line: Vec<u8>,
}

impl TableWriter {
    /// Start writing `path` (`-` = standard output). `rows` is required for PLY.
    pub fn create(
        path: impl AsRef<Path>,
        format: WriteFormat,
        columns: Vec<Column>,
        rows: Option<u64>,
    ) -> Result<TableWriter> {
        Self::check(&path.as_ref().display().to_string(), format, &columns, rows)?;
        TableWriter::new(AtomicFile::create(path)?, format, columns, rows)
    }

    fn check(name: &str, format: WriteFormat, columns: &[Column], rows: Option<u64>) -> Result<()> {
        let bad = |msg: String| Error::invalid(name, Location::None, msg);
        if columns.is_empty() {
            return Err(bad("a table needs at least one column".to_owned()));
        }
        for c in columns {
            let ok_name = !c.name.is_empty()
                && c.name.chars().all(|ch| ch.is_ascii_alphanumeric() || ch == '_')
                && !c.name.starts_with(|ch: char| ch.is_ascii_digit());
            if !ok_name {
                return Err(bad(format!("column name {:?} is not letters, digits and _", c.name)));
            }
            if format.is_ply() && c.ty == ColumnType::Text {
                return Err(bad(format!(
                    "column {:?} is text, which PLY cannot hold (use csv)",
                    c.name
                )));
            }
        }
        if format.is_ply() && rows.is_none() {
            return Err(bad("PLY output needs the row count before the first row".to_owned()));
        }
        Ok(())
    }

    /// Start writing into `out`, an output opened before (see [`crate::commit_all`]).
    pub fn new(
        mut out: AtomicFile,
        format: WriteFormat,
        columns: Vec<Column>,
        rows: Option<u64>,
    ) -> Result<TableWriter> {
        Self::check(out.name(), format, &columns, rows)?;
        let mut head = String::new();
        match format {
            WriteFormat::Csv => {
                head = columns.iter().map(|c| c.name.as_str()).collect::<Vec<_>>().join(",");
                head.push('\n');
            }
            WriteFormat::Xyz => {
                head.push_str("# ");
                head.push_str(
                    &columns.iter().map(|c| c.name.as_str()).collect::<Vec<_>>().join(" "),
                );
                head.push('\n');
            }
            WriteFormat::PlyAscii | WriteFormat::PlyBinary => {
                let enc =
                    if format == WriteFormat::PlyAscii { "ascii" } else { "binary_little_endian" };
                head.push_str(&format!("ply\nformat {enc} 1.0\ncomment written by rmap\n"));
                head.push_str(&format!("element vertex {}\n", rows.unwrap_or(0)));
                for c in &columns {
                    head.push_str(&format!(
                        "property {} {}\n",
                        c.ty.ply_name().unwrap_or("double"),
                        c.name
                    ));
                }
                head.push_str("end_header\n");
            }
        }
        out.write_all(head.as_bytes()).map_err(|e| Error::io(out.name(), e))?;
        Ok(TableWriter { out, format, columns, rows, written: 0, line: Vec::with_capacity(256) })
    }

    /// The columns, in order.
    pub fn columns(&self) -> &[Column] {
        &self.columns
    }

    /// Append one row; its values must match the columns in number and type.
    pub fn write_row(&mut self, row: &[Value<'_>]) -> Result<()> {
        let name = self.out.name().to_owned();
        if row.len() != self.columns.len() {
            return Err(Error::invalid(
                &name,
                Location::None,
                format!(
                    "row {} has {} values for {} columns",
                    self.written,
                    row.len(),
                    self.columns.len()
                ),
            ));
        }
        if let Some((c, v)) = self.columns.iter().zip(row).find(|(c, v)| c.ty != v.ty()) {
            return Err(Error::invalid(
                &name,
                Location::None,
                format!(
                    "row {}: column {:?} is {:?}, the value is {:?}",
                    self.written, c.name, c.ty, v
                ),
            ));
        }
        if self.rows.is_some_and(|n| self.written >= n) {
            return Err(Error::invalid(
                &name,
                Location::None,
                format!("more rows than the {} announced", self.rows.unwrap_or(0)),
            ));
        }
        self.line.clear();
        match self.format {
            WriteFormat::PlyBinary => {
                for v in row {
                    match *v {
                        Value::F64(x) => self.line.extend_from_slice(&x.to_le_bytes()),
                        Value::F32(x) => self.line.extend_from_slice(&x.to_le_bytes()),
                        Value::U8(x) => self.line.push(x),
                        Value::I32(x) => self.line.extend_from_slice(&x.to_le_bytes()),
                        Value::Text(_) => {}
                    }
                }
            }
            WriteFormat::Csv | WriteFormat::Xyz | WriteFormat::PlyAscii => {
                let sep = if self.format == WriteFormat::Csv { b',' } else { b' ' };
                for (i, v) in row.iter().enumerate() {
                    if i > 0 {
                        self.line.push(sep);
                    }
                    match *v {
                        Value::Text(t) => push_text(&mut self.line, t, self.format, &name)?,
                        _ => push_number(&mut self.line, v),
                    }
                }
                self.line.push(b'\n');
            }
        }
        self.out.write_all(&self.line).map_err(|e| Error::io(&name, e))?;
        self.written += 1;
        Ok(())
    }

    /// Finish: check the row count and move the file into place.
    pub fn finish(self) -> Result<()> {
        self.into_output()?.commit()
    }

    /// Check the row count and hand back the output, to commit with others.
    pub fn into_output(self) -> Result<AtomicFile> {
        if let Some(n) = self.rows
            && n != self.written
        {
            return Err(Error::invalid(
                self.out.name(),
                Location::None,
                format!("{} rows written, {n} announced", self.written),
            ));
        }
        Ok(self.out)
    }
}

/// Append a number in its shortest round-trip form.
#[inline]
fn push_number(line: &mut Vec<u8>, v: &Value<'_>) {
    let mut f = ryu::Buffer::new();
    match *v {
        Value::F64(x) if x.is_finite() => line.extend_from_slice(f.format_finite(x).as_bytes()),
        Value::F32(x) if x.is_finite() => line.extend_from_slice(f.format_finite(x).as_bytes()),
        Value::F64(x) => line.extend_from_slice(non_finite(x).as_bytes()),
        Value::F32(x) => line.extend_from_slice(non_finite(f64::from(x)).as_bytes()),
        // Writing to a Vec cannot fail.
        Value::U8(x) => drop(write!(line, "{x}")),
        Value::I32(x) => drop(write!(line, "{x}")),
        Value::Text(_) => {}
    }
}

fn non_finite(x: f64) -> &'static str {
    if x.is_nan() {
        "nan"
    } else if x > 0.0 {
        "inf"
    } else {
        "-inf"
    }
}

/// Append a text value: CSV quotes it when needed; XYZ cannot hold separators.
fn push_text(line: &mut Vec<u8>, t: &str, format: WriteFormat, name: &str) -> Result<()> {
    match format {
        WriteFormat::Csv => {
            if t.contains([',', '"', '\n', '\r']) || t.starts_with('#') {
                line.push(b'"');
                line.extend_from_slice(t.replace('"', "\"\"").as_bytes());
                line.push(b'"');
            } else {
                line.extend_from_slice(t.as_bytes());
            }
        }
        _ => {
            if t.is_empty() || t.contains(|c: char| c.is_whitespace() || c == '#' || c == ',') {
                return Err(Error::invalid(
                    name,
                    Location::None,
                    format!(
                        "text {t:?} is empty or holds a separator, which XYZ cannot write (use csv)"
                    ),
                ));
            }
            line.extend_from_slice(t.as_bytes());
        }
    }
    Ok(())
}

/// Writes points (`x y z`, as f64) in chunks, in any [`WriteFormat`].
pub struct PointWriter {
    table: TableWriter,
}

impl PointWriter {
    /// Start writing `path` (`-` = standard output); PLY needs the point count.
    pub fn create(
        path: impl AsRef<Path>,
        format: WriteFormat,
        points: Option<u64>,
    ) -> Result<PointWriter> {
        let cols = ["x", "y", "z"].map(|n| Column::new(n, ColumnType::F64)).to_vec();
        Ok(PointWriter { table: TableWriter::create(path, format, cols, points)? })
    }

    /// Append points.
    pub fn write(&mut self, points: &[Point3]) -> Result<()> {
        for p in points {
            self.table.write_row(&[Value::F64(p.x), Value::F64(p.y), Value::F64(p.z)])?;
        }
        Ok(())
    }

    /// Finish: check the count and move the file into place.
    pub fn finish(self) -> Result<()> {
        self.table.finish()
    }
}

/// Write `points` to `path` in `format`, whole or not at all.
pub fn write_points(path: impl AsRef<Path>, format: WriteFormat, points: &[Point3]) -> Result<()> {
    let mut w = PointWriter::create(path, format, Some(points.len() as u64))?;
    w.write(points)?;
    w.finish()
}
