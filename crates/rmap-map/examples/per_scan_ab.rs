//! Whether a scan costs more because the map is larger or because the scan has more to do:
//! scan `k` of a drive integrated into an empty map and into the map of scans `0..k`, in the
//! same process, with the same update.
//!
//! `cargo run --release -p rmap-map --example per_scan_ab -- INPUT [RES] [STRUCTURE] [PROBES] [THREADS]`
//!
//! PROBES is `all` (default) or a comma list of scan indices. Every scan is inserted in order;
//! at a probe scan the three phases run in their own functions, `block_sets`
//! (`compute_scan_update`: ray walks and block sets, independent of the map),
//! `store_into_empty` (the update applied to a new map) and `store_into_grown` (applied to the
//! drive's map); under callgrind each phase of each probe is dumped as a profile of its own
//! (named `scan K PHASE`, through callgrind's client requests):
//!
//! ```sh
//! valgrind --tool=callgrind --cache-sim=yes --instr-atstart=no \
//!   target/release/examples/per_scan_ab DRIVE 0.1 hash 0,50,99 1
//! ```
//!
//! Under callgrind only the scan before a probe and the probe itself are instrumented (the
//! scan before warms the simulated caches as the drive would; the rest runs at valgrind's
//! uninstrumented speed), through callgrind's client requests, which are no-ops natively.
//!
//! One CSV row per probe: `scan,points,ray_steps,blocks,cells,known_before,new_cells,
//! sets_s,empty_s,grown_s` (wall seconds; `ray_steps` counts the cells every ray visits,
//! before the scan's sets merge them; `known_before` the scan's cells the map held already).
//! Rays start at each scan's origin with OctoMap's ray arithmetic, as `benches/per_scan.sh`
//! runs `rmap insert --octomap-arith`.

use std::time::Instant;

use rmap_geom::{Grid, Point3, RayArith};
use rmap_map::{
    InsertOptions, MapParams, OccupancyMap, ScanUpdate, Structure, compute_scan_update,
    thread_pool_with_caller,
};

// As the `rmap` binary does: its allocator counts every allocation.
#[global_allocator]
static ALLOC: rmap_map::CountingAlloc = rmap_map::CountingAlloc;

/// Callgrind's client requests, `VG_USERREQ_TOOL_BASE('C', 'T')` plus these.
const DUMP_STATS_AT: u64 = 3;
const ZERO_STATS: u64 = 1;
const START_INSTRUMENTATION: u64 = 4;
const STOP_INSTRUMENTATION: u64 = 5;

/// Callgrind's client request `request` with one argument (valgrind's client-request
/// sequence, which does nothing outside valgrind).
#[allow(unsafe_code)] // the client request is an asm sequence; valgrind reads `args` only
fn callgrind(request: u64, arg: u64) {
    #[cfg(target_arch = "x86_64")]
    {
        let args: [u64; 6] = [(0x43 << 24 | 0x54 << 16) + request, arg, 0, 0, 0, 0];
        let mut result: u64 = 0;
        // SAFETY: four rotations of rdi by 128 bits in all (rdi unchanged) and an exchange of
        // rbx with itself: no register or memory changes natively; valgrind reads `args`
        // (rax) and writes the result to rdx.
        unsafe {
            std::arch::asm!(
                "rol rdi, 3", "rol rdi, 13", "rol rdi, 61", "rol rdi, 51", "xchg rbx, rbx",
                inout("rdx") result,
                in("rax") args.as_ptr(),
                options(nostack),
            );
        }
        std::hint::black_box(result);
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (request, arg);
}

/// Under callgrind, the counts since the last dump written as one profile named `what`.
fn dump(what: String) {
    let c = std::ffi::CString::new(what).unwrap_or_default();
    callgrind(DUMP_STATS_AT, c.as_ptr() as u64);
}

#[path = "common/walk_floor.rs"]
mod walk_floor;
use walk_floor::walk_floor;

#[inline(never)]
fn block_sets(
    params: &MapParams,
    origin: &Point3,
    points: &[Point3],
    opts: &InsertOptions,
) -> rmap_map::Result<ScanUpdate> {
    compute_scan_update(&params.grid, origin, points, opts)
}

#[inline(never)]
fn store_into_empty(empty: &mut OccupancyMap, update: &ScanUpdate, params: &MapParams) {
    let (hit, miss) = (params.model.hit(), params.model.miss());
    empty.store_mut().apply_scan(update, &hit, &miss);
}

#[inline(never)]
fn store_into_grown(map: &mut OccupancyMap, update: &ScanUpdate, params: &MapParams) {
    let (hit, miss) = (params.model.hit(), params.model.miss());
    map.store_mut().apply_scan(update, &hit, &miss);
}

/// The three phases of one probe scan, wall seconds each; the empty map is returned so that
/// its drop is not counted.
#[inline(never)]
fn probe_scan(
    scan: usize,
    map: &mut OccupancyMap,
    params: &MapParams,
    origin: &Point3,
    points: &[Point3],
    opts: &InsertOptions,
) -> rmap_map::Result<(ScanUpdate, OccupancyMap, [f64; 3])> {
    callgrind(ZERO_STATS, 0);
    let t = Instant::now();
    let update = block_sets(params, origin, points, opts)?;
    let sets = t.elapsed().as_secs_f64();
    dump(format!("scan {scan} block_sets"));
    let mut empty = OccupancyMap::new(*params)?;
    callgrind(ZERO_STATS, 0);
    let t = Instant::now();
    store_into_empty(&mut empty, &update, params);
    let into_empty = t.elapsed().as_secs_f64();
    dump(format!("scan {scan} store_into_empty"));
    callgrind(ZERO_STATS, 0);
    let t = Instant::now();
    store_into_grown(map, &update, params);
    let into_grown = t.elapsed().as_secs_f64();
    dump(format!("scan {scan} store_into_grown"));
    Ok((update, empty, [sets, into_empty, into_grown]))
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let usage = "usage: per_scan_ab INPUT [RES] [STRUCTURE] [PROBES] [THREADS]";
    let args: Vec<String> = std::env::args().skip(1).collect();
    let path = args.first().ok_or(usage)?;
    let res: f64 = args.get(1).map_or(Ok(0.1), |s| s.parse())?;
    let structure: Structure = args.get(2).map_or("hash", String::as_str).parse()?;
    let probes: Option<Vec<usize>> = match args.get(3).map(String::as_str) {
        None | Some("all") => None,
        Some(list) => Some(list.split(',').map(str::parse).collect::<Result<_, _>>()?),
    };
    let threads: Option<usize> = args.get(4).map(|s| s.parse()).transpose()?;
    let scans = rmap_io::read_all(path, &rmap_io::ReadOptions::default())?;
    let params = MapParams::new(structure, Grid::cubic(res)?);
    let opts = InsertOptions { arith: RayArith::OctoMapF32, ..InsertOptions::default() };
    let (hit, miss) = (params.model.hit(), params.model.miss());
    let pool = thread_pool_with_caller(threads)?;
    let mut map = OccupancyMap::new(params)?;
    println!("scan,points,ray_steps,blocks,cells,known_before,new_cells,sets_s,empty_s,grown_s");
    let last = probes.as_ref().and_then(|p| p.iter().max().copied()).unwrap_or(usize::MAX);
    if probes.as_ref().is_some_and(|p| p.contains(&0)) {
        callgrind(START_INSTRUMENTATION, 0);
    }
    for (i, scan) in scans.iter().enumerate().take(last.saturating_add(1)) {
        let (origin, points) = (&scan.info.origin, &scan.points[..]);
        let probe = |j: usize| probes.as_ref().is_none_or(|p| p.contains(&j));
        if probe(i + 1) {
            callgrind(START_INSTRUMENTATION, 0);
        }
        if !probe(i) {
            let update =
                pool.install(|| compute_scan_update(&params.grid, origin, points, &opts))?;
            pool.install(|| map.store_mut().apply_scan(&update, &hit, &miss));
            continue;
        }
        let steps = walk_floor(&params.grid, origin, points);
        let before = map.store().len();
        let (update, empty, [sets, into_empty, into_grown]) =
            pool.install(|| probe_scan(i, &mut map, &params, origin, points, &opts))?;
        let cells = update.free_len() + update.occupied_len();
        let new = map.store().len() - before;
        debug_assert_eq!(empty.store().len(), cells);
        drop(empty);
        if !probe(i + 1) {
            callgrind(STOP_INSTRUMENTATION, 0);
        }
        println!(
            "{i},{},{steps},{},{cells},{},{new},{sets:.6},{into_empty:.6},{into_grown:.6}",
            points.len(),
            update.blocks().len(),
            cells - new,
        );
    }
    Ok(())
}
