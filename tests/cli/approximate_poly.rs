//! CLI tests of `rmap approximate_poly`.

#[allow(unused_imports)]
use crate::util::*;
