//! Read throughput per format, in points per second, on files made by replicating the
//! real data (`RMAP_DATA`) to about `RMAP_BENCH_POINTS` points (default 10 M) in a
//! temporary folder. One function per format; each also times a baseline on the same
//! bytes (a bare line scan for text, a bare read for binary) so ratios survive a noisy,
//! shared machine.
//!
//! `cargo bench -p rmap-io --bench read [-- <filter>]`

use std::fmt::Write as _;
use std::io::{BufRead, BufReader, Read, Write};
use std::path::{Path, PathBuf};
use std::time::Duration;

use criterion::{
    BenchmarkGroup, Criterion, Throughput, criterion_group, criterion_main, measurement::WallTime,
};
use rmap_geom::Point3;
use rmap_io::{Chunk, Column, ColumnType, ReadOptions, Reader, TableWriter, Value, WriteFormat};

fn data_dir() -> PathBuf {
    rmap_testdata::bench_data("")
}

fn target_points() -> usize {
    std::env::var("RMAP_BENCH_POINTS").ok().and_then(|v| v.parse().ok()).unwrap_or(10_000_000)
}

/// Stream a whole input through the public reader; the number of points read.
fn read_points(path: &Path) -> u64 {
    let mut r = Reader::from_path(path, &ReadOptions::default()).expect("open");
    let mut chunk = Chunk::default();
    let mut n = 0;
    while r.read_chunk(&mut chunk).expect("read") {
        n += chunk.points.len() as u64;
    }
    n
}

/// Baseline for text: split the same files into lines, nothing else.
fn scan_lines(files: &[PathBuf]) -> u64 {
    let mut n = 0;
    let mut buf = Vec::with_capacity(256);
    for f in files {
        let mut r = BufReader::with_capacity(1 << 20, std::fs::File::open(f).unwrap());
        loop {
            buf.clear();
            if r.read_until(b'\n', &mut buf).unwrap() == 0 {
                break;
            }
            n += 1;
        }
    }
    n
}

/// Baseline for binary: read the same bytes, nothing else.
fn read_bytes(files: &[PathBuf]) -> u64 {
    let mut buf = vec![0u8; 1 << 20];
    let mut n = 0;
    for f in files {
        let mut r = std::fs::File::open(f).unwrap();
        loop {
            let k = r.read(&mut buf).unwrap();
            if k == 0 {
                break;
            }
            n += k as u64;
        }
    }
    n
}

fn group<'a>(c: &'a mut Criterion, name: &str, points: u64) -> BenchmarkGroup<'a, WallTime> {
    let mut g = c.benchmark_group(name);
    g.sample_size(10)
        .measurement_time(Duration::from_secs(20))
        .warm_up_time(Duration::from_secs(1));
    g.throughput(Throughput::Elements(points));
    g
}

/// The three real 3DTK scans: (.3d text, .pose text, points).
fn real_uos() -> Vec<(String, String, usize)> {
    let dir = data_dir().join("uos_3dtk");
    (0..3)
        .map(|i| {
            let d = std::fs::read_to_string(dir.join(format!("scan{i:03}.3d"))).unwrap();
            let p = std::fs::read_to_string(dir.join(format!("scan{i:03}.pose"))).unwrap();
            let n = d.lines().filter(|l| !l.trim().is_empty()).count();
            (d, p, n)
        })
        .collect()
}

/// uos: a folder of the real scans repeated (`scanNNN.3d` + `.pose`).
fn bench_uos(c: &mut Criterion) {
    let tmp = tempfile::tempdir().unwrap();
    let real = real_uos();
    let (mut points, mut files) = (0usize, Vec::new());
    for i in 0.. {
        if points >= target_points() {
            break;
        }
        let (d, p, n) = &real[i % real.len()];
        let f = tmp.path().join(format!("scan{i:03}.3d"));
        std::fs::write(&f, d).unwrap();
        std::fs::write(tmp.path().join(format!("scan{i:03}.pose")), p).unwrap();
        files.push(f);
        points += n;
    }
    assert_eq!(read_points(tmp.path()), points as u64);
    let mut g = group(c, "read_uos", points as u64);
    g.bench_function("reader", |b| b.iter(|| read_points(tmp.path())));
    g.bench_function("baseline_line_scan", |b| b.iter(|| scan_lines(&files)));
    g.finish();
}

/// riegl_txt: the real 3DTK points re-expressed in Riegl's columns, repeated.
fn bench_riegl(c: &mut Criterion) {
    let tmp = tempfile::tempdir().unwrap();
    let mut texts = Vec::new();
    for (d, _, _) in real_uos() {
        let mut lines = Vec::new();
        for l in d.lines() {
            let v: Vec<f64> = l.split_whitespace().filter_map(|t| t.parse().ok()).collect();
            if v.len() < 3 {
                continue;
            }
            // 3DTK (x right, y up, z forward, cm) → Riegl (x forward, y left, z up, m).
            let (x, y, z) = (v[2] / 100.0, -v[0] / 100.0, v[1] / 100.0);
            let range = (x * x + y * y + z * z).sqrt();
            lines.push(format!("{x} {y} {z} {range:.4} {:.5} {:.5} 0.5", z.atan2(x), y.atan2(x)));
        }
        let mut t = format!("{}\n", lines.len());
        for l in &lines {
            let _ = writeln!(t, "{l}");
        }
        texts.push((t, lines.len()));
    }
    let (mut points, mut files) = (0usize, Vec::new());
    for i in 0.. {
        if points >= target_points() {
            break;
        }
        let (t, n) = &texts[i % texts.len()];
        let f = tmp.path().join(format!("scan{i:03}.txt"));
        std::fs::write(&f, t).unwrap();
        std::fs::write(
            tmp.path().join(format!("scan{i:03}.dat")),
            "1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n",
        )
        .unwrap();
        files.push(f);
        points += n;
    }
    assert_eq!(read_points(tmp.path()), points as u64);
    let mut g = group(c, "read_riegl_txt", points as u64);
    g.bench_function("reader", |b| b.iter(|| read_points(tmp.path())));
    g.bench_function("baseline_line_scan", |b| b.iter(|| scan_lines(&files)));
    g.finish();
}

/// .graph: the real spherical_scan node repeated as many nodes of one graph.
fn bench_graph(c: &mut Criterion) {
    let tmp = tempfile::tempdir().unwrap();
    let real = std::fs::read(data_dir().join("octomap/spherical_scan.graph")).unwrap();
    let per = u32::from_le_bytes(real[4..8].try_into().unwrap()) as usize;
    // Node 0 without its id: point count, points, pose.
    let node = &real[4..8 + per * 28 + 64];
    let nodes = target_points().div_ceil(per);
    let mut g_bytes = Vec::with_capacity(8 + nodes * (node.len() + 4));
    g_bytes.extend((nodes as u32).to_le_bytes());
    for id in 0..nodes {
        g_bytes.extend_from_slice(node);
        g_bytes.extend((id as u32).to_le_bytes());
    }
    g_bytes.extend(0u32.to_le_bytes());
    let f = tmp.path().join("big.graph");
    std::fs::write(&f, &g_bytes).unwrap();
    drop(g_bytes);
    let points = (nodes * per) as u64;
    assert_eq!(read_points(&f), points);
    let files = [f.clone()];
    let mut g = group(c, "read_graph", points);
    g.bench_function("reader", |b| b.iter(|| read_points(&f)));
    g.bench_function("baseline_read_bytes", |b| b.iter(|| read_bytes(&files)));
    g.finish();
}

/// .log: the real 3DTK scans in metres, one NODE each, repeated.
fn bench_graph_log(c: &mut Criterion) {
    let tmp = tempfile::tempdir().unwrap();
    let f = tmp.path().join("big.log");
    let real = real_uos();
    let mut out = std::io::BufWriter::new(std::fs::File::create(&f).unwrap());
    let mut points = 0usize;
    let mut i = 0;
    while points < target_points() {
        use std::io::Write;
        let (d, _, n) = &real[i % real.len()];
        writeln!(out, "NODE {} 0 0 0 0 0.1", i as f64 * 0.5).unwrap();
        for l in d.lines() {
            let v: Vec<f64> = l.split_whitespace().filter_map(|t| t.parse().ok()).collect();
            if v.len() >= 3 {
                writeln!(out, "{} {} {}", v[2] / 100.0, -v[0] / 100.0, v[1] / 100.0).unwrap();
            }
        }
        points += n;
        i += 1;
    }
    drop(out);
    assert_eq!(read_points(&f), points as u64);
    let files = [f.clone()];
    let mut g = group(c, "read_graph_log", points as u64);
    g.bench_function("reader", |b| b.iter(|| read_points(&f)));
    g.bench_function("baseline_line_scan", |b| b.iter(|| scan_lines(&files)));
    g.finish();
}

// ------------------------------------------------------------------------------------
// PLY, PCD, LAS, KITTI, XYZ (io-binary). Files are the real data replicated to about
// `target_points()`; each group prints the peak-RSS growth of one streaming pass.

/// Resident-set high-water mark and current size of this process, in KiB (Linux).
fn rss_kib() -> (u64, u64) {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let field = |name: &str| {
        status
            .lines()
            .find(|l| l.starts_with(name))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|v| v.parse().ok())
            .unwrap_or(0)
    };
    (field("VmHWM:"), field("VmRSS:"))
}

/// CPU seconds (user + system, all threads) this process has used, from /proc/self/stat
/// (clock ticks of 1/100 s).
fn cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    // Fields after the parenthesised command name; utime and stime are fields 14 and 15.
    let rest = stat.rsplit_once(')').map_or("", |(_, r)| r);
    // `rest` starts at field 3 (state), so utime and stime are its 12th and 13th words.
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |i: usize| f.get(i).and_then(|v| v.parse::<u64>().ok()).unwrap_or(0);
    (ticks(11) + ticks(12)) as f64 / 100.0
}

/// Print, for one input: points per CPU-second over three streaming passes (wall time
/// on a shared 2-core machine measures the neighbours as much as the reader), and the
/// resident-set growth of one streaming pass beside that of `read_all` holding every
/// point (the control that shows the measurement can see memory at all).
/// `/proc/self/clear_refs` 5 resets the high-water mark before each.
fn report_memory(label: &str, path: &Path, opts: &ReadOptions) {
    let cpu = cpu_seconds();
    let mut n = 0u64;
    for _ in 0..3 {
        n += read_points(path);
    }
    let cpu = cpu_seconds() - cpu;
    let growth = |f: &dyn Fn()| {
        let _ = std::fs::write("/proc/self/clear_refs", "5");
        let (_, before) = rss_kib();
        f();
        let (peak, _) = rss_kib();
        peak.saturating_sub(before) as f64 / 1024.0
    };
    let streaming = growth(&|| {
        let mut r = Reader::from_path(path, opts).expect("open");
        let mut chunk = Chunk::default();
        while r.read_chunk(&mut chunk).expect("read") {}
    });
    let whole = growth(&|| drop(rmap_io::read_all(path, opts).expect("read_all")));
    let file_mib = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0) as f64 / 1048576.0;
    eprintln!(
        "pass {label}: {:.1} M points per CPU-second ({} points x3 in {cpu:.2} CPU-s); file {file_mib:.0} MiB; \
         peak RSS growth streaming ({} -point chunks) {streaming:.1} MiB, read_all {whole:.1} MiB",
        n as f64 / cpu.max(0.01) / 1e6,
        n / 3,
        opts.chunk_size,
    );
}

/// Time our reader and a bare byte read of the same file; print the memory check.
fn bench_file(c: &mut Criterion, name: &str, path: &Path, points: u64) {
    assert_eq!(read_points(path), points, "{name}: point count");
    report_memory(name, path, &ReadOptions::default());
    let files = [path.to_path_buf()];
    let mut g = group(c, name, points);
    g.bench_function("reader", |b| b.iter(|| read_points(path)));
    g.bench_function("baseline_read_bytes", |b| b.iter(|| read_bytes(&files)));
    g.finish();
}

/// The finite points of a real file.
fn real_points(file: &str) -> Vec<Point3> {
    let scans = rmap_io::read_all(data_dir().join(file), &ReadOptions::default()).unwrap();
    scans.into_iter().flat_map(|s| s.points).collect()
}

/// Write `points` repeated to `total` as a float32 PLY table through the io writer.
fn write_ply(path: &Path, format: WriteFormat, points: &[Point3], total: usize) {
    let cols = ["x", "y", "z"].map(|n| Column::new(n, ColumnType::F32)).to_vec();
    let mut w = TableWriter::create(path, format, cols, Some(total as u64)).unwrap();
    for p in points.iter().cycle().take(total) {
        w.write_row(&[Value::F32(p.x as f32), Value::F32(p.y as f32), Value::F32(p.z as f32)])
            .unwrap();
    }
    w.finish().unwrap();
}

fn bench_ply(c: &mut Criterion) {
    let tmp = tempfile::tempdir().unwrap();
    let real = real_points("rgbd/3dmatch_cloud_bin_0.ply");
    let n = target_points();
    let bin = tmp.path().join("big.ply");
    write_ply(&bin, WriteFormat::PlyBinary, &real, n);
    bench_file(c, "read_ply_binary", &bin, n as u64);
    drop(std::fs::remove_file(&bin));
    let ascii = tmp.path().join("big_ascii.ply");
    write_ply(&ascii, WriteFormat::PlyAscii, &real_points("stanford_bunny/bun_zipper.ply"), n);
    bench_file(c, "read_ply_ascii", &ascii, n as u64);
}

/// The crates' own readers against ours, on 1 M points (theirs hold a whole file in
/// memory as per-point maps, so 10 M would take gigabytes).
fn bench_crate_baselines(c: &mut Criterion) {
    let tmp = tempfile::tempdir().unwrap();
    let n = 1_000_000usize;
    let ply = tmp.path().join("1m.ply");
    write_ply(&ply, WriteFormat::PlyBinary, &real_points("rgbd/3dmatch_cloud_bin_0.ply"), n);
    let pcd = tmp.path().join("1m.pcd");
    replicate_pcd(&data_dir().join("lidar/fast_gicp_251370668.pcd"), &pcd, n);
    let mut g = group(c, "crate_vs_reader_1m", n as u64);
    g.bench_function("ply_reader", |b| b.iter(|| read_points(&ply)));
    g.bench_function("ply-rs-bw_read_ply", |b| {
        b.iter(|| {
            let mut f = std::fs::File::open(&ply).unwrap();
            let p = ply_rs_bw::parser::Parser::<ply_rs_bw::ply::DefaultElement>::new();
            p.read_ply(&mut f).unwrap().payload["vertex"].len()
        })
    });
    g.bench_function("pcd_reader", |b| b.iter(|| read_points(&pcd)));
    g.bench_function("pcd-rs_DynReader", |b| {
        b.iter(|| {
            let r = pcd_rs::DynReader::open(&pcd).unwrap();
            r.map(|p| p.unwrap().to_xyz::<f32>().map_or(0, |_| 1)).sum::<usize>()
        })
    });
    g.finish();
}

/// A PCD file with the real header (POINTS/WIDTH changed) and its body repeated.
fn replicate_pcd(real: &Path, out: &Path, total: usize) -> usize {
    let bytes = std::fs::read(real).unwrap();
    let text = String::from_utf8_lossy(&bytes);
    let data_line = text.find("DATA binary\n").expect("a binary PCD") + "DATA binary\n".len();
    let header = &text[..data_line];
    let points: usize = header
        .lines()
        .find_map(|l| l.strip_prefix("POINTS "))
        .and_then(|v| v.trim().parse().ok())
        .unwrap();
    let body = &bytes[data_line..];
    let record = body.len() / points;
    let mut head = String::new();
    for l in header.lines() {
        match l.split_whitespace().next() {
            Some("POINTS") => writeln!(head, "POINTS {total}").unwrap(),
            Some("WIDTH") => writeln!(head, "WIDTH {total}").unwrap(),
            Some("HEIGHT") => writeln!(head, "HEIGHT 1").unwrap(),
            _ => writeln!(head, "{l}").unwrap(),
        }
    }
    let mut f = std::io::BufWriter::new(std::fs::File::create(out).unwrap());
    f.write_all(head.as_bytes()).unwrap();
    let mut left = total;
    while left > 0 {
        let k = left.min(points);
        f.write_all(&body[..k * record]).unwrap();
        left -= k;
    }
    f.flush().unwrap();
    total
}

fn bench_pcd(c: &mut Criterion) {
    let tmp = tempfile::tempdir().unwrap();
    let n = target_points();
    let bin = tmp.path().join("big.pcd");
    replicate_pcd(&data_dir().join("lidar/fast_gicp_251370668.pcd"), &bin, n);
    bench_file(c, "read_pcd_binary", &bin, n as u64);
    drop(std::fs::remove_file(&bin));
    // binary_compressed through pcd-rs's writer (real office1 points, NaNs dropped).
    let real = real_points("pcl/office1.pcd");
    let comp = tmp.path().join("big_compressed.pcd");
    let schema = pcd_rs::Schema {
        fields: ["x", "y", "z"]
            .map(|name| pcd_rs::FieldDef {
                name: name.to_owned(),
                kind: pcd_rs::ValueKind::F32,
                count: 1,
            })
            .to_vec(),
    };
    let init = pcd_rs::WriterInit {
        width: n as u64,
        height: 1,
        viewpoint: Default::default(),
        data_kind: pcd_rs::DataKind::BinaryCompressed,
        schema: Some(schema),
        version: None,
    };
    let mut w: pcd_rs::DynWriter<_> = init.create(&comp).unwrap();
    for p in real.iter().cycle().take(n) {
        let f = |v: f64| pcd_rs::Field::F32(vec![v as f32]);
        w.push(&pcd_rs::DynRecord(vec![f(p.x), f(p.y), f(p.z)])).unwrap();
    }
    w.finish().unwrap();
    bench_file(c, "read_pcd_binary_compressed", &comp, n as u64);
}

fn bench_las(c: &mut Criterion) {
    let tmp = tempfile::tempdir().unwrap();
    let bytes = std::fs::read(data_dir().join("las/autzen_trim.las")).unwrap();
    // LAS 1.2: point data offset (u32 @96), record length (u16 @105), count (u32 @107).
    let start = u32::from_le_bytes(bytes[96..100].try_into().unwrap()) as usize;
    let record = u16::from_le_bytes(bytes[105..107].try_into().unwrap()) as usize;
    let points = u32::from_le_bytes(bytes[107..111].try_into().unwrap()) as usize;
    let n = target_points();
    let mut head = bytes[..start].to_vec();
    head[107..111].copy_from_slice(&(n as u32).to_le_bytes());
    let path = tmp.path().join("big.las");
    let mut f = std::io::BufWriter::new(std::fs::File::create(&path).unwrap());
    f.write_all(&head).unwrap();
    let body = &bytes[start..start + points * record];
    let mut left = n;
    while left > 0 {
        let k = left.min(points);
        f.write_all(&body[..k * record]).unwrap();
        left -= k;
    }
    f.flush().unwrap();
    drop(f);
    bench_file(c, "read_las", &path, n as u64);
}

fn bench_kitti_and_xyz(c: &mut Criterion) {
    let tmp = tempfile::tempdir().unwrap();
    let n = target_points();
    let bins: Vec<Vec<u8>> = (0..3)
        .map(|i| {
            std::fs::read(data_dir().join(format!("lidar/kitti_velodyne_00000{i}.bin"))).unwrap()
        })
        .collect();
    let path = tmp.path().join("big.bin");
    let mut f = std::io::BufWriter::new(std::fs::File::create(&path).unwrap());
    let mut left = n;
    for b in bins.iter().cycle() {
        let k = left.min(b.len() / 16);
        f.write_all(&b[..k * 16]).unwrap();
        left -= k;
        if left == 0 {
            break;
        }
    }
    f.flush().unwrap();
    drop(f);
    bench_file(c, "read_kitti", &path, n as u64);
    drop(std::fs::remove_file(&path));
    // XYZ: octomap's scan.dat lines repeated.
    let dat = std::fs::read_to_string(data_dir().join("octomap/scan.dat")).unwrap();
    let lines: Vec<&str> = dat.lines().filter(|l| !l.trim().is_empty()).collect();
    let path = tmp.path().join("big.xyz");
    let mut f = std::io::BufWriter::new(std::fs::File::create(&path).unwrap());
    for l in lines.iter().cycle().take(n) {
        writeln!(f, "{l}").unwrap();
    }
    f.flush().unwrap();
    drop(f);
    assert_eq!(read_points(&path), n as u64);
    report_memory("read_xyz", &path, &ReadOptions::default());
    let files = [path.clone()];
    let mut g = group(c, "read_xyz", n as u64);
    g.bench_function("reader", |b| b.iter(|| read_points(&path)));
    g.bench_function("baseline_line_scan", |b| b.iter(|| scan_lines(&files)));
    g.finish();
}

criterion_group!(
    benches,
    bench_ply,
    bench_pcd,
    bench_las,
    bench_kitti_and_xyz,
    bench_crate_baselines,
    bench_uos,
    bench_riegl,
    bench_graph,
    bench_graph_log
);
criterion_main!(benches);
