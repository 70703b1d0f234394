//! Cell-for-cell comparison of any grid map against OctoMap's cells.

use crate::octomap::OctoCell;

/// One cell of the map being compared, by grid index (the cell covers `[i·res, (i+1)·res)`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridCell {
    /// Grid index per axis.
    pub index: [i64; 3],
    /// Log-odds occupancy.
    pub log_odds: f32,
}

/// How two cell sets differ. Examples are kept for the first few differences of each kind.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CellComparison {
    /// Cells present in both with log-odds within the tolerance.
    pub matching: usize,
    /// Cells present in both whose log-odds differ by more than the tolerance.
    pub value_mismatches: usize,
    /// Cells only in the compared map.
    pub only_ours: usize,
    /// Cells only in OctoMap.
    pub only_peer: usize,
    /// First value mismatches: (index, ours, peer).
    pub mismatch_examples: Vec<([i64; 3], f32, f32)>,
    /// First cells only in the compared map.
    pub only_ours_examples: Vec<GridCell>,
    /// First cells only in OctoMap.
    pub only_peer_examples: Vec<GridCell>,
}

impl CellComparison {
    /// Both hold the same cells with the same values.
    pub fn identical(&self) -> bool {
        self.value_mismatches == 0 && self.only_ours == 0 && self.only_peer == 0
    }
}

impl std::fmt::Display for CellComparison {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} matching, {} value mismatches, {} only ours, {} only OctoMap's",
            self.matching, self.value_mismatches, self.only_ours, self.only_peer
        )?;
        for (index, ours, peer) in &self.mismatch_examples {
            write!(f, "\n  {index:?}: ours {ours}, OctoMap {peer}")?;
        }
        for c in &self.only_ours_examples {
            write!(f, "\n  {:?}: only ours ({})", c.index, c.log_odds)?;
        }
        for c in &self.only_peer_examples {
            write!(f, "\n  {:?}: only OctoMap ({})", c.index, c.log_odds)?;
        }
        Ok(())
    }
}

const EXAMPLES: usize = 5;

/// Compares `ours` with OctoMap's `peer` cells (any order, no duplicates expected), keeping up
/// to five examples of each kind of difference. Log-odds match when within `tolerance`
/// (OctoMap stores f32 and sums updates in f32, so exact equality needs the same arithmetic).
pub fn compare_cells(ours: &[GridCell], peer: &[OctoCell], tolerance: f32) -> CellComparison {
    let mut a: Vec<GridCell> = ours.to_vec();
    let mut b: Vec<GridCell> = peer
        .iter()
        .map(|c| GridCell { index: c.index.map(i64::from), log_odds: c.log_odds })
        .collect();
    a.sort_unstable_by_key(|c| c.index);
    b.sort_unstable_by_key(|c| c.index);

    let mut out = CellComparison::default();
    let (mut i, mut j) = (0, 0);
    while i < a.len() || j < b.len() {
        let order = match (a.get(i), b.get(j)) {
            (Some(x), Some(y)) => x.index.cmp(&y.index),
            (Some(_), None) => std::cmp::Ordering::Less,
            _ => std::cmp::Ordering::Greater,
        };
        match (order, a.get(i), b.get(j)) {
            (std::cmp::Ordering::Equal, Some(x), Some(y)) => {
                if (x.log_odds - y.log_odds).abs() <= tolerance {
                    out.matching += 1;
                } else {
                    out.value_mismatches += 1;
                    if out.mismatch_examples.len() < EXAMPLES {
                        out.mismatch_examples.push((x.index, x.log_odds, y.log_odds));
                    }
                }
                i += 1;
                j += 1;
            }
            (std::cmp::Ordering::Less, Some(x), _) => {
                out.only_ours += 1;
                if out.only_ours_examples.len() < EXAMPLES {
                    out.only_ours_examples.push(*x);
                }
                i += 1;
            }
            (_, _, Some(y)) => {
                out.only_peer += 1;
                if out.only_peer_examples.len() < EXAMPLES {
                    out.only_peer_examples.push(*y);
                }
                j += 1;
            }
            _ => break,
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use rmap_geom::Point3;

    fn peer(index: [i32; 3], log_odds: f32) -> OctoCell {
        OctoCell {
            key: index.map(|i| (i + crate::octomap::KEY_OFFSET) as u16),
            index,
            center: Point3::origin(),
            log_odds,
        }
    }

    #[test]
    fn finds_every_kind_of_difference() {
        let ours = [
            GridCell { index: [0, 0, 0], log_odds: 0.85 },
            GridCell { index: [1, 0, 0], log_odds: -0.4 },
            GridCell { index: [5, 0, 0], log_odds: 1.0 },
        ];
        let theirs = [peer([1, 0, 0], -0.2), peer([0, 0, 0], 0.85), peer([-3, 0, 0], 0.5)];
        let c = compare_cells(&ours, &theirs, 1e-6);
        assert_eq!((c.matching, c.value_mismatches, c.only_ours, c.only_peer), (1, 1, 1, 1));
        assert_eq!(c.only_peer_examples[0].index, [-3, 0, 0]);
        assert_eq!(c.only_ours_examples[0].index, [5, 0, 0]);
        assert!(!c.identical());
    }

    #[test]
    fn identical_sets_are_identical() {
        let ours = [GridCell { index: [-1, 2, 3], log_odds: 0.5 }];
        let c = compare_cells(&ours, &[peer([-1, 2, 3], 0.5)], 0.0);
        assert!(c.identical());
        assert_eq!(c.matching, 1);
    }
}
