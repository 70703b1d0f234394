//! A set of axis-aligned cuboids in an R-tree (rstar), for collision checks.

use std::path::Path;

use rmap_geom::{Aabb3, Point3};
use rstar::primitives::{GeomWithData, Rectangle};
use rstar::{AABB, RTree, RTreeNode};

use crate::error::{Error, Result, check_finite};

type Entry = GeomWithData<Rectangle<[f64; 3]>, usize>;

/// Axis-aligned cuboids (closed boxes) indexed by an R-tree. Rectangles keep
/// the indices they were given in; queries answer indices in increasing order.
#[derive(Debug, Clone)]
pub struct RectSet {
    rects: Vec<Aabb3>,
    tree: RTree<Entry>,
}

fn corners(b: &Aabb3) -> ([f64; 3], [f64; 3]) {
    ([b.min.x, b.min.y, b.min.z], [b.max.x, b.max.y, b.max.z])
}

fn envelope(b: &Aabb3) -> AABB<[f64; 3]> {
    let (lo, hi) = corners(b);
    AABB::from_corners(lo, hi)
}

impl RectSet {
    /// Index `rects` (bulk-loaded). Empty boxes are kept in the list but
    /// never found by a query.
    pub fn new(rects: Vec<Aabb3>) -> RectSet {
        let entries = rects
            .iter()
            .enumerate()
            .filter(|(_, b)| !b.is_empty())
            .map(|(i, b)| {
                let (lo, hi) = corners(b);
                GeomWithData::new(Rectangle::from_corners(lo, hi), i)
            })
            .collect();
        RectSet { rects, tree: RTree::bulk_load(entries) }
    }

    /// Number of rectangles.
    pub fn len(&self) -> usize {
        self.rects.len()
    }

    /// True when there is no rectangle.
    pub fn is_empty(&self) -> bool {
        self.rects.is_empty()
    }

    /// The rectangles, by index.
    pub fn rects(&self) -> &[Aabb3] {
        &self.rects
    }

    /// Indices of the rectangles holding `p` (boundary included), increasing.
    pub fn containing(&self, p: &Point3) -> Vec<usize> {
        self.intersecting(&Aabb3::new(*p, *p))
    }

    /// The lowest index of a rectangle holding `p`, if any.
    pub fn first_containing(&self, p: &Point3) -> Option<usize> {
        self.containing(p).first().copied()
    }

    /// True when some rectangle holds `p`.
    pub fn is_inside(&self, p: &Point3) -> bool {
        self.tree.locate_in_envelope_intersecting(envelope(&Aabb3::new(*p, *p))).next().is_some()
    }

    /// Indices of the rectangles sharing a point with `b`, increasing.
    pub fn intersecting(&self, b: &Aabb3) -> Vec<usize> {
        let mut v: Vec<usize> =
            self.tree.locate_in_envelope_intersecting(envelope(b)).map(|e| e.data).collect();
        v.sort_unstable();
        v
    }

    /// The thesis's inflated obstacles: every rectangle grown by `d` m on
    /// every side (d ≥ 0), indices kept.
    pub fn inflate(&self, d: f64) -> Result<RectSet> {
        check_finite("inflate", d)?;
        if d < 0.0 {
            return Err(Error::InvalidParameter {
                name: "inflate",
                value: d,
                reason: "must be ≥ 0",
            });
        }
        Ok(RectSet::new(
            self.rects.iter().map(|b| if b.is_empty() { *b } else { b.inflated(d) }).collect(),
        ))
    }

    /// Heap and inline bytes of the set: the R-tree's nodes (each parent's
    /// child array counted at its length — rstar does not expose capacities,
    /// so this is a lower bound for its buffers) plus the rectangle list.
    pub fn memory_bytes(&self) -> usize {
        fn node_bytes(children: &[RTreeNode<Entry>]) -> usize {
            let mut n = std::mem::size_of_val(children);
            for c in children {
                if let RTreeNode::Parent(p) = c {
                    n += node_bytes(p.children());
                }
            }
            n
        }
        std::mem::size_of::<Self>()
            + node_bytes(self.tree.root().children())
            + self.rects.capacity() * std::mem::size_of::<Aabb3>()
    }

    /// Read a rectangle CSV: a header naming `min_x,min_y,min_z,max_x,max_y,max_z`
    /// (other columns, in any order, are ignored), one rectangle a row.
    pub fn load_csv(path: &Path) -> Result<RectSet> {
        let file =
            std::fs::File::open(path).map_err(|source| Error::Io { path: path.into(), source })?;
        Self::read_csv(std::io::BufReader::new(file), path)
    }

    /// Read a rectangle file by extension: `.csv` ([`RectSet::read_csv`]) or
    /// `.json` ([`RectSet::read_json`]).
    pub fn load(path: &Path) -> Result<RectSet> {
        let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
        match ext.as_deref() {
            Some("csv") => Self::load_csv(path),
            Some("json") => {
                let file = std::fs::File::open(path)
                    .map_err(|source| Error::Io { path: path.into(), source })?;
                Self::read_json(std::io::BufReader::new(file), path)
            }
            _ => Err(Error::Parse {
                path: path.into(),
                line: 0,
                reason: "rectangle files are .csv or .json".into(),
            }),
        }
    }

    /// Read the JSON written by `write_cuboids` or `write_planar_rects`:
    /// `{"rectangles": [{"bounds": {"min": [x,y,z], "max": [x,y,z]}, ...}, ...]}`.
    pub fn read_json(reader: impl std::io::Read, path: &Path) -> Result<RectSet> {
        let parse = |line: u64, reason: String| Error::Parse { path: path.into(), line, reason };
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
        Ok(RectSet::new(rects))
    }

    /// [`RectSet::load_csv`] from a reader; `path` names it in errors.
    pub fn read_csv(reader: impl std::io::Read, path: &Path) -> Result<RectSet> {
        const COLS: [&str; 6] = ["min_x", "min_y", "min_z", "max_x", "max_y", "max_z"];
        let parse = |line: u64, reason: String| Error::Parse { path: path.into(), line, reason };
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
            let rec =
                rec.map_err(|e| parse(e.position().map_or(0, |p| p.line()), e.to_string()))?;
            let line = rec.position().map_or(0, |p| p.line());
            let mut v = [0.0f64; 6];
            for k in 0..6 {
                let field = rec
                    .get(at[k])
                    .ok_or_else(|| parse(line, format!("missing column {}", COLS[k])))?;
                v[k] = field.parse::<f64>().ok().filter(|x| x.is_finite()).ok_or_else(|| {
                    parse(line, format!("{}: {field:?} is not a finite number", COLS[k]))
                })?;
            }
            if v[0] > v[3] || v[1] > v[4] || v[2] > v[5] {
                return Err(parse(line, "a min exceeds its max".into()));
            }
            rects.push(Aabb3::new(Point3::new(v[0], v[1], v[2]), Point3::new(v[3], v[4], v[5])));
        }
        Ok(RectSet::new(rects))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn b(lo: [f64; 3], hi: [f64; 3]) -> Aabb3 {
        Aabb3::new(Point3::from(lo), Point3::from(hi))
    }

    #[test]
    fn queries_find_the_right_boxes() {
        let s = RectSet::new(vec![
            b([0.0; 3], [1.0; 3]),
            b([2.0, 0.0, 0.0], [3.0, 1.0, 1.0]),
            b([0.5; 3], [2.5; 3]),
        ]);
        assert_eq!(s.containing(&Point3::new(0.75, 0.75, 0.75)), vec![0, 2]);
        assert_eq!(s.containing(&Point3::new(1.0, 1.0, 1.0)), vec![0, 2]);
        assert_eq!(s.first_containing(&Point3::new(2.9, 0.1, 0.1)), Some(1));
        assert!(!s.is_inside(&Point3::new(1.5, 0.1, 0.1)));
        assert_eq!(s.intersecting(&b([1.2, 0.0, 0.0], [1.9, 0.4, 0.4])), Vec::<usize>::new());
        let fat = s.inflate(0.2).unwrap();
        assert_eq!(fat.containing(&Point3::new(1.1, 0.1, 0.1)), vec![0]);
        assert!(s.inflate(-1.0).is_err());
        assert!(s.memory_bytes() > 3 * std::mem::size_of::<Aabb3>());
    }

    #[test]
    fn csv_errors_name_the_line() {
        let text = "min_x,min_y,min_z,max_x,max_y,max_z,points\n0,0,0,1,1,1,4\n0,0,0,nan,1,1,4\n";
        let e = RectSet::read_csv(text.as_bytes(), Path::new("r.csv")).unwrap_err().to_string();
        assert!(e.contains("r.csv: line 3"), "{e}");
        let first_two: String = text.lines().take(2).map(|l| format!("{l}\n")).collect();
        let ok = RectSet::read_csv(first_two.as_bytes(), Path::new("r.csv")).unwrap();
        assert_eq!(ok.len(), 1);
        let e =
            RectSet::read_csv("x,y\n1,2\n".as_bytes(), Path::new("r.csv")).unwrap_err().to_string();
        assert!(e.contains("min_x"), "{e}");
    }
}
