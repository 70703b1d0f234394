//! approximate3d on the 3DMatch fragment `rgbd/3dmatch_cloud_bin_4.ply`
//! (313,395 points): one thread at each ε of the issue, then the growth with
//! the cloud merged with offset copies of itself (1×, 4×, 16×, tiled so the
//! density stays the same), plus the parallel run at 16×.
//!
//! `cargo bench -p rmap-approx --bench approximate3d` (data: env `RMAP_DATA`,
//! default `../shared/data` beside the workspace).

use std::time::Duration;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use rmap_approx::{Approx3dParams, approximate3d};
use rmap_geom::{Aabb3, Point3, Vector3};

fn fragment() -> Option<Vec<Point3>> {
    let path = rmap_testdata::data_path().join("rgbd/3dmatch_cloud_bin_4.ply");
    if !path.is_file() {
        assert!(std::env::var_os("CI").is_none(), "{} is missing; CI requires it", path.display());
        eprintln!("note: {} not found: benchmark skipped", path.display());
        return None;
    }
    let scans =
        rmap_io::read_all(&path, &rmap_io::ReadOptions::default()).expect("read the fragment");
    Some(scans.into_iter().flat_map(|s| s.points).collect())
}

/// `k × k` copies of `pts` side by side in x and y, each shifted by the cloud's extent.
fn tiled(pts: &[Point3], k: usize) -> Vec<Point3> {
    let e = Aabb3::from_points(pts.iter()).extent();
    let mut out = Vec::with_capacity(pts.len() * k * k);
    for i in 0..k {
        for j in 0..k {
            let off = Vector3::new(i as f64 * e.x, j as f64 * e.y, 0.0);
            out.extend(pts.iter().map(|p| p + off));
        }
    }
    out
}

fn bench(c: &mut Criterion) {
    let Some(pts) = fragment() else { return };
    let one = |epsilon| Approx3dParams { epsilon, omega: 1e-9, parallel: false };

    let mut g = c.benchmark_group("approximate3d_epsilon");
    g.sample_size(10)
        .measurement_time(Duration::from_secs(4))
        .throughput(Throughput::Elements(pts.len() as u64));
    for eps in [0.5, 0.9, 0.98, 0.99] {
        g.bench_with_input(BenchmarkId::from_parameter(eps), &eps, |b, &e| {
            b.iter(|| approximate3d(&pts, &one(e)).expect("approximate"))
        });
    }
    g.finish();

    let mut g = c.benchmark_group("approximate3d_growth_eps0.98");
    g.sample_size(10).measurement_time(Duration::from_secs(8));
    for k in [1, 2, 4] {
        let cloud = tiled(&pts, k);
        g.throughput(Throughput::Elements(cloud.len() as u64));
        g.bench_with_input(
            BenchmarkId::new("one_thread", format!("{}x", k * k)),
            &cloud,
            |b, cloud| b.iter(|| approximate3d(cloud, &one(0.98)).expect("approximate")),
        );
        if k == 4 {
            g.bench_with_input(BenchmarkId::new("parallel", "16x"), &cloud, |b, cloud| {
                b.iter(|| {
                    approximate3d(cloud, &Approx3dParams { parallel: true, ..one(0.98) })
                        .expect("approximate")
                })
            });
        }
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
