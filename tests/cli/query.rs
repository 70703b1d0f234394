//! CLI tests of `rmap query`.

#[allow(unused_imports)]
use crate::util::*;
