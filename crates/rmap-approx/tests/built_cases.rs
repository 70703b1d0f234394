//! Exact tests on built shapes (the issue's cases) and bad input.

use rmap_approx::*;
use rmap_geom::{Aabb3, Point3, Vector3};

fn params(epsilon: f64) -> Approx3dParams {
    Approx3dParams { epsilon, omega: 1e-9, parallel: false }
}

/// A uniform g×g×g grid filling the unit cube.
fn cube_grid(g: usize) -> Vec<Point3> {
    let s = 1.0 / (g - 1) as f64;
    let mut v = Vec::new();
    for i in 0..g {
        for j in 0..g {
            for k in 0..g {
                v.push(Point3::new(i as f64 * s, j as f64 * s, k as f64 * s));
            }
        }
    }
    v
}

/// n points spread evenly over the unit sphere (Fibonacci lattice).
fn sphere(n: usize) -> Vec<Point3> {
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..n)
        .map(|i| {
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
            let r = (1.0 - z * z).sqrt();
            let t = golden * i as f64;
            Point3::new(r * t.cos(), r * t.sin(), z)
        })
        .collect()
}

/// Every point is in a stored box or undefined; counts add up; ≤ 3 per undefined leaf.
fn check_partition(points: &[Point3], a: &Approximation3d) {
    let in_boxes: usize = a.cuboids.iter().map(|c| c.points).sum();
    assert_eq!(in_boxes + a.undefined.len(), points.len());
    let mut prev = 0;
    for &end in &a.undefined_leaf_ends {
        assert!(end > prev && end - prev <= 3, "undefined leaf of {} points", end - prev);
        prev = end;
    }
    assert_eq!(prev, a.undefined.len());
    let set = RectSet::new(a.cuboids.iter().map(|c| c.bounds).collect());
    let undefined: std::collections::HashSet<[u64; 3]> =
        a.undefined.iter().map(|p| [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()]).collect();
    for p in points {
        assert!(
            set.is_inside(p) || undefined.contains(&[p.x.to_bits(), p.y.to_bits(), p.z.to_bits()]),
            "{p:?} is neither in a box nor undefined"
        );
    }
}

#[test]
fn cube_is_one_box_at_epsilon_zero_and_eight_just_above() {
    let pts = cube_grid(10);
    let a = approximate3d(&pts, &params(0.0)).unwrap();
    assert_eq!(a.cuboids.len(), 1);
    assert_eq!(a.cuboids[0].points, 1000);
    assert_eq!(a.cuboids[0].bounds, Aabb3::new(Point3::origin(), Point3::new(1.0, 1.0, 1.0)));
    assert_eq!(a.initial_density, 1000.0);
    assert!(a.undefined.is_empty());
    // Just above 0 the root is split once: each octant holds 5×5×5 grid
    // points in a box of edge 4/9, denser than β = 1000/0.9.
    let a = approximate3d(&pts, &params(0.1)).unwrap();
    assert_eq!(a.cuboids.len(), 8);
    assert!(a.cuboids.iter().all(|c| c.points == 125));
    assert!((a.covered_volume() - 8.0 * (4.0f64 / 9.0).powi(3)).abs() < 1e-12);
    // Octant order: low x first.
    assert_eq!(a.cuboids[0].bounds.min, Point3::origin());
    assert_eq!(a.cuboids[7].bounds.max, Point3::new(1.0, 1.0, 1.0));
    check_partition(&pts, &a);
}

#[test]
fn sphere_gets_finer_as_epsilon_rises() {
    let pts = sphere(20_000);
    let eps = [0.0, 0.3, 0.7, 0.9, 0.95];
    let runs: Vec<Approximation3d> =
        eps.iter().map(|&e| approximate3d(&pts, &params(e)).unwrap()).collect();
    for (e, a) in eps.iter().zip(&runs) {
        check_partition(&pts, a);
        assert!(
            a.cuboids
                .iter()
                .all(|c| c.bounds.min.coords.norm() <= 1.0 + 1e-9 || c.bounds.volume() < 8.0),
            "{e}"
        );
    }
    for w in runs.windows(2) {
        assert!(
            w[1].cuboids.len() >= w[0].cuboids.len(),
            "{} then {}",
            w[0].cuboids.len(),
            w[1].cuboids.len()
        );
        // A surface has no volume: the boxes shrink onto it.
        assert!(w[1].covered_volume() < w[0].covered_volume());
    }
    assert!(runs[4].cuboids.len() > 10 * runs[1].cuboids.len());
    assert!(runs[4].covered_volume() < 0.05 * runs[0].covered_volume());
}

#[test]
fn degenerate_clouds_are_stored_flat_without_recursing() {
    // Points on a plane: the cloud's box has zero volume ≤ ω, stored whole.
    let plane: Vec<Point3> =
        (0..100).map(|i| Point3::new((i % 10) as f64, (i / 10) as f64, 2.0)).collect();
    let a = approximate3d(&plane, &params(0.99)).unwrap();
    assert_eq!(a.cuboids.len(), 1);
    assert_eq!(a.cuboids[0].bounds.volume(), 0.0);
    assert_eq!(a.initial_density, f64::INFINITY);
    // A line.
    let line: Vec<Point3> = (0..50).map(|i| Point3::new(i as f64, 0.0, 0.0)).collect();
    assert_eq!(approximate3d(&line, &params(0.5)).unwrap().cuboids.len(), 1);
    // Duplicates beside a spread cloud: they end as one point-sized box.
    let mut dup = cube_grid(4);
    dup.extend(std::iter::repeat_n(Point3::new(0.1, 0.1, 0.1), 1000));
    let a = approximate3d(&dup, &params(0.99)).unwrap();
    check_partition(&dup, &a);
    assert!(a.cuboids.iter().any(|c| c.points >= 1000));
    let same = vec![Point3::new(0.1, 0.2, 0.3); 1000];
    let a = approximate3d(&same, &params(0.99)).unwrap();
    assert_eq!(a.cuboids.len(), 1);
    assert_eq!(a.cuboids[0].bounds.volume(), 0.0);
    assert_eq!(a.cuboids[0].points, 1000);
    // Points one ulp apart on every axis still split (no endless loop).
    let x = 1.0f64;
    let y = f64::from_bits(x.to_bits() + 1);
    let ulp: Vec<Point3> = (0..8)
        .map(|k| {
            Point3::new(
                if k & 1 == 0 { x } else { y },
                if k & 2 == 0 { x } else { y },
                if k & 4 == 0 { x } else { y },
            )
        })
        .collect();
    let a =
        approximate3d(&ulp, &Approx3dParams { epsilon: 0.5, omega: 0.0, parallel: false }).unwrap();
    check_partition(&ulp, &a);
    // Three points: all undefined.
    let a = approximate3d(&ulp[..3], &params(0.5)).unwrap();
    assert!(a.cuboids.is_empty());
    assert_eq!(a.undefined.len(), 3);
    // Huge coordinates: the volume overflows to ∞, the density to 0 = β.
    let huge = [
        Point3::new(-1e308, -1e308, -1e308),
        Point3::new(1e308, 1e308, 1e308),
        Point3::origin(),
        Point3::new(1.0, 2.0, 3.0),
    ];
    let a = approximate3d(&huge, &params(0.5)).unwrap();
    assert_eq!(a.cuboids.len(), 1);
}

#[test]
fn bad_parameters_and_input_are_errors() {
    let pts = cube_grid(3);
    for e in [1.0, 1.5, -0.1, f64::NAN, f64::INFINITY] {
        let err = approximate3d(&pts, &params(e)).unwrap_err();
        assert!(matches!(err, Error::InvalidParameter { name: "epsilon", .. }), "{e}: {err}");
    }
    assert!(approximate3d(&pts, &Approx3dParams { omega: -1.0, ..params(0.5) }).is_err());
    assert!(matches!(approximate3d(&[], &params(0.5)), Err(Error::EmptyCloud)));
    let mut nan = pts.clone();
    nan[5].y = f64::NAN;
    assert!(matches!(approximate3d(&nan, &params(0.5)), Err(Error::NonFinitePoint { index: 5 })));
}

#[test]
fn parallel_output_equals_sequential() {
    let mut pts = sphere(60_000);
    pts.extend(cube_grid(30).iter().map(|p| p + Vector3::new(3.0, 0.0, 0.0)));
    for e in [0.5, 0.98] {
        let s = approximate3d(&pts, &params(e)).unwrap();
        let p = approximate3d(&pts, &Approx3dParams { parallel: true, ..params(e) }).unwrap();
        assert_eq!(s.cuboids, p.cuboids);
        assert_eq!(s.undefined, p.undefined);
        assert_eq!(s.undefined_leaf_ends, p.undefined_leaf_ends);
    }
}

fn polygon(v: &[[f64; 3]]) -> PlanarPolygon {
    PlanarPolygon::new(0, &v.iter().map(|&p| Point3::from(p)).collect::<Vec<_>>(), 1e-9).unwrap()
}

#[test]
fn square_is_one_rectangle_at_any_zeta() {
    let sq = polygon(&[[0.0, 0.0, 1.0], [2.0, 0.0, 1.0], [2.0, 3.0, 1.0], [0.0, 3.0, 1.0]]);
    for zeta in [0.0, 0.5, 1.0] {
        let a = approximate_polygon(&sq, zeta, 1e-6).unwrap();
        assert_eq!(a.rects.len(), 1);
        assert_eq!(
            a.rects[0].bounds,
            Aabb3::new(Point3::new(0.0, 0.0, 1.0), Point3::new(2.0, 3.0, 1.0))
        );
        assert_eq!(a.rects[0].area, 6.0);
        assert_eq!(a.rects[0].axis, 2);
    }
}

#[test]
fn triangle_and_circle_get_closer_as_zeta_rises() {
    let tri = polygon(&[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.3, 0.8, 0.0]]);
    let circle: Vec<[f64; 3]> = (0..64)
        .map(|k| {
            let t = k as f64 / 64.0 * std::f64::consts::TAU;
            [t.cos(), 0.0, t.sin()]
        })
        .collect();
    for shape in [tri, polygon(&circle)] {
        let mut last: Option<PlanarApproximation> = None;
        for zeta in [0.5, 0.8, 0.9, 0.95, 0.99] {
            let a = approximate_polygon(&shape, zeta, 1e-5).unwrap();
            // The rectangles hold every piece that was kept: they cover at
            // least the polygon's area less the dropped pieces.
            let kept = a.shape_area - a.dropped_area;
            assert!(a.rect_area >= kept - 1e-12);
            if let Some(l) = &last {
                assert!(
                    a.rects.len() >= l.rects.len(),
                    "ζ {zeta}: {} < {}",
                    a.rects.len(),
                    l.rects.len()
                );
                assert!(
                    a.rect_area - kept <= l.rect_area - (l.shape_area - l.dropped_area) + 1e-12
                );
            }
            last = Some(a);
        }
        let l = last.unwrap();
        assert!((l.rect_area - l.shape_area).abs() < 0.01 * l.shape_area);
    }
}

#[test]
fn tilted_polygon_rectangles_lie_on_its_plane() {
    // A square on the plane z = 0.5 x, seen along z (|n_z| is largest).
    let sq = polygon(&[[0.0, 0.0, 0.0], [1.0, 0.0, 0.5], [0.6, 1.0, 0.3]]);
    let a = approximate_polygon(&sq, 0.9, 1e-4).unwrap();
    assert!(a.rects.len() > 1);
    for r in &a.rects {
        assert_eq!(r.axis, 2);
        for c in &r.corners {
            assert!((c.z - 0.5 * c.x).abs() < 1e-12);
            assert!(r.bounds.contains(c));
        }
    }
    assert!((a.shape_area - 0.5 * (1.25f64).sqrt()).abs() < 1e-12);
}

#[test]
fn bad_polygons_are_errors() {
    let pts = |v: &[[f64; 3]]| v.iter().map(|&p| Point3::from(p)).collect::<Vec<_>>();
    let nonplanar = pts(&[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.3], [0.0, 1.0, 0.0]]);
    let e = PlanarPolygon::new(3, &nonplanar, 1e-6).unwrap_err().to_string();
    assert!(e.contains("polygon 3") && e.contains("not planar"), "{e}");
    let bow = pts(&[[0.0, 0.0, 0.0], [1.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]);
    let e = PlanarPolygon::new(0, &bow, 1e-6).unwrap_err().to_string();
    assert!(e.contains("self-intersecting"), "{e}");
    let line = pts(&[[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [2.0, 2.0, 2.0]]);
    assert!(PlanarPolygon::new(0, &line, 1e-6).unwrap_err().to_string().contains("collinear"));
    assert!(PlanarPolygon::new(0, &line[..2], 1e-6).is_err());
    let sq = polygon(&[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]]);
    for (zeta, gamma) in [(0.5, 0.0), (0.5, -1.0), (1.5, 0.1), (f64::NAN, 0.1)] {
        assert!(matches!(
            approximate_polygon(&sq, zeta, gamma),
            Err(Error::InvalidParameter { .. })
        ));
    }
}

/// A 4 m × 2.5 m wall (y = 3) on a 1 cm grid with a 1 m × 2 m door cut out.
fn wall_with_door() -> Vec<Point3> {
    let mut v = Vec::new();
    for i in 0..=400 {
        for j in 0..=250 {
            let (x, z) = (i as f64 * 0.01, j as f64 * 0.01);
            if !(x > 1.5 && x < 2.5 && z < 2.0) {
                v.push(Point3::new(x, 3.0, z));
            }
        }
    }
    v
}

#[test]
fn density_mode_follows_the_door_where_the_hull_does_not() {
    let wall = wall_with_door();
    let plane = Plane::from_point_normal(&Point3::new(0.0, 3.0, 0.0), &Vector3::y()).unwrap();
    let a = approximate_planar_points(&wall, &plane, 0.1, 1e-9, 7).unwrap();
    assert!((a.hull_area - 10.0).abs() < 1e-9);
    // True area 8 m²: the rectangles are within 2 %, the hull is 25 % over.
    assert!((a.rect_area - 8.0).abs() < 0.16, "{}", a.rect_area);
    assert!(
        a.rects.iter().all(|r| r.source == 7
            && r.axis == 1
            && r.bounds.min.y == 3.0
            && r.bounds.max.y == 3.0)
    );
    // Little of the rectangles' area lies in the door (x 1.5–2.5, z < 2):
    // a rectangle may straddle its edge while still dense enough.
    let in_door: f64 = a
        .rects
        .iter()
        .map(|r| {
            let w = (r.bounds.max.x.min(2.5) - r.bounds.min.x.max(1.5)).max(0.0);
            let h = (r.bounds.max.z.min(2.0) - r.bounds.min.z.max(0.0)).max(0.0);
            w * h
        })
        .sum();
    assert!(in_door < 0.1 * 2.0, "{in_door} m² of 2 m² door covered");
    let in_rects: usize = a.rects.iter().map(|r| r.points).sum();
    assert_eq!(in_rects + a.undefined.len(), wall.len());
}

#[test]
fn segmentation_finds_the_planes_of_a_box_corner() {
    // Floor (z = 0) and two walls, 1 cm grid, 1 m each.
    let mut pts = Vec::new();
    for i in 0..100 {
        for j in 0..100 {
            let (a, b) = (i as f64 * 0.01 + 0.005, j as f64 * 0.01 + 0.005);
            pts.push(Point3::new(a, b, 0.0));
            pts.push(Point3::new(a, 0.0, b + 0.01));
            pts.push(Point3::new(0.0, a, b + 0.01));
        }
    }
    let segs =
        segment_planes(&pts, &SegmentParams { distance: 0.002, ..Default::default() }).unwrap();
    assert_eq!(segs.len(), 3);
    let mut axes: Vec<usize> = segs.iter().map(|s| Projection::new(s.plane).drop_axis).collect();
    axes.sort();
    assert_eq!(axes, vec![0, 1, 2]);
    for s in &segs {
        assert!(s.points.len() >= 9_900 && s.points.len() <= 10_000, "{}", s.points.len());
        assert!((s.area - 0.99 * 0.99).abs() < 0.02, "{}", s.area);
        let poly = PlanarPolygon::new(0, &s.hull, 1e-6).unwrap();
        assert!((poly.area - s.area).abs() < 1e-9);
    }
    // Deterministic for a seed.
    let again =
        segment_planes(&pts, &SegmentParams { distance: 0.002, ..Default::default() }).unwrap();
    assert_eq!(
        segs.iter().map(|s| s.points.len()).collect::<Vec<_>>(),
        again.iter().map(|s| s.points.len()).collect::<Vec<_>>()
    );
    assert!(segment_planes(&[], &SegmentParams::default()).is_err());
}

#[test]
fn files_round_trip_through_the_rect_loader() {
    let a = approximate3d(&sphere(2000), &params(0.9)).unwrap();
    let records: Vec<rmap_io::CuboidRecord> = a
        .cuboids
        .iter()
        .map(|c| rmap_io::CuboidRecord { bounds: c.bounds, points: c.points })
        .collect();
    let mut csv = Vec::new();
    rmap_io::write_cuboids(&mut csv, &records, rmap_io::RectFormat::Csv).unwrap();
    let rects = rmap_io::read_rects_csv(csv.as_slice(), std::path::Path::new("x.csv")).unwrap();
    let set = RectSet::new(rects);
    assert_eq!(set.rects(), a.cuboids.iter().map(|c| c.bounds).collect::<Vec<_>>().as_slice());
    let mut ply = Vec::new();
    rmap_io::write_cuboids(&mut ply, &records, rmap_io::RectFormat::Ply).unwrap();
    let text = String::from_utf8(ply).unwrap();
    assert!(text.contains(&format!("element vertex {}\n", 8 * a.cuboids.len())));
    assert_eq!(text.lines().count(), 10 + 14 * a.cuboids.len());
    let polys = rmap_io::polygons_from_csv(
        "polygon,x,y,z\n0,0,0,0\n0,1,0,0\n0,0,1,0\n1,0,0,1\n1,1,0,1\n1,1,1,1\n",
        std::path::Path::new("p.csv"),
    )
    .unwrap();
    assert_eq!(polys.len(), 2);
    let polys = rmap_io::polygons_from_json(
        r#"{"polygons":[{"vertices":[[0,0,0],[1,0,0],[0,1,0]]}]}"#,
        std::path::Path::new("p.json"),
    )
    .unwrap();
    assert_eq!(polys[0].len(), 3);
    let e = rmap_io::polygons_from_json("[[[0,0]]]", std::path::Path::new("p.json"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("p.json") && e.contains("vertex 0"), "{e}");
}
