//! Writes the scans `rmap insert` would insert, as rmap's readers give them (metres,
//! right-handed, world frame, each scan's pose applied; 3DTK's centimetres and left-handed
//! frame converted), into one binary file a peer's driver reads without re-implementing any
//! format: `benches/peers/bonxai_seq.cpp` inserts them into Bonxai for `benches/vs_peers_seq.sh`.
//!
//! The file, little-endian: the 8 bytes `RMAPSCN1`, then per scan a `u64` point count `n`, the
//! sensor origin as three `f64` (x, y, z) and `n` points of three `f64`; the file ends after
//! the last scan. Every input is read with the default options, as `rmap insert INPUT...`
//! reads it without flags; a scan whose origin the input does not give is an error (insert
//! would ask for `--origin`). One line per scan on stderr: name, points, origin, farthest
//! point from the origin (a peer with a maximum range must be given a larger one to match
//! rmap's default of none).
//!
//! `cargo run --release -p rmap-io --example export_scans -- OUT INPUT...`

use std::io::{BufWriter, Write};

use rmap_io::{AtomicFile, ReadOptions, Reader};

/// The first bytes of the file: the format's name and version.
const MAGIC: &[u8; 8] = b"RMAPSCN1";

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [out, inputs @ ..] = args.as_slice() else {
        return Err("usage: export_scans OUT INPUT...".into());
    };
    if inputs.is_empty() {
        return Err("usage: export_scans OUT INPUT...".into());
    }
    let mut w = BufWriter::new(AtomicFile::create(out)?);
    w.write_all(MAGIC)?;
    for input in inputs {
        for scan in Reader::from_path(input, &ReadOptions::default())?.scans_iter() {
            let scan = scan?;
            if !scan.info.origin_known {
                return Err(format!(
                    "{input}: scan {} ({}): the input does not say where its sensor stood",
                    scan.info.index, scan.info.name
                )
                .into());
            }
            let o = scan.info.origin;
            w.write_all(&(scan.points.len() as u64).to_le_bytes())?;
            let mut farthest = 0.0f64;
            for p in std::iter::once(&o).chain(&scan.points) {
                for c in [p.x, p.y, p.z] {
                    w.write_all(&c.to_le_bytes())?;
                }
                farthest = farthest.max((p - o).norm());
            }
            let name = if scan.info.name == *input {
                input.clone()
            } else {
                format!("{input}: {}", scan.info.name)
            };
            eprintln!(
                "{name}: {} points, origin {},{},{}, farthest {farthest:.3} m",
                scan.points.len(),
                o.x,
                o.y,
                o.z
            );
        }
    }
    w.into_inner().map_err(|e| e.into_error())?.commit()?;
    Ok(())
}
