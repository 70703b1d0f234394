//! `rmap insert --metrics-per-scan`: one CSV row per scan, the map's growth as it happens.

use std::io::Write;

use rmap_eval::PER_SCAN_HEADER;
use rmap_io::AtomicFile;
use rmap_map::OccupancyMap;

/// Rows ([`PER_SCAN_HEADER`]; `seconds` and `cpu_seconds`, the scan's insertion time in wall
/// and CPU seconds, are the only columns that differ between runs) written into an output
/// opened before the work and committed with the other outputs.
pub struct PerScanMetrics {
    file: AtomicFile,
    next: u64,
}

impl PerScanMetrics {
    /// Start the CSV in `file` with its header.
    pub fn new(mut file: AtomicFile) -> anyhow::Result<PerScanMetrics> {
        writeln!(file, "{PER_SCAN_HEADER}").map_err(|e| rmap_io::Error::io(file.name(), e))?;
        Ok(PerScanMetrics { file, next: 0 })
    }

    /// The row of the scan just inserted: `points` of it in `seconds` (wall) and
    /// `cpu_seconds` (all threads; empty where the platform has no process CPU clock), the
    /// map after it. Scans are numbered 0, 1, ... over all inputs in the order inserted.
    pub fn row(
        &mut self,
        map: &OccupancyMap,
        points: usize,
        seconds: f64,
        cpu_seconds: Option<f64>,
    ) -> anyhow::Result<()> {
        let counts = map.counts();
        let cpu = cpu_seconds.map(|c| format!("{c:.6}")).unwrap_or_default();
        writeln!(
            self.file,
            "{},{points},{seconds:.6},{},{},{},{},{cpu}",
            self.next,
            counts.total(),
            counts.occupied,
            counts.free,
            map.memory_bytes()
        )
        .map_err(|e| rmap_io::Error::io(self.file.name(), e))?;
        self.next += 1;
        Ok(())
    }

    /// The output, to commit.
    pub fn finish(self) -> AtomicFile {
        self.file
    }
}
