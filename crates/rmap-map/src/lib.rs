//! rmap-map (work in progress).
