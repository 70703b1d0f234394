//! rmap-io (work in progress).
