//! CLI tests of `rmap compare`.

#[allow(unused_imports)]
use crate::util::*;
