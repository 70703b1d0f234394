//! rmap-approx (work in progress).
