//! Ray traversal: the cells a sensor ray passes through, by 3D DDA
//! (Amanatides & Woo, "A Fast Voxel Traversal Algorithm for Ray Tracing", 1987).
//!
//! The walk is OctoMap's `computeRayKeys` (OcTreeBaseImpl.hxx) step for step:
//! the origin cell first, then each crossed cell, the end cell excluded; a tie
//! between axes advances the later axis (z before y before x); the walk stops at
//! the end cell or once the next cell starts beyond the ray's length. OctoMap
//! computes the direction and length in `f32`; [`RayArith::OctoMapF32`]
//! reproduces that rounding bit for bit, [`RayArith::F64`] (the default) keeps
//! full precision, which matters far from the origin (geo-referenced data).

use crate::Point3;
use crate::key::{CellKey, Grid, GridResult, KEY_MAX, KEY_MIN};

/// The floating-point arithmetic of a ray walk.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
#[non_exhaustive]
pub enum RayArith {
    /// Double precision throughout.
    #[default]
    F64,
    /// OctoMap's: endpoints rounded to `f32`, direction and length in `f32`,
    /// the walk in `f64` — gives exactly OctoMap's cells.
    OctoMapF32,
}

/// Call `visit` for every cell a ray from `origin` to `end` passes through,
/// in order from the origin's cell, excluding the cell of `end`.
///
/// Errors when either end lies outside the grid extent (nothing is visited).
/// A ray whose ends share a cell visits nothing.
#[inline]
pub fn for_each_ray_cell(
    grid: &Grid,
    origin: &Point3,
    end: &Point3,
    arith: RayArith,
    mut visit: impl FnMut(CellKey),
) -> GridResult<()> {
    try_for_each_ray_cell(grid, origin, end, arith, |k| {
        visit(k);
        true
    })
}

/// Like [`for_each_ray_cell`], but `visit` returns whether to go on: the walk stops at the
/// first `false` (used to cast a ray up to its first occupied cell).
#[inline]
pub fn try_for_each_ray_cell(
    grid: &Grid,
    origin: &Point3,
    end: &Point3,
    arith: RayArith,
    mut visit: impl FnMut(CellKey) -> bool,
) -> GridResult<()> {
    let Some(mut walk) = RayWalk::new(grid, origin, end, arith)? else { return Ok(()) };
    if !visit(walk.key()) {
        return Ok(());
    }
    while walk.advance().is_some() {
        if !visit(walk.key()) {
            break;
        }
    }
    Ok(())
}

/// A ray walk in progress, one cell at a time: the state of OctoMap's `computeRayKeys` loop.
///
/// It starts in the origin's cell; each [`RayWalk::advance`] moves to the next cell and says
/// which axis it stepped, so a caller can update cell-local state incrementally (the scan
/// integration keeps its position inside an 8³ block this way).
///
/// ```
/// use rmap_geom::{CellKey, Grid, Point3, RayArith, RayWalk};
/// let g = Grid::cubic(1.0).unwrap();
/// let o = Point3::new(0.5, 0.5, 0.5);
/// let mut w = RayWalk::new(&g, &o, &Point3::new(2.5, 0.5, 0.5), RayArith::F64).unwrap().unwrap();
/// assert_eq!(w.key(), CellKey::new(0, 0, 0));
/// assert_eq!(w.advance(), Some(0));
/// assert_eq!(w.key(), CellKey::new(1, 0, 0));
/// assert_eq!(w.advance(), None); // the end cell (2, 0, 0) is excluded
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct RayWalk {
    pub(crate) current: [i32; 3],
    pub(crate) end: [i32; 3],
    pub(crate) step: [i32; 3],
    pub(crate) t_max: [f64; 3],
    pub(crate) t_delta: [f64; 3],
    pub(crate) length: f64,
}

impl RayWalk {
    /// The walk of the ray from `origin` to `end`, standing in the origin's cell; `None`
    /// when both ends share a cell (the walk visits nothing). Errors when either end lies
    /// outside the grid extent.
    #[inline]
    pub fn new(
        grid: &Grid,
        origin: &Point3,
        end: &Point3,
        arith: RayArith,
    ) -> GridResult<Option<RayWalk>> {
        Ok(Self::with_end_key(grid, origin, end, arith)?.1)
    }

    /// [`RayWalk::new`], and the key of `end`'s cell as the walk computes it (`end` rounded
    /// to `f32` first with [`RayArith::OctoMapF32`]): a scan's hit cell, without keying the
    /// point a second time.
    ///
    /// ```
    /// use rmap_geom::{CellKey, Grid, Point3, RayArith, RayWalk};
    /// let g = Grid::cubic(1.0).unwrap();
    /// let (o, e) = (Point3::new(0.5, 0.5, 0.5), Point3::new(2.5, 0.5, 0.5));
    /// let (key, walk) = RayWalk::with_end_key(&g, &o, &e, RayArith::OctoMapF32).unwrap();
    /// assert_eq!(key, CellKey::new(2, 0, 0));
    /// assert_eq!(walk.unwrap().key(), CellKey::new(0, 0, 0));
    /// ```
    #[inline]
    pub fn with_end_key(
        grid: &Grid,
        origin: &Point3,
        end: &Point3,
        arith: RayArith,
    ) -> GridResult<(CellKey, Option<RayWalk>)> {
        RayOrigin::new(grid, origin, arith)?.walk_to(grid, end)
    }

    /// The cell the walk stands in.
    #[inline]
    pub fn key(&self) -> CellKey {
        CellKey::from_array(self.current)
    }

    /// The direction of travel per axis: −1, 0 or +1.
    #[inline]
    pub fn steps(&self) -> [i32; 3] {
        self.step
    }

    /// Move to the next cell and return the axis stepped (0 = x, 1 = y, 2 = z), or `None`
    /// when the walk is over: the next cell is the end cell, or starts beyond the ray's
    /// length (rounding), or lies outside the extent. Once over, the walk stays over.
    #[inline(always)]
    pub fn advance(&mut self) -> Option<usize> {
        // A tie advances the later axis, as OctoMap's `tMax[0] < tMax[1]` comparisons do.
        // Written as selects on constant indices, not branches or `a[dim]`: which axis
        // comes next is close to random, and a variable index keeps the state in memory.
        let t = self.t_max;
        let xy_is_x = t[0] < t[1];
        let t_xy = if xy_is_x { t[0] } else { t[1] };
        let on = [xy_is_x && t_xy < t[2], !xy_is_x && t_xy < t[2], t_xy >= t[2]];
        let dim = if on[0] {
            0
        } else if on[1] {
            1
        } else {
            2
        };
        for (i, &on) in on.iter().enumerate() {
            self.current[i] += if on { self.step[i] } else { 0 };
            self.t_max[i] += if on { self.t_delta[i] } else { 0.0 };
        }
        if self.current == self.end {
            self.length = f64::NEG_INFINITY;
            return None;
        }
        // `f64::min` also handles NaN, which these finite values never are.
        let min = |a: f64, b: f64| if a < b { a } else { b };
        let t = self.t_max;
        let dist = min(min(t[0], t[1]), t[2]);
        // Past the end without meeting its cell (rounding): stop, as OctoMap does.
        // The extent check only guards against a walk that rounding pushed out.
        let c = self.current;
        let inside = |v: i32| (KEY_MIN..=KEY_MAX).contains(&v);
        if dist > self.length || !(inside(c[0]) && inside(c[1]) && inside(c[2])) {
            self.length = f64::NEG_INFINITY;
            return None;
        }
        Some(dim)
    }
}

/// The start of many rays, prepared once: its coordinates as the arithmetic takes them
/// (rounded to `f32` with [`RayArith::OctoMapF32`]) and its cell. A scan's rays all start
/// at its sensor, so [`RayOrigin::walk_to`] keys only the end.
///
/// ```
/// use rmap_geom::{CellKey, Grid, Point3, RayArith, RayOrigin, RayWalk};
/// let g = Grid::cubic(1.0).unwrap();
/// let (o, e) = (Point3::new(0.5, 0.5, 0.5), Point3::new(2.5, 0.5, 0.5));
/// let from = RayOrigin::new(&g, &o, RayArith::OctoMapF32).unwrap();
/// assert_eq!(from.key(), CellKey::new(0, 0, 0));
/// assert_eq!(
///     from.walk_to(&g, &e).unwrap(),
///     RayWalk::with_end_key(&g, &o, &e, RayArith::OctoMapF32).unwrap()
/// );
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RayOrigin {
    at: Point3,
    key: CellKey,
    arith: RayArith,
}

impl RayOrigin {
    /// The origin `origin`; errors when it lies outside the grid extent.
    #[inline]
    pub fn new(grid: &Grid, origin: &Point3, arith: RayArith) -> GridResult<RayOrigin> {
        let at = match arith {
            RayArith::F64 => *origin,
            RayArith::OctoMapF32 => round_f32(origin),
        };
        Ok(RayOrigin { at, key: grid.key(&at)?, arith })
    }

    /// The origin's cell.
    #[inline]
    pub fn key(&self) -> CellKey {
        self.key
    }

    /// [`RayWalk::with_end_key`] from this origin: the key of `end`'s cell and the walk to
    /// it (`None` when it is the origin's cell). Errors when `end` lies outside the extent.
    /// Always inlined: a scan makes its walks in a compilation for AVX2 where it can.
    #[inline(always)]
    pub fn walk_to(&self, grid: &Grid, end: &Point3) -> GridResult<(CellKey, Option<RayWalk>)> {
        let (arith, o, key_origin) = (self.arith, self.at, self.key);
        let e = match arith {
            RayArith::F64 => *end,
            RayArith::OctoMapF32 => round_f32(end),
        };
        let key_end = grid.key(&e)?;
        if key_origin == key_end {
            return Ok((key_end, None));
        }

        let (dir, length) = match arith {
            RayArith::F64 => {
                let d = e - o;
                let len = d.norm();
                ([d.x / len, d.y / len, d.z / len], len)
            }
            RayArith::OctoMapF32 => {
                // point3d direction = end - origin; float length = norm(); direction /= length;
                let d = [e.x as f32 - o.x as f32, e.y as f32 - o.y as f32, e.z as f32 - o.z as f32];
                let norm_sq = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                let len = (norm_sq as f64).sqrt() as f32;
                ([(d[0] / len) as f64, (d[1] / len) as f64, (d[2] / len) as f64], len as f64)
            }
        };

        let size = grid.cell_size();
        let o = [o.x, o.y, o.z];
        let current = key_origin.to_array();
        let mut step = [0i32; 3];
        let mut t_max = [f64::MAX; 3];
        let mut t_delta = [f64::MAX; 3];
        for i in 0..3 {
            step[i] = if dir[i] > 0.0 {
                1
            } else if dir[i] < 0.0 {
                -1
            } else {
                0
            };
            if step[i] != 0 {
                let half = step[i] as f64 * size[i] * 0.5;
                let half = match arith {
                    RayArith::F64 => half,
                    RayArith::OctoMapF32 => half as f32 as f64,
                };
                let border = grid.index_to_coord(i, current[i]) + half;
                t_max[i] = (border - o[i]) / dir[i];
                t_delta[i] = size[i] / dir[i].abs();
            }
        }
        Ok((
            key_end,
            Some(RayWalk { current, end: key_end.to_array(), step, t_max, t_delta, length }),
        ))
    }
}

/// The cells of a ray (see [`for_each_ray_cell`]), appended to `out` after clearing it.
pub fn ray_keys(
    grid: &Grid,
    origin: &Point3,
    end: &Point3,
    arith: RayArith,
    out: &mut Vec<CellKey>,
) -> GridResult<()> {
    out.clear();
    for_each_ray_cell(grid, origin, end, arith, |k| out.push(k))
}

#[inline]
fn round_f32(p: &Point3) -> Point3 {
    Point3::new(p.x as f32 as f64, p.y as f32 as f64, p.z as f32 as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn keys(g: &Grid, o: [f64; 3], e: [f64; 3], arith: RayArith) -> Vec<[i32; 3]> {
        let mut v = Vec::new();
        ray_keys(g, &Point3::from(o), &Point3::from(e), arith, &mut v).unwrap();
        v.into_iter().map(CellKey::to_array).collect()
    }

    fn both(g: &Grid, o: [f64; 3], e: [f64; 3]) -> Vec<[i32; 3]> {
        let a = keys(g, o, e, RayArith::F64);
        assert_eq!(a, keys(g, o, e, RayArith::OctoMapF32), "arithmetics disagree");
        a
    }

    #[test]
    fn along_an_axis_end_cell_excluded() {
        let g = Grid::cubic(1.0).unwrap();
        assert_eq!(
            both(&g, [0.5, 0.5, 0.5], [3.5, 0.5, 0.5]),
            vec![[0, 0, 0], [1, 0, 0], [2, 0, 0]]
        );
        assert_eq!(
            both(&g, [0.5, 0.5, 0.5], [0.5, 0.5, -2.5]),
            vec![[0, 0, 0], [0, 0, -1], [0, 0, -2]]
        );
        assert_eq!(both(&g, [0.5, 0.5, 0.5], [0.5, 2.5, 0.5]), vec![[0, 0, 0], [0, 1, 0]]);
    }

    #[test]
    fn zero_length_and_same_cell() {
        let g = Grid::cubic(0.1).unwrap();
        assert!(both(&g, [1.0, 2.0, 3.0], [1.0, 2.0, 3.0]).is_empty());
        assert!(both(&g, [0.01, 0.01, 0.01], [0.09, 0.02, 0.05]).is_empty());
    }

    #[test]
    fn neighbour_cell_gives_only_the_origin() {
        let g = Grid::cubic(0.1).unwrap();
        assert_eq!(both(&g, [0.05, 0.05, 0.05], [0.15, 0.05, 0.05]), vec![[0, 0, 0]]);
    }

    #[test]
    fn through_a_cell_corner_ties_advance_the_later_axis() {
        // The diagonal passes exactly through the corner (1, 1): tMax x == tMax y,
        // and OctoMap's comparison (`tMax[0] < tMax[1]` false) steps y first.
        let g = Grid::cubic(1.0).unwrap();
        assert_eq!(
            both(&g, [0.5, 0.5, 0.5], [2.5, 2.5, 0.5]),
            vec![[0, 0, 0], [0, 1, 0], [1, 1, 0], [1, 2, 0]]
        );
        // A 3D corner: z first, then y, then x.
        assert_eq!(
            both(&g, [0.5, 0.5, 0.5], [1.5, 1.5, 1.5]),
            vec![[0, 0, 0], [0, 0, 1], [0, 1, 1]]
        );
    }

    #[test]
    fn starting_on_a_cell_boundary() {
        let g = Grid::cubic(1.0).unwrap();
        // x = 1.0 belongs to cell 1 (floor), so the walk starts there.
        assert_eq!(both(&g, [1.0, 0.5, 0.5], [3.5, 0.5, 0.5]), vec![[1, 0, 0], [2, 0, 0]]);
        // Going backwards from a boundary: starts in cell 1, steps to 0.
        assert_eq!(
            both(&g, [1.0, 0.5, 0.5], [-1.5, 0.5, 0.5]),
            vec![[1, 0, 0], [0, 0, 0], [-1, 0, 0]]
        );
    }

    #[test]
    fn negative_coordinates() {
        let g = Grid::cubic(0.5).unwrap();
        assert_eq!(
            both(&g, [-0.1, -0.1, -0.1], [-1.2, -0.1, -0.1]),
            vec![[-1, -1, -1], [-2, -1, -1]]
        );
        // Crossing zero.
        assert_eq!(
            both(&g, [-0.7, 0.2, 0.2], [0.7, 0.2, 0.2]),
            vec![[-2, 0, 0], [-1, 0, 0], [0, 0, 0]]
        );
    }

    #[test]
    fn cuboid_cells() {
        let g = Grid::cuboid([1.0, 1.0, 0.25]).unwrap();
        assert_eq!(
            both(&g, [0.5, 0.5, 0.1], [0.5, 0.5, 1.1]),
            vec![[0, 0, 0], [0, 0, 1], [0, 0, 2], [0, 0, 3]]
        );
    }

    #[test]
    fn out_of_extent_is_an_error() {
        let g = Grid::cubic(0.1).unwrap();
        let mut v = vec![CellKey::default()];
        let r = ray_keys(&g, &Point3::origin(), &Point3::new(2e5, 0.0, 0.0), RayArith::F64, &mut v);
        assert!(r.is_err());
        assert!(v.is_empty());
    }

    #[test]
    fn far_from_the_origin_f64_keeps_precision() {
        // At 90 km f32 spacing is ~8 mm: the OctoMap arithmetic shifts endpoints, f64 does not.
        let g = Grid::cubic(0.1).unwrap();
        let k = keys(&g, [90_000.02, 0.05, 0.05], [90_000.52, 0.05, 0.05], RayArith::F64);
        assert_eq!(k.len(), 5);
        assert_eq!(k[0], [900_000, 0, 0]);
    }

    fn cell_hits_segment(g: &Grid, k: CellKey, o: &Point3, e: &Point3, tol: f64) -> bool {
        // Slab test of the segment against the cell box, inflated by `tol`.
        let b = g.cell_box(k);
        let (mut t0, mut t1) = (0.0f64, 1.0f64);
        for a in 0..3 {
            let d = e[a] - o[a];
            let (lo, hi) = (b.min[a] - tol, b.max[a] + tol);
            if d.abs() < 1e-15 {
                if o[a] < lo || o[a] > hi {
                    return false;
                }
            } else {
                let (mut ta, mut tb) = ((lo - o[a]) / d, (hi - o[a]) / d);
                if ta > tb {
                    std::mem::swap(&mut ta, &mut tb);
                }
                t0 = t0.max(ta);
                t1 = t1.min(tb);
            }
        }
        t0 <= t1
    }

    proptest::proptest! {
        #[test]
        fn the_end_key_is_the_key_of_the_end_as_the_walk_rounds_it(
            o in proptest::array::uniform3(-20.0f64..20.0),
            e in proptest::array::uniform3(-20.0f64..20.0),
            res in 0.05f64..1.0,
        ) {
            let g = Grid::cubic(res).unwrap();
            let (po, pe) = (Point3::from(o), Point3::from(e));
            for arith in [RayArith::F64, RayArith::OctoMapF32] {
                let (key, walk) = RayWalk::with_end_key(&g, &po, &pe, arith).unwrap();
                let end = match arith {
                    RayArith::OctoMapF32 => round_f32(&pe),
                    _ => pe,
                };
                proptest::prop_assert_eq!(key, g.key(&end).unwrap());
                proptest::prop_assert_eq!(walk, RayWalk::new(&g, &po, &pe, arith).unwrap());
            }
            // Near a cell border the two arithmetics key the end differently.
            let border = Point3::new(res * 7.0 - 1e-9, e[1], e[2]);
            let (k32, _) = RayWalk::with_end_key(&g, &po, &border, RayArith::OctoMapF32).unwrap();
            let (k64, _) = RayWalk::with_end_key(&g, &po, &border, RayArith::F64).unwrap();
            proptest::prop_assert_eq!(k32, g.key(&round_f32(&border)).unwrap());
            proptest::prop_assert_eq!(k64, g.key(&border).unwrap());
        }

        #[test]
        fn walk_is_a_face_connected_path_along_the_segment(
            o in proptest::array::uniform3(-20.0f64..20.0),
            e in proptest::array::uniform3(-20.0f64..20.0),
            res in 0.05f64..1.0,
        ) {
            let g = Grid::cubic(res).unwrap();
            let (po, pe) = (Point3::from(o), Point3::from(e));
            let mut v = Vec::new();
            ray_keys(&g, &po, &pe, RayArith::F64, &mut v).unwrap();
            let ko = g.key(&po).unwrap();
            let ke = g.key(&pe).unwrap();
            if ko == ke {
                proptest::prop_assert!(v.is_empty());
            } else {
                proptest::prop_assert_eq!(v[0], ko);
                proptest::prop_assert!(!v.contains(&ke));
                let mut path = v.clone();
                path.push(ke);
                for w in path.windows(2) {
                    let d: i32 = (0..3).map(|a| (w[0].axis(a) - w[1].axis(a)).abs()).sum();
                    proptest::prop_assert_eq!(d, 1, "not face-adjacent: {:?}", w);
                }
                for k in &v {
                    proptest::prop_assert!(cell_hits_segment(&g, *k, &po, &pe, 1e-9 * (1.0 + res)));
                }
            }
        }
    }
}
