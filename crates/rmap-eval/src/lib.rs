//! rmap-eval (work in progress).
