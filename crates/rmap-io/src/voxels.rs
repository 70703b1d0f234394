//! Occupied cells as a PLY mesh of coloured cubes (MeshLab, CloudCompare).

use std::io::Write;
use std::path::Path;

use crate::atomic::AtomicFile;
use crate::error::{Error, Result};

/// One cube: its minimum corner, edge lengths and colour.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Voxel {
    /// Minimum corner (metres).
    pub min: [f64; 3],
    /// Edge lengths (metres).
    pub size: [f64; 3],
    /// RGB.
    pub color: [u8; 3],
}

/// Quads of a cube over its corners `dx | dy << 1 | dz << 2`, counter-clockwise seen from
/// outside.
const FACES: [[u32; 4]; 6] =
    [[0, 4, 6, 2], [1, 3, 7, 5], [0, 1, 5, 4], [2, 6, 7, 3], [0, 2, 3, 1], [4, 5, 7, 6]];

/// Write `voxels` as a binary little-endian PLY mesh (8 vertices, 6 quads each), atomically.
pub fn write_voxel_ply(path: &Path, voxels: &[Voxel]) -> Result<()> {
    let mut f = AtomicFile::create(path)?;
    write_voxel_ply_to(&mut f, voxels)?;
    f.commit()
}

/// [`write_voxel_ply`] into an output opened by the caller (who commits it).
pub fn write_voxel_ply_to(f: &mut AtomicFile, voxels: &[Voxel]) -> Result<()> {
    let name = f.name().to_owned();
    let n = voxels.len();
    let mut b = format!(
        "ply\nformat binary_little_endian 1.0\ncomment rmap occupied cells as cubes\n\
         element vertex {}\nproperty float x\nproperty float y\nproperty float z\n\
         property uchar red\nproperty uchar green\nproperty uchar blue\n\
         element face {}\nproperty list uchar int vertex_indices\nend_header\n",
        8 * n,
        6 * n
    )
    .into_bytes();
    b.reserve(n * (8 * 15 + 6 * 17));
    for v in voxels {
        for c in 0..8 {
            for a in 0..3 {
                let x = v.min[a] + if c >> a & 1 == 1 { v.size[a] } else { 0.0 };
                b.extend_from_slice(&(x as f32).to_le_bytes());
            }
            b.extend_from_slice(&v.color);
        }
    }
    for i in 0..n as u32 {
        for face in FACES {
            b.push(4);
            for c in face {
                b.extend_from_slice(&(8 * i + c).to_le_bytes());
            }
        }
    }
    f.write_all(&b).map_err(|e| Error::io(&name, e))
}

/// A blue → cyan → green → yellow → red ramp over `t` in `[0, 1]`.
pub fn ramp(t: f64) -> [u8; 3] {
    let t = if t.is_finite() { t.clamp(0.0, 1.0) } else { 0.0 };
    let stops: [[f64; 3]; 5] =
        [[0.0, 0.0, 1.0], [0.0, 1.0, 1.0], [0.0, 1.0, 0.0], [1.0, 1.0, 0.0], [1.0, 0.0, 0.0]];
    let x = t * 4.0;
    let i = (x.floor() as usize).min(3);
    let f = x - i as f64;
    [0, 1, 2].map(|k| ((stops[i][k] * (1.0 - f) + stops[i + 1][k] * f) * 255.0).round() as u8)
}
