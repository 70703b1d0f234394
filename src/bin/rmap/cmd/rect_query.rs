//! `rmap query RECTS.csv|RECTS.json`: inside/outside answers from a rectangle set
//! (the output of `approximate3d` / `approximate-poly`) through its R-tree.
//!
//! `rmap query` dispatches here when its input is a rectangle file (`.csv`/`.json`).

use std::io::Write;
use std::path::Path;
use std::process::ExitCode;

use rmap_approx::RectSet;
use rmap_geom::{Aabb3, Point3};
use rmap_io::{AtomicFile, Chunk, Reader};
use serde_json::json;

use super::common::InputArgs;
use crate::usage;

/// A query on a rectangle set.
#[derive(Debug, Clone, Copy)]
pub struct RectQuery<'a> {
    /// The rectangle file (`.csv` or `.json`).
    pub rects: &'a Path,
    /// Points to test (`--at`, repeatable).
    pub at: &'a [[f64; 3]],
    /// A point cloud whose points to test (`--points`).
    pub points: Option<&'a Path>,
    /// How to read `points`.
    pub input: &'a InputArgs,
    /// A box: the rectangles that share a point with it (`--box`).
    pub bbox: Option<Aabb3>,
    /// Grow every rectangle by this many metres first (`--inflate`, inflated obstacles).
    pub inflate: f64,
    /// JSON instead of CSV.
    pub json: bool,
    /// Write here instead of stdout (atomically).
    pub out: Option<&'a Path>,
}

/// True when `path` names a rectangle file that `rmap query` should send here.
pub fn is_rect_file(path: &Path) -> bool {
    matches!(
        path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref(),
        Some("csv") | Some("json")
    )
}

/// Answer `q`: one CSV row (or JSON entry) per point — `x,y,z,inside,rects,first` with
/// `rects` the number of rectangles holding it and `first` the lowest such index — or,
/// for a box, one row per intersecting rectangle `rect,min_x,...,max_z`.
pub fn run_rect_query(q: RectQuery<'_>) -> anyhow::Result<ExitCode> {
    if !(q.inflate.is_finite() && q.inflate >= 0.0) {
        usage!("--inflate {} must be finite and ≥ 0", q.inflate);
    }
    let modes = usize::from(!q.at.is_empty())
        + usize::from(q.points.is_some())
        + usize::from(q.bbox.is_some());
    if modes != 1 {
        usage!("a rectangle query takes exactly one of --at, --points, --box");
    }
    // Opened (so checked) before the work.
    let mut file = AtomicFile::create(q.out.unwrap_or(Path::new("-")))?;
    let mut set = RectSet::new(rmap_io::load_rects(q.rects)?);
    if q.inflate > 0.0 {
        set = set.inflate(q.inflate)?;
    }
    let mut buf: Vec<u8> = Vec::new();
    if let Some(b) = q.bbox {
        let hits = set.intersecting(&b);
        if q.json {
            let rects: Vec<_> = hits
                .iter()
                .map(|&i| {
                    let r = set.rects()[i];
                    json!({"rect": i, "min": [r.min.x, r.min.y, r.min.z], "max": [r.max.x, r.max.y, r.max.z]})
                })
                .collect();
            writeln!(
                buf,
                "{}",
                json!({"box": {"min": [b.min.x, b.min.y, b.min.z], "max": [b.max.x, b.max.y, b.max.z]}, "inflate": q.inflate, "count": hits.len(), "rects": rects})
            )?;
        } else {
            writeln!(buf, "rect,min_x,min_y,min_z,max_x,max_y,max_z")?;
            for i in hits {
                let r = set.rects()[i];
                writeln!(
                    buf,
                    "{i},{},{},{},{},{},{}",
                    r.min.x, r.min.y, r.min.z, r.max.x, r.max.y, r.max.z
                )?;
            }
        }
    } else {
        let mut pts: Vec<Point3> = q.at.iter().map(|&p| Point3::from(p)).collect();
        if let Some(path) = q.points {
            let mut reader = Reader::from_path(path, &q.input.read_options())?;
            let mut chunk = Chunk::default();
            while reader.read_chunk(&mut chunk)? {
                pts.extend_from_slice(&chunk.points);
            }
            let warnings = reader.take_warnings();
            super::common::end_of_input(&reader, warnings)?;
        }
        let answers: Vec<Vec<usize>> = pts.iter().map(|p| set.containing(p)).collect();
        if q.json {
            let inside = answers.iter().filter(|a| !a.is_empty()).count();
            let list: Vec<_> = pts
                .iter()
                .zip(&answers)
                .map(
                    |(p, a)| json!({"point": [p.x, p.y, p.z], "inside": !a.is_empty(), "rects": a}),
                )
                .collect();
            writeln!(
                buf,
                "{}",
                json!({"inflate": q.inflate, "points": pts.len(), "inside": inside, "answers": list})
            )?;
        } else {
            writeln!(buf, "x,y,z,inside,rects,first")?;
            for (p, a) in pts.iter().zip(&answers) {
                let first = a.first().map(|i| i.to_string()).unwrap_or_default();
                writeln!(buf, "{},{},{},{},{},{first}", p.x, p.y, p.z, !a.is_empty(), a.len())?;
            }
        }
    }
    file.write_all(&buf)?;
    file.commit()?;
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn answers_points_and_boxes_from_a_csv() {
        let dir = tempfile::tempdir().unwrap();
        let rects = dir.path().join("r.csv");
        std::fs::write(
            &rects,
            "min_x,min_y,min_z,max_x,max_y,max_z,points\n0,0,0,1,1,1,5\n2,0,0,3,1,1,5\n",
        )
        .unwrap();
        let out = dir.path().join("a.csv");
        let input = InputArgs::default();
        let q = RectQuery {
            rects: &rects,
            at: &[[0.5, 0.5, 0.5], [1.5, 0.5, 0.5]],
            points: None,
            input: &input,
            bbox: None,
            inflate: 0.0,
            json: false,
            out: Some(&out),
        };
        run_rect_query(q).unwrap();
        assert_eq!(
            std::fs::read_to_string(&out).unwrap(),
            "x,y,z,inside,rects,first\n0.5,0.5,0.5,true,1,0\n1.5,0.5,0.5,false,0,\n"
        );
        run_rect_query(RectQuery { inflate: 0.6, ..q }).unwrap();
        assert!(std::fs::read_to_string(&out).unwrap().ends_with("1.5,0.5,0.5,true,2,0\n"));
        let b = Aabb3::new(Point3::new(2.5, 0.5, 0.5), Point3::new(4.0, 0.6, 0.6));
        run_rect_query(RectQuery { at: &[], bbox: Some(b), ..q }).unwrap();
        assert_eq!(
            std::fs::read_to_string(&out).unwrap(),
            "rect,min_x,min_y,min_z,max_x,max_y,max_z\n1,2,0,0,3,1,1\n"
        );
        assert!(run_rect_query(RectQuery { inflate: -1.0, ..q }).is_err());
    }
}
