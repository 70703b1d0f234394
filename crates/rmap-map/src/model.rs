//! The sensor model: log-odds occupancy with clamping (OctoMap's defaults).

use crate::{Error, Result};

/// Log-odds of a probability, `ln(p / (1 − p))`, rounded to `f32` as OctoMap stores it.
#[inline]
pub fn logodds(p: f64) -> f32 {
    (p / (1.0 - p)).ln() as f32
}

/// Probability of a log-odds value, `1 − 1/(1 + e^l)` (OctoMap's `probability`).
#[inline]
pub fn probability(l: f32) -> f64 {
    1.0 - 1.0 / (1.0 + (l as f64).exp())
}

/// A log-odds read from a file, with -0.0 made 0.0. They are one value, but a structure
/// that merges equal cells (the octree prunes eight equal children and expands one on
/// saving) would write one bit pattern for both, and the map's bytes would depend on the
/// structure. Insertion never makes -0.0 (`x + -x` is 0.0); another tool's file may hold it.
#[inline]
pub(crate) fn read_log_odds(v: f32) -> f32 {
    v + 0.0
}

/// The state of a cell.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum CellState {
    /// Log-odds at or above the occupancy threshold.
    Occupied,
    /// Log-odds below the threshold.
    Free,
    /// Never observed.
    Unknown,
}

impl CellState {
    /// `occupied`, `free` or `unknown`.
    pub fn as_str(self) -> &'static str {
        match self {
            CellState::Occupied => "occupied",
            CellState::Free => "free",
            CellState::Unknown => "unknown",
        }
    }
}

impl std::fmt::Display for CellState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// One log-odds update: add `delta`, then clamp to `[min, max]`. An unknown cell starts at 0.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Update {
    /// Added to the cell's log-odds.
    pub delta: f32,
    /// Lower clamp.
    pub min: f32,
    /// Upper clamp.
    pub max: f32,
}

impl Update {
    /// The new log-odds of a cell whose current value is `old` (`None` = unknown).
    #[inline]
    pub fn apply(&self, old: Option<f32>) -> f32 {
        // OctoMap: addValue, then clamp (in f32). Two selects, the upper bound first: the
        // same value for every `v` (NaN included) as OctoMap's `if v < min .. else if v >
        // max`, written so that it compiles without a branch (whether a cell is at a bound
        // changes from cell to cell).
        let v = old.unwrap_or(0.0) + self.delta;
        let v = if v > self.max { self.max } else { v };
        if v < self.min { self.min } else { v }
    }
}

/// The inverse sensor model: hit and miss probabilities, clamping, occupancy threshold.
///
/// Defaults are OctoMap's: `p_hit 0.7`, `p_miss 0.4`, clamping `0.1192 … 0.971`,
/// occupied at `p ≥ 0.5`. [`SensorModel::thesis`] uses the thesis's clamping `0.05 … 0.95`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorModel {
    /// Probability that a cell holding a scan endpoint is occupied.
    pub p_hit: f64,
    /// Probability that a cell a ray passes through is occupied.
    pub p_miss: f64,
    /// Lower clamping probability.
    pub clamp_min: f64,
    /// Upper clamping probability.
    pub clamp_max: f64,
    /// A cell is occupied when its probability is at least this.
    pub occupied_threshold: f64,
}

impl Default for SensorModel {
    fn default() -> Self {
        SensorModel {
            p_hit: 0.7,
            p_miss: 0.4,
            clamp_min: 0.1192,
            clamp_max: 0.971,
            occupied_threshold: 0.5,
        }
    }
}

impl SensorModel {
    /// OctoMap's defaults (same as [`Default`]).
    pub fn octomap() -> Self {
        Self::default()
    }

    /// The thesis's model: OctoMap's hit/miss with clamping `0.05 … 0.95`.
    pub fn thesis() -> Self {
        SensorModel { clamp_min: 0.05, clamp_max: 0.95, ..Self::default() }
    }

    /// Check every probability: all in (0, 1), `p_miss < 0.5 < p_hit`,
    /// `clamp_min < occupied_threshold ≤ clamp_max` is not required, but `clamp_min < clamp_max` is.
    pub fn validate(&self) -> Result<()> {
        let check = |name: &'static str, p: f64| {
            if p > 0.0 && p < 1.0 {
                Ok(())
            } else {
                Err(Error::InvalidParameter { name, reason: format!("{p} is not in (0, 1)") })
            }
        };
        check("p-hit", self.p_hit)?;
        check("p-miss", self.p_miss)?;
        check("clamp", self.clamp_min)?;
        check("clamp", self.clamp_max)?;
        check("occupied-threshold", self.occupied_threshold)?;
        if self.p_hit <= 0.5 {
            return Err(Error::InvalidParameter {
                name: "p-hit",
                reason: format!("{} must be above 0.5 (a hit must raise occupancy)", self.p_hit),
            });
        }
        if self.p_miss >= 0.5 {
            return Err(Error::InvalidParameter {
                name: "p-miss",
                reason: format!("{} must be below 0.5 (a miss must lower occupancy)", self.p_miss),
            });
        }
        if self.clamp_min >= self.clamp_max {
            return Err(Error::InvalidParameter {
                name: "clamp",
                reason: format!("min {} must be below max {}", self.clamp_min, self.clamp_max),
            });
        }
        Ok(())
    }

    /// Log-odds added by a hit.
    pub fn hit_log(&self) -> f32 {
        logodds(self.p_hit)
    }

    /// Log-odds added by a miss (negative).
    pub fn miss_log(&self) -> f32 {
        logodds(self.p_miss)
    }

    /// Lower clamp in log-odds.
    pub fn min_log(&self) -> f32 {
        logodds(self.clamp_min)
    }

    /// Upper clamp in log-odds.
    pub fn max_log(&self) -> f32 {
        logodds(self.clamp_max)
    }

    /// Occupancy threshold in log-odds.
    pub fn threshold_log(&self) -> f32 {
        logodds(self.occupied_threshold)
    }

    /// The update of a hit.
    pub fn hit(&self) -> Update {
        Update { delta: self.hit_log(), min: self.min_log(), max: self.max_log() }
    }

    /// The update of a miss.
    pub fn miss(&self) -> Update {
        Update { delta: self.miss_log(), min: self.min_log(), max: self.max_log() }
    }

    /// The state of a cell of log-odds `l` (`None` = unknown).
    #[inline]
    pub fn state(&self, l: Option<f32>) -> CellState {
        match l {
            None => CellState::Unknown,
            Some(l) if l >= self.threshold_log() => CellState::Occupied,
            Some(_) => CellState::Free,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn octomap_log_odds() {
        let m = SensorModel::default();
        assert!((m.hit_log() - 0.847_298).abs() < 1e-5);
        assert!((m.miss_log() + 0.405_465).abs() < 1e-5);
        assert!((m.min_log() + 2.0).abs() < 1e-3);
        assert!((m.max_log() - 3.511_3).abs() < 1e-3);
        assert_eq!(m.threshold_log(), 0.0);
        assert!((probability(m.hit_log()) - 0.7).abs() < 1e-6);
    }

    #[test]
    fn clamping_saturates_both_ways() {
        let m = SensorModel::default();
        let (hit, miss) = (m.hit(), m.miss());
        let mut v = None;
        for _ in 0..20 {
            v = Some(hit.apply(v));
        }
        assert_eq!(v, Some(m.max_log()));
        let mut w = None;
        for _ in 0..20 {
            w = Some(miss.apply(w));
        }
        assert_eq!(w, Some(m.min_log()));
        // One miss after saturation moves off the clamp by exactly the miss.
        assert_eq!(miss.apply(v), m.max_log() + m.miss_log());
        let t = SensorModel::thesis();
        assert!((probability(t.max_log()) - 0.95).abs() < 1e-6);
    }

    #[test]
    fn states_and_validation() {
        let m = SensorModel::default();
        assert_eq!(m.state(None), CellState::Unknown);
        assert_eq!(m.state(Some(0.0)), CellState::Occupied);
        assert_eq!(m.state(Some(-0.01)), CellState::Free);
        assert!(m.validate().is_ok());
        assert!(SensorModel { p_hit: 1.0, ..m }.validate().is_err());
        assert!(SensorModel { p_miss: 0.6, ..m }.validate().is_err());
        assert!(SensorModel { clamp_min: 0.9, clamp_max: 0.2, ..m }.validate().is_err());
        assert!(SensorModel { p_hit: f64::NAN, ..m }.validate().is_err());
    }
}
