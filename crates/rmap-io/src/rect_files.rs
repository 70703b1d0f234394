//! Rectangle files (RMAP's approximations): cuboids and planar rectangles as CSV, JSON or
//! a PLY box mesh; undefined points as CSV or PLY; polygons read from JSON or CSV; the
//! rectangles read back for queries. Floats are written in Rust's shortest round-trip
//! form, so the same values give the same bytes.
//!
//! rmap-approx computes the rectangles; its types reach these writers as the plain records
//! [`CuboidRecord`] and [`PlanarRectRecord`], so the algorithm crate holds no file format.

use std::io::Write;
use std::path::Path;

use rmap_geom::{Aabb3, Point3, Vector3};
use serde::Serialize;
use serde::ser::{SerializeStruct, Serializer};

use crate::error::{Error, Location, Result};

fn ser_aabb<S: Serializer>(b: &Aabb3, s: S) -> std::result::Result<S::Ok, S::Error> {
    let mut st = s.serialize_struct("Aabb3", 2)?;
    st.serialize_field("min", &[b.min.x, b.min.y, b.min.z])?;
    st.serialize_field("max", &[b.max.x, b.max.y, b.max.z])?;
    st.end()
}

fn ser_vec3<S: Serializer>(v: &Vector3, s: S) -> std::result::Result<S::Ok, S::Error> {
    [v.x, v.y, v.z].serialize(s)
}

fn ser_points<S: Serializer>(p: &[Point3; 4], s: S) -> std::result::Result<S::Ok, S::Error> {
    p.map(|q| [q.x, q.y, q.z]).serialize(s)
}

/// A cuboid of `approximate3d`: its box and the points it holds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CuboidRecord {
    /// The box.
    #[serde(serialize_with = "ser_aabb")]
    pub bounds: Aabb3,
    /// How many input points it holds.
    pub points: usize,
}

/// The plane of a planar rectangle: n·x = offset with a unit normal n.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PlaneRecord {
    /// Unit normal.
    #[serde(serialize_with = "ser_vec3")]
    pub normal: Vector3,
    /// Signed distance of the plane from the origin along the normal.
    pub offset: f64,
}

/// A planar rectangle of `approximate-poly`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PlanarRectRecord {
    /// The cuboid holding the rectangle.
    #[serde(serialize_with = "ser_aabb")]
    pub bounds: Aabb3,
    /// The corners on the plane.
    #[serde(serialize_with = "ser_points")]
    pub corners: [Point3; 4],
    /// Index of the polygon or segment it came from.
    pub source: usize,
    /// The plane of that polygon or segment.
    pub plane: PlaneRecord,
    /// The projection's dropped axis (0 = x, 1 = y, 2 = z).
    pub axis: usize,
    /// Area of the rectangle on its plane, m².
    pub area: f64,
    /// Points inside (density mode; 0 in polygon mode).
    pub points: usize,
}

/// The file format of a rectangle or point output, chosen by extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum RectFormat {
    /// Comma-separated values with a header.
    Csv,
    /// JSON (rectangles only).
    Json,
    /// ASCII PLY: a box mesh for rectangles, vertices for points.
    Ply,
}

impl RectFormat {
    /// The format named by `path`'s extension (`.csv`, `.json`, `.ply`, any case).
    pub fn from_path(path: &Path) -> Option<RectFormat> {
        let ext = path.extension()?.to_str()?.to_ascii_lowercase();
        match ext.as_str() {
            "csv" => Some(RectFormat::Csv),
            "json" => Some(RectFormat::Json),
            "ply" => Some(RectFormat::Ply),
            _ => None,
        }
    }
}

fn ply_header(
    w: &mut dyn Write,
    vertices: usize,
    faces: usize,
    comment: &str,
) -> std::io::Result<()> {
    writeln!(w, "ply\nformat ascii 1.0\ncomment {comment}")?;
    writeln!(
        w,
        "element vertex {vertices}\nproperty double x\nproperty double y\nproperty double z"
    )?;
    if faces > 0 {
        writeln!(w, "element face {faces}\nproperty list uchar int vertex_indices")?;
    }
    writeln!(w, "end_header")
}

/// Write boxes as a PLY mesh: 8 vertices and 6 quads per box (flat boxes
/// give flat quads, which viewers draw as a rectangle).
pub fn write_boxes_ply(w: &mut dyn Write, boxes: &[Aabb3]) -> std::io::Result<()> {
    ply_header(
        w,
        8 * boxes.len(),
        6 * boxes.len(),
        "rmap rectangle approximation: one box = 8 vertices, 6 faces",
    )?;
    for b in boxes {
        for k in 0..8 {
            let x = if k & 1 == 0 { b.min.x } else { b.max.x };
            let y = if k & 2 == 0 { b.min.y } else { b.max.y };
            let z = if k & 4 == 0 { b.min.z } else { b.max.z };
            writeln!(w, "{x} {y} {z}")?;
        }
    }
    // Outward-facing quads over the corner numbering above.
    const FACES: [[usize; 4]; 6] =
        [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]];
    for i in 0..boxes.len() {
        for f in FACES {
            let o = 8 * i;
            writeln!(w, "4 {} {} {} {}", o + f[0], o + f[1], o + f[2], o + f[3])?;
        }
    }
    Ok(())
}

/// Write the cuboids of `approximate3d` as CSV, JSON or a PLY box mesh.
pub fn write_cuboids(
    w: &mut dyn Write,
    cuboids: &[CuboidRecord],
    format: RectFormat,
) -> std::io::Result<()> {
    match format {
        RectFormat::Csv => {
            writeln!(w, "min_x,min_y,min_z,max_x,max_y,max_z,points")?;
            for c in cuboids {
                let (a, b) = (c.bounds.min, c.bounds.max);
                writeln!(w, "{},{},{},{},{},{},{}", a.x, a.y, a.z, b.x, b.y, b.z, c.points)?;
            }
            Ok(())
        }
        RectFormat::Json => {
            serde_json::to_writer(&mut *w, &serde_json::json!({ "rectangles": cuboids }))?;
            writeln!(w)
        }
        RectFormat::Ply => {
            write_boxes_ply(w, &cuboids.iter().map(|c| c.bounds).collect::<Vec<_>>())
        }
    }
}

/// Write planar rectangles as CSV (the six bounds first, so `RectSet`
/// reads them, then points, area, source, axis and the plane), JSON, or
/// PLY (one quad per rectangle, on its plane).
pub fn write_planar_rects(
    w: &mut dyn Write,
    rects: &[PlanarRectRecord],
    format: RectFormat,
) -> std::io::Result<()> {
    match format {
        RectFormat::Csv => {
            writeln!(
                w,
                "min_x,min_y,min_z,max_x,max_y,max_z,points,area,source,axis,nx,ny,nz,offset"
            )?;
            for r in rects {
                let (a, b, n) = (r.bounds.min, r.bounds.max, r.plane.normal);
                writeln!(
                    w,
                    "{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
                    a.x,
                    a.y,
                    a.z,
                    b.x,
                    b.y,
                    b.z,
                    r.points,
                    r.area,
                    r.source,
                    r.axis,
                    n.x,
                    n.y,
                    n.z,
                    r.plane.offset
                )?;
            }
            Ok(())
        }
        RectFormat::Json => {
            serde_json::to_writer(&mut *w, &serde_json::json!({ "rectangles": rects }))?;
            writeln!(w)
        }
        RectFormat::Ply => {
            ply_header(
                w,
                4 * rects.len(),
                rects.len(),
                "rmap planar rectangles: one quad each, on its plane",
            )?;
            for r in rects {
                for c in &r.corners {
                    writeln!(w, "{} {} {}", c.x, c.y, c.z)?;
                }
            }
            for i in 0..rects.len() {
                writeln!(w, "4 {} {} {} {}", 4 * i, 4 * i + 1, 4 * i + 2, 4 * i + 3)?;
            }
            Ok(())
        }
    }
}

/// Write the undefined points of an approximation as CSV (`x,y,z`) or PLY vertices. JSON is
/// not offered.
pub fn write_undefined_points(
    w: &mut dyn Write,
    points: &[Point3],
    format: RectFormat,
) -> std::io::Result<()> {
    match format {
        RectFormat::Csv | RectFormat::Json => {
            writeln!(w, "x,y,z")?;
            for p in points {
                writeln!(w, "{},{},{}", p.x, p.y, p.z)?;
            }
            Ok(())
        }
        RectFormat::Ply => {
            ply_header(w, points.len(), 0, "rmap undefined points")?;
            for p in points {
                writeln!(w, "{} {} {}", p.x, p.y, p.z)?;
            }
            Ok(())
        }
    }
}

fn name_of(path: &Path) -> String {
    path.display().to_string()
}

/// A parse error at a 1-based `line` (0 when the position is unknown).
fn parse_err(path: &Path, line: u64, reason: impl Into<String>) -> Error {
    Error::invalid(&name_of(path), Location::Line(line), reason)
}

/// Read polygons (3D vertices in order) from JSON or CSV, by extension.
///
/// JSON: `[{"vertices": [[x,y,z], ...]}, ...]`, the same under
/// `{"polygons": ...}`, or bare vertex lists `[[[x,y,z], ...], ...]`.
/// CSV: a header `polygon,x,y,z`, one vertex a row, each polygon's rows
/// consecutive (a new id starts a new polygon).
pub fn load_polygons(path: &Path) -> Result<Vec<Vec<Point3>>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(&name_of(path), e))?;
    match RectFormat::from_path(path) {
        Some(RectFormat::Json) => polygons_from_json(&text, path),
        Some(RectFormat::Csv) => polygons_from_csv(&text, path),
        _ => Err(parse_err(path, 0, "polygon files are .json or .csv")),
    }
}

/// Parse the JSON polygon form of [`load_polygons`]; `path` names it in errors.
pub fn polygons_from_json(text: &str, path: &Path) -> Result<Vec<Vec<Point3>>> {
    let v: serde_json::Value =
        serde_json::from_str(text).map_err(|e| parse_err(path, e.line() as u64, e.to_string()))?;
    let list = match &v {
        serde_json::Value::Object(o) => o.get("polygons"),
        other => Some(other),
    }
    .and_then(|l| l.as_array())
    .ok_or_else(|| {
        parse_err(path, 0, "expected an array of polygons (or {\"polygons\": [...]})")
    })?;
    let mut out = Vec::with_capacity(list.len());
    for (i, poly) in list.iter().enumerate() {
        let verts = match poly {
            serde_json::Value::Object(o) => o.get("vertices"),
            other => Some(other),
        }
        .and_then(|l| l.as_array())
        .ok_or_else(|| parse_err(path, 0, format!("polygon {i}: expected a list of vertices")))?;
        let mut pts = Vec::with_capacity(verts.len());
        for (k, vert) in verts.iter().enumerate() {
            let c: Vec<f64> = vert
                .as_array()
                .map(|a| a.iter().filter_map(|x| x.as_f64()).collect())
                .unwrap_or_default();
            if c.len() != 3 || vert.as_array().map(Vec::len) != Some(3) {
                return Err(parse_err(
                    path,
                    0,
                    format!("polygon {i}, vertex {k}: expected [x, y, z]"),
                ));
            }
            pts.push(Point3::new(c[0], c[1], c[2]));
        }
        out.push(pts);
    }
    Ok(out)
}

/// Parse the CSV polygon form of [`load_polygons`]; `path` names it in errors.
pub fn polygons_from_csv(text: &str, path: &Path) -> Result<Vec<Vec<Point3>>> {
    let mut rdr = csv::ReaderBuilder::new().trim(csv::Trim::All).from_reader(text.as_bytes());
    let headers = rdr.headers().map_err(|e| parse_err(path, 1, e.to_string()))?.clone();
    let col = |name: &str| {
        headers.iter().position(|h| h == name).ok_or_else(|| {
            parse_err(path, 1, format!("the header lacks {name:?} (need polygon,x,y,z)"))
        })
    };
    let (ci, cx, cy, cz) = (col("polygon")?, col("x")?, col("y")?, col("z")?);
    let mut out: Vec<Vec<Point3>> = Vec::new();
    let mut current: Option<String> = None;
    for rec in rdr.records() {
        let rec =
            rec.map_err(|e| parse_err(path, e.position().map_or(0, |p| p.line()), e.to_string()))?;
        let line = rec.position().map_or(0, |p| p.line());
        let num = |c: usize| -> Result<f64> {
            let f = rec.get(c).unwrap_or("");
            f.parse::<f64>().map_err(|_| parse_err(path, line, format!("{f:?} is not a number")))
        };
        let id = rec.get(ci).unwrap_or("").to_string();
        let p = Point3::new(num(cx)?, num(cy)?, num(cz)?);
        if current.as_deref() != Some(id.as_str()) {
            out.push(Vec::new());
            current = Some(id);
        }
        if let Some(last) = out.last_mut() {
            last.push(p);
        }
    }
    Ok(out)
}

/// Read a rectangle CSV: a header naming `min_x,min_y,min_z,max_x,max_y,max_z`
/// (other columns, in any order, are ignored), one rectangle a row.
pub fn load_rects_csv(path: &Path) -> Result<Vec<Aabb3>> {
    let file = std::fs::File::open(path).map_err(|e| Error::io(&name_of(path), e))?;
    read_rects_csv(std::io::BufReader::new(file), path)
}

/// Read a rectangle file by extension: `.csv` ([`read_rects_csv`]) or
/// `.json` ([`read_rects_json`]).
pub fn load_rects(path: &Path) -> Result<Vec<Aabb3>> {
    let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    match ext.as_deref() {
        Some("csv") => load_rects_csv(path),
        Some("json") => {
            let file = std::fs::File::open(path).map_err(|e| Error::io(&name_of(path), e))?;
            read_rects_json(std::io::BufReader::new(file), path)
        }
        _ => Err(parse_err(path, 0, "rectangle files are .csv or .json")),
    }
}

/// Read the JSON written by `write_cuboids` or `write_planar_rects`:
/// `{"rectangles": [{"bounds": {"min": [x,y,z], "max": [x,y,z]}, ...}, ...]}`.
pub fn read_rects_json(reader: impl std::io::Read, path: &Path) -> Result<Vec<Aabb3>> {
    let parse = |line: u64, reason: String| parse_err(path, line, reason);
    let v: serde_json::Value =
        serde_json::from_reader(reader).map_err(|e| parse(e.line() as u64, e.to_string()))?;
    let list = v
        .get("rectangles")
        .and_then(|l| l.as_array())
        .ok_or_else(|| parse(0, "expected {\"rectangles\": [...]}".into()))?;
    let mut rects = Vec::with_capacity(list.len());
    for (i, r) in list.iter().enumerate() {
        let corner = |name: &str| -> Option<Point3> {
            let a = r.get("bounds")?.get(name)?.as_array()?;
            let c: Vec<f64> =
                a.iter().filter_map(|x| x.as_f64()).filter(|x| x.is_finite()).collect();
            (a.len() == 3 && c.len() == 3).then(|| Point3::new(c[0], c[1], c[2]))
        };
        match (corner("min"), corner("max")) {
            (Some(lo), Some(hi)) if lo.x <= hi.x && lo.y <= hi.y && lo.z <= hi.z => {
                rects.push(Aabb3::new(lo, hi))
            }
            _ => {
                return Err(parse(
                    0,
                    format!(
                        "rectangle {i}: expected bounds.min and bounds.max, three finite numbers each, min ≤ max"
                    ),
                ));
            }
        }
    }
    Ok(rects)
}

/// [`load_rects_csv`] from a reader; `path` names it in errors.
pub fn read_rects_csv(reader: impl std::io::Read, path: &Path) -> Result<Vec<Aabb3>> {
    const COLS: [&str; 6] = ["min_x", "min_y", "min_z", "max_x", "max_y", "max_z"];
    let parse = |line: u64, reason: String| parse_err(path, line, reason);
    let mut rdr =
        csv::ReaderBuilder::new().has_headers(true).trim(csv::Trim::All).from_reader(reader);
    let headers = rdr.headers().map_err(|e| parse(1, e.to_string()))?.clone();
    let mut at = [0usize; 6];
    for (k, name) in COLS.iter().enumerate() {
        at[k] = headers.iter().position(|h| h == *name).ok_or_else(|| {
            parse(1, format!("the header lacks column {name:?} (need {})", COLS.join(",")))
        })?;
    }
    let mut rects = Vec::new();
    for rec in rdr.records() {
        let rec = rec.map_err(|e| parse(e.position().map_or(0, |p| p.line()), e.to_string()))?;
        let line = rec.position().map_or(0, |p| p.line());
        let mut v = [0.0f64; 6];
        for k in 0..6 {
            let field =
                rec.get(at[k]).ok_or_else(|| parse(line, format!("missing column {}", COLS[k])))?;
            v[k] = field.parse::<f64>().ok().filter(|x| x.is_finite()).ok_or_else(|| {
                parse(line, format!("{}: {field:?} is not a finite number", COLS[k]))
            })?;
        }
        if v[0] > v[3] || v[1] > v[4] || v[2] > v[5] {
            return Err(parse(line, "a min exceeds its max".into()));
        }
        rects.push(Aabb3::new(Point3::new(v[0], v[1], v[2]), Point3::new(v[3], v[4], v[5])));
    }
    Ok(rects)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_errors_name_the_line() {
        let text = "min_x,min_y,min_z,max_x,max_y,max_z,points\n0,0,0,1,1,1,4\n0,0,0,nan,1,1,4\n";
        let e = read_rects_csv(text.as_bytes(), Path::new("r.csv")).unwrap_err().to_string();
        assert!(e.contains("r.csv: line 3"), "{e}");
        let first_two: String = text.lines().take(2).map(|l| format!("{l}\n")).collect();
        let ok = read_rects_csv(first_two.as_bytes(), Path::new("r.csv")).unwrap();
        assert_eq!(ok.len(), 1);
        let e =
            read_rects_csv("x,y\n1,2\n".as_bytes(), Path::new("r.csv")).unwrap_err().to_string();
        assert!(e.contains("min_x"), "{e}");
    }

    #[test]
    fn cuboids_written_read_back() {
        let b = Aabb3::new(Point3::new(0.0, -1.5, 2.0), Point3::new(1.0, 0.25, 3.0));
        let cuboids = [CuboidRecord { bounds: b, points: 7 }];
        let mut csv = Vec::new();
        write_cuboids(&mut csv, &cuboids, RectFormat::Csv).unwrap();
        assert_eq!(read_rects_csv(csv.as_slice(), Path::new("r.csv")).unwrap(), vec![b]);
        let mut json = Vec::new();
        write_cuboids(&mut json, &cuboids, RectFormat::Json).unwrap();
        assert_eq!(read_rects_json(json.as_slice(), Path::new("r.json")).unwrap(), vec![b]);
    }
}
