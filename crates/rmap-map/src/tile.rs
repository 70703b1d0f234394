//! Tiles: the key space cut into `N` parts by a fixed-depth key prefix, so that
//! independent processes each build the cells of one part (`rmap insert --tile I/N`) and
//! `rmap merge` puts the parts together exactly.
//!
//! The key space is the cube of `2^21` cells per axis around the grid's origin (the map's
//! offset). A tile of the `octants` split at depth `d` (`N = 8^d`) is a node of the octree
//! at depth `d`: tile `I`'s base-8 digits are the child indices from the root (bit 0 of a
//! digit x, bit 1 y, bit 2 z: the top `d` digits of the key's Morton code). A tile of the
//! `xy` split at depth `d` (`N = 4^d`) is a column through all heights: the top `d` bits of
//! the unsigned x and y keys, `I = y_prefix · 2^d + x_prefix`. Depths run 1 to
//! [`MAX_TILE_DEPTH`], so a tile is always whole 8³ update blocks.

use rmap_geom::{CellKey, KEY_BITS};

use crate::scan::BLOCK_LEVEL;

/// The deepest split: tiles of at least one 8³ update block.
pub const MAX_TILE_DEPTH: u32 = KEY_BITS - BLOCK_LEVEL;

/// How the key space is cut (`--tile-split`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum TileSplit {
    /// Octree nodes at depth `d`: `N = 8^d`.
    #[default]
    Octants,
    /// Columns through all heights, the top `d` bits of x and y: `N = 4^d` (flat maps).
    Xy,
}

flag_names!(TileSplit, "tile split", { Octants => "xyz", Xy => "xy" });

impl TileSplit {
    /// Bits of the tile index per level of depth: 3 or 2.
    fn bits(self) -> u32 {
        match self {
            TileSplit::Octants => 3,
            TileSplit::Xy => 2,
        }
    }
}

/// One tile: index `I` of `N` under a split.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Tile {
    index: u64,
    depth: u32,
    split: TileSplit,
}

impl Tile {
    /// Tile `index` of `count` (`I/N`, `I` from 0): `count` must be a power of 8 (octants)
    /// or 4 (xy) above 1 and at most that power at [`MAX_TILE_DEPTH`], `index < count`.
    pub fn new(index: u64, count: u64, split: TileSplit) -> Result<Tile, String> {
        let base = 1u64 << split.bits();
        let depth = (1..=MAX_TILE_DEPTH).find(|&d| 1u128 << (split.bits() * d) == count as u128);
        let Some(depth) = depth else {
            return Err(format!(
                "{count} tiles: the {split} split takes a power of {base} from {base} to {base}^{MAX_TILE_DEPTH}"
            ));
        };
        if index >= count {
            return Err(format!("tile {index} of {count}: tiles are numbered 0 to {}", count - 1));
        }
        Ok(Tile { index, depth, split })
    }

    /// Parse `I/N`.
    pub fn parse(s: &str, split: TileSplit) -> Result<Tile, String> {
        let Some((i, n)) = s.split_once('/') else {
            return Err(format!("{s:?} is not I/N (e.g. 3/8)"));
        };
        let num = |t: &str| {
            t.trim().parse::<u64>().map_err(|_| format!("{t:?} in {s:?} is not a whole number"))
        };
        Tile::new(num(i)?, num(n)?, split)
    }

    /// The tile's index `I`.
    pub fn index(&self) -> u64 {
        self.index
    }

    /// The number of tiles `N`.
    pub fn count(&self) -> u64 {
        1 << (self.split.bits() * self.depth)
    }

    /// The prefix depth `d`.
    pub fn depth(&self) -> u32 {
        self.depth
    }

    /// The split.
    pub fn split(&self) -> TileSplit {
        self.split
    }

    /// The index of the tile of this split and depth that holds `key`.
    #[inline]
    pub fn index_of(&self, key: CellKey) -> u64 {
        let shift = KEY_BITS - self.depth;
        match self.split {
            TileSplit::Octants => key.morton() >> (3 * shift),
            TileSplit::Xy => {
                let [x, y, _] = key.unsigned();
                ((y >> shift) as u64) << self.depth | (x >> shift) as u64
            }
        }
    }

    /// True when `key` lies in this tile.
    #[inline]
    pub fn contains(&self, key: CellKey) -> bool {
        self.index_of(key) == self.index
    }

    /// True when the 8³ update block of Morton code `code` (a cell's code `>> 9`) lies in
    /// this tile (a block is never split: tiles are whole blocks).
    #[inline]
    pub fn contains_block(&self, code: u64) -> bool {
        self.contains(CellKey::from_morton(code << (3 * BLOCK_LEVEL)))
    }

    /// Another tile of the same split and depth.
    pub fn sibling(&self, index: u64) -> Option<Tile> {
        (index < self.count()).then_some(Tile { index, ..*self })
    }

    /// The code byte 15 of a map file holds: the depth, bit 7 set for the xy split.
    pub(crate) fn split_code(&self) -> u8 {
        self.depth as u8 | if self.split == TileSplit::Xy { 0x80 } else { 0 }
    }

    /// Inverse of [`Tile::split_code`] with the index.
    pub(crate) fn from_code(code: u8, index: u64) -> Result<Tile, String> {
        let split = if code & 0x80 != 0 { TileSplit::Xy } else { TileSplit::Octants };
        let depth = (code & 0x7f) as u32;
        if !(1..=MAX_TILE_DEPTH).contains(&depth) {
            return Err(format!(
                "tile split code {code}: depth {depth} is not 1 to {MAX_TILE_DEPTH}"
            ));
        }
        Tile::new(index, 1 << (split.bits() * depth), split)
    }
}

impl std::fmt::Display for Tile {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count())?;
        if self.split == TileSplit::Xy {
            write!(f, " (xy)")?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rmap_geom::{KEY_MAX, KEY_MIN};

    #[test]
    fn counts_indices_and_bad_values() {
        let t = Tile::parse("3/8", TileSplit::Octants).unwrap();
        assert_eq!((t.index(), t.count(), t.depth()), (3, 8, 1));
        assert_eq!(Tile::parse("63/64", TileSplit::Octants).unwrap().depth(), 2);
        assert_eq!(Tile::parse("5/16", TileSplit::Xy).unwrap().depth(), 2);
        for bad in ["8/8", "1/0", "0/1", "1/4", "1/16", "a/8", "3", "-1/8", "1/9"] {
            assert!(Tile::parse(bad, TileSplit::Octants).is_err(), "{bad}");
        }
        assert!(Tile::parse("1/8", TileSplit::Xy).is_err());
        assert!(Tile::parse("4/4", TileSplit::Xy).is_err());
        assert!(Tile::new(0, 1 << 57, TileSplit::Octants).is_err(), "deeper than a block");
        assert!(Tile::new(0, 1 << 54, TileSplit::Octants).is_ok());
    }

    #[test]
    fn octant_tiles_are_octree_children_and_partition_keys() {
        // Depth 1: x bit 0, y bit 1, z bit 2 of the sign of each key (unsigned top bit).
        let t = |k: CellKey| Tile::new(0, 8, TileSplit::Octants).unwrap().index_of(k);
        assert_eq!(t(CellKey::new(-1, -1, -1)), 0);
        assert_eq!(t(CellKey::new(0, -1, -1)), 1);
        assert_eq!(t(CellKey::new(-5, 7, -1)), 2);
        assert_eq!(t(CellKey::new(0, 0, 0)), 7);
        assert_eq!(t(CellKey::new(KEY_MAX, KEY_MIN, KEY_MAX)), 5);
        // Every key is in exactly one tile of 64.
        let tiles: Vec<Tile> =
            (0..64).map(|i| Tile::new(i, 64, TileSplit::Octants).unwrap()).collect();
        for k in [
            CellKey::new(0, 0, 0),
            CellKey::new(-300_000, 600_000, 12),
            CellKey::new(KEY_MIN, 3, KEY_MAX),
        ] {
            assert_eq!(tiles.iter().filter(|t| t.contains(k)).count(), 1);
        }
    }

    #[test]
    fn xy_tiles_ignore_height_and_blocks_follow_cells() {
        let t = Tile::new(0, 16, TileSplit::Xy).unwrap();
        let a = CellKey::new(-400_000, 100, KEY_MIN);
        let b = CellKey::new(-400_000, 100, KEY_MAX);
        assert_eq!(t.index_of(a), t.index_of(b));
        // x quarter 1 (from -2^19), y quarter 2 (from 0).
        assert_eq!(t.index_of(a), 2 * 4 + 1);
        for k in [a, b, CellKey::new(7, -8, 9)] {
            let mine = Tile::new(t.index_of(k), 16, TileSplit::Xy).unwrap();
            assert!(mine.contains_block(k.morton() >> 9));
        }
    }

    #[test]
    fn file_codes_round_trip() {
        for t in [
            Tile::new(5, 8, TileSplit::Octants).unwrap(),
            Tile::new(200, 256, TileSplit::Xy).unwrap(),
        ] {
            assert_eq!(Tile::from_code(t.split_code(), t.index()).unwrap(), t);
        }
        assert!(Tile::from_code(0, 0).is_err());
        assert!(Tile::from_code(1, 8).is_err());
    }
}
