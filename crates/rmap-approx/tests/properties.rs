//! Invariants of the density splitting on arbitrary clouds.

use proptest::prelude::*;
use rmap_approx::*;
use rmap_geom::Point3;

fn cloud() -> impl Strategy<Value = Vec<Point3>> {
    // Coarse coordinates make duplicates and flat subsets common.
    let coord = prop_oneof![(-20i32..20).prop_map(|v| v as f64 * 0.25), -5.0f64..5.0];
    prop::collection::vec((coord.clone(), coord.clone(), coord), 1..400)
        .prop_map(|v| v.into_iter().map(|(x, y, z)| Point3::new(x, y, z)).collect())
}

proptest! {
    #[test]
    fn every_point_is_in_a_box_or_undefined(pts in cloud(), eps in 0.0f64..0.999, omega in prop_oneof![Just(0.0), 0.0f64..0.1]) {
        let a = approximate3d(&pts, &Approx3dParams { epsilon: eps, omega, parallel: false }).unwrap();
        let in_boxes: usize = a.cuboids.iter().map(|c| c.points).sum();
        prop_assert_eq!(in_boxes + a.undefined.len(), pts.len());
        let mut prev = 0;
        for &end in &a.undefined_leaf_ends {
            prop_assert!(end > prev && end - prev <= 3);
            prev = end;
        }
        let set = RectSet::new(a.cuboids.iter().map(|c| c.bounds).collect());
        for p in &pts {
            prop_assert!(set.is_inside(p) || a.undefined.contains(p));
        }
        for c in &a.cuboids {
            // Stored because dense enough or small enough.
            let v = c.bounds.volume();
            prop_assert!(v <= omega || c.points as f64 / v >= a.beta);
            prop_assert!(c.points >= 4);
        }
        // Boxes only touch: their interiors are disjoint.
        for (i, b) in a.cuboids.iter().enumerate() {
            for c in &a.cuboids[i + 1..] {
                let overlap = (0..3).map(|k| (b.bounds.max[k].min(c.bounds.max[k]) - b.bounds.min[k].max(c.bounds.min[k])).max(0.0)).product::<f64>();
                prop_assert!(overlap == 0.0);
            }
        }
    }

    #[test]
    fn same_input_same_output(pts in cloud(), eps in 0.0f64..0.999) {
        let p = Approx3dParams { epsilon: eps, omega: 1e-9, parallel: false };
        let a = approximate3d(&pts, &p).unwrap();
        let b = approximate3d(&pts, &Approx3dParams { parallel: true, ..p }).unwrap();
        prop_assert_eq!(a.cuboids, b.cuboids);
        prop_assert_eq!(a.undefined, b.undefined);
    }

    #[test]
    fn polygon_rectangles_cover_the_kept_area(n in 3usize..12, r in 0.1f64..10.0, zeta in 0.0f64..1.0, gamma in 1e-4f64..1.0) {
        // A regular n-gon (convex) on the plane x = 2.
        let v: Vec<Point3> = (0..n).map(|k| {
            let t = k as f64 / n as f64 * std::f64::consts::TAU;
            Point3::new(2.0, r * t.cos(), r * t.sin())
        }).collect();
        let poly = PlanarPolygon::new(0, &v, 1e-9).unwrap();
        let a = approximate_polygon(&poly, zeta, gamma).unwrap();
        prop_assert!(a.rect_area >= a.shape_area - a.dropped_area - 1e-9 * a.shape_area);
        prop_assert!(a.dropped_area <= a.shape_area + 1e-12);
        for rect in &a.rects {
            prop_assert_eq!(rect.axis, 0);
            prop_assert!(rect.area >= gamma * (1.0 - 1e-12));
            prop_assert!(rect.bounds.min.x == 2.0 && rect.bounds.max.x == 2.0);
        }
    }

    #[test]
    fn planar_density_rects_hold_their_points(pts in cloud(), eps in 0.0f64..0.999, tilt in -1.0f64..1.0) {
        // The cloud flattened onto the plane z = tilt·x + 1.
        let flat: Vec<Point3> = pts.iter().map(|p| Point3::new(p.x, p.y, tilt * p.x + 1.0)).collect();
        let plane = Plane::from_point_normal(&Point3::new(0.0, 0.0, 1.0), &rmap_geom::Vector3::new(-tilt, 0.0, 1.0)).unwrap();
        let a = approximate_planar_points(&flat, &plane, eps, 0.0, 3).unwrap();
        let in_rects: usize = a.rects.iter().map(|r| r.points).sum();
        prop_assert_eq!(in_rects + a.undefined.len(), flat.len());
        for r in &a.rects {
            prop_assert_eq!(r.source, 3);
            prop_assert_eq!(r.axis, 2);
            for c in &r.corners {
                prop_assert!((c.z - (tilt * c.x + 1.0)).abs() < 1e-9);
            }
        }
        // In the projection (x, y) every point is in a rectangle or undefined
        // (3D bounds come from lifted corners, which may differ by an ulp).
        for p in &flat {
            let inside = a.rects.iter().any(|r| {
                let (lo, hi) = (r.corners[0], r.corners[2]);
                p.x >= lo.x && p.x <= hi.x && p.y >= lo.y && p.y <= hi.y
            });
            prop_assert!(inside || a.undefined.iter().any(|u| u.x == p.x && u.y == p.y));
        }
    }
}
