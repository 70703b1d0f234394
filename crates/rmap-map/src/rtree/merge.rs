//! Changing the packed tree: a scan's (or a map file's) cells merged in Morton order, single
//! changes, and the leaves streamed back as 8³ blocks.

use rmap_geom::CellKey;

use super::packed::{Leaf, PackedTree};
use crate::model::Update;
use crate::scan::{BLOCK_LEVEL, ScanUpdate};

/// What a merged cell gets: a sensor update, or a value (loading a map file).
#[derive(Clone, Copy)]
pub(super) enum Change<'a> {
    Update(&'a Update),
    Set(f32),
}

impl Change<'_> {
    #[inline]
    pub(super) fn apply(self, old: Option<f32>) -> f32 {
        match self {
            Change::Update(u) => u.apply(old),
            Change::Set(v) => v,
        }
    }
}

impl PackedTree {
    /// Merges `incoming` (strictly increasing codes) into the cells: a known cell gets its
    /// change applied to its value, a new one is slotted in at its place. Then repacks.
    pub(super) fn merge<'a>(
        &mut self,
        incoming: impl Iterator<Item = (u64, Change<'a>)>,
        extra: usize,
    ) {
        let old = std::mem::take(&mut self.cells);
        let mut out: Vec<Leaf> = Vec::with_capacity(old.len() + extra);
        let mut i = 0;
        for (code, change) in incoming {
            while i < old.len() && old[i].code < code {
                out.push(old[i]);
                i += 1;
            }
            if i < old.len() && old[i].code == code {
                out.push(Leaf { code, value: change.apply(Some(old[i].value)) });
                i += 1;
            } else {
                out.push(Leaf { code, value: change.apply(None) });
            }
        }
        out.extend_from_slice(&old[i..]);
        drop(old);
        out.shrink_to_fit();
        self.cells = out;
        self.repack();
    }

    /// One cell changed or added (a single update: the new cell is slotted in and the boxes
    /// repacked, linear in the map; batches go through [`PackedTree::merge`]).
    pub(super) fn change_one(&mut self, key: CellKey, change: Change<'_>) -> f32 {
        if let Some(i) = self.find(key) {
            let v = change.apply(Some(self.cells[i].value));
            self.cells[i].value = v;
            return v;
        }
        let code = key.morton();
        let at = self.cells.partition_point(|c| c.code < code);
        let v = change.apply(None);
        self.cells.insert(at, Leaf { code, value: v });
        self.repack();
        v
    }
}

/// The cells of `scan` in increasing Morton code, with their change.
pub(super) fn scan_codes<'a>(
    scan: &'a ScanUpdate,
    hit: &'a Update,
    miss: &'a Update,
) -> impl Iterator<Item = (u64, Change<'a>)> + 'a {
    scan.blocks().iter().flat_map(move |b| {
        let base = b.code << (3 * BLOCK_LEVEL);
        (b.free | b.occupied).iter().map(move |bit| {
            let u = if b.occupied.contains(bit) { hit } else { miss };
            (base | bit as u64, Change::Update(u))
        })
    })
}
