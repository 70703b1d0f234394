//! CLI tests of `rmap insert`.

#[allow(unused_imports)]
use crate::util::*;
