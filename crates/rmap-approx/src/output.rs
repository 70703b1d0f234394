//! Files: rectangles as CSV, JSON or a PLY box mesh; points as CSV or PLY;
//! polygons from JSON or CSV. Floats are written in Rust's shortest
//! round-trip form, so the same values give the same bytes.

use std::io::Write;
use std::path::Path;

use rmap_geom::{Aabb3, Point3, Vector3};
use serde::Serialize;
use serde::ser::{SerializeStruct, Serializer};

use crate::approx3d::Cuboid;
use crate::error::{Error, Result};
use crate::planar::PlanarRect;

pub(crate) fn ser_aabb<S: Serializer>(b: &Aabb3, s: S) -> std::result::Result<S::Ok, S::Error> {
    let mut st = s.serialize_struct("Aabb3", 2)?;
    st.serialize_field("min", &[b.min.x, b.min.y, b.min.z])?;
    st.serialize_field("max", &[b.max.x, b.max.y, b.max.z])?;
    st.end()
}

pub(crate) fn ser_vec3<S: Serializer>(v: &Vector3, s: S) -> std::result::Result<S::Ok, S::Error> {
    [v.x, v.y, v.z].serialize(s)
}

pub(crate) fn ser_points<S: Serializer>(
    p: &[Point3; 4],
    s: S,
) -> std::result::Result<S::Ok, S::Error> {
    p.map(|q| [q.x, q.y, q.z]).serialize(s)
}

/// The file format of a rectangle or point output, chosen by extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum FileFormat {
    /// Comma-separated values with a header.
    Csv,
    /// JSON (rectangles only).
    Json,
    /// ASCII PLY: a box mesh for rectangles, vertices for points.
    Ply,
}

impl FileFormat {
    /// The format named by `path`'s extension (`.csv`, `.json`, `.ply`, any case).
    pub fn from_path(path: &Path) -> Option<FileFormat> {
        let ext = path.extension()?.to_str()?.to_ascii_lowercase();
        match ext.as_str() {
            "csv" => Some(FileFormat::Csv),
            "json" => Some(FileFormat::Json),
            "ply" => Some(FileFormat::Ply),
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
    cuboids: &[Cuboid],
    format: FileFormat,
) -> std::io::Result<()> {
    match format {
        FileFormat::Csv => {
            writeln!(w, "min_x,min_y,min_z,max_x,max_y,max_z,points")?;
            for c in cuboids {
                let (a, b) = (c.bounds.min, c.bounds.max);
                writeln!(w, "{},{},{},{},{},{},{}", a.x, a.y, a.z, b.x, b.y, b.z, c.points)?;
            }
            Ok(())
        }
        FileFormat::Json => {
            serde_json::to_writer(&mut *w, &serde_json::json!({ "rectangles": cuboids }))?;
            writeln!(w)
        }
        FileFormat::Ply => {
            write_boxes_ply(w, &cuboids.iter().map(|c| c.bounds).collect::<Vec<_>>())
        }
    }
}

/// Write planar rectangles as CSV (the six bounds first, so `RectSet`
/// reads them, then points, area, source, axis and the plane), JSON, or
/// PLY (one quad per rectangle, on its plane).
pub fn write_planar_rects(
    w: &mut dyn Write,
    rects: &[PlanarRect],
    format: FileFormat,
) -> std::io::Result<()> {
    match format {
        FileFormat::Csv => {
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
        FileFormat::Json => {
            serde_json::to_writer(&mut *w, &serde_json::json!({ "rectangles": rects }))?;
            writeln!(w)
        }
        FileFormat::Ply => {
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

/// Write points as CSV (`x,y,z`) or PLY vertices. JSON is not offered.
pub fn write_points(
    w: &mut dyn Write,
    points: &[Point3],
    format: FileFormat,
) -> std::io::Result<()> {
    match format {
        FileFormat::Csv | FileFormat::Json => {
            writeln!(w, "x,y,z")?;
            for p in points {
                writeln!(w, "{},{},{}", p.x, p.y, p.z)?;
            }
            Ok(())
        }
        FileFormat::Ply => {
            ply_header(w, points.len(), 0, "rmap undefined points")?;
            for p in points {
                writeln!(w, "{} {} {}", p.x, p.y, p.z)?;
            }
            Ok(())
        }
    }
}

fn parse_err(path: &Path, line: u64, reason: impl Into<String>) -> Error {
    Error::Parse { path: path.into(), line, reason: reason.into() }
}

/// Read polygons (3D vertices in order) from JSON or CSV, by extension.
///
/// JSON: `[{"vertices": [[x,y,z], ...]}, ...]`, the same under
/// `{"polygons": ...}`, or bare vertex lists `[[[x,y,z], ...], ...]`.
/// CSV: a header `polygon,x,y,z`, one vertex a row, each polygon's rows
/// consecutive (a new id starts a new polygon).
pub fn load_polygons(path: &Path) -> Result<Vec<Vec<Point3>>> {
    let text =
        std::fs::read_to_string(path).map_err(|source| Error::Io { path: path.into(), source })?;
    match FileFormat::from_path(path) {
        Some(FileFormat::Json) => polygons_from_json(&text, path),
        Some(FileFormat::Csv) => polygons_from_csv(&text, path),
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
