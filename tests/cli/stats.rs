//! CLI tests of `rmap stats`.

#[allow(unused_imports)]
use crate::util::*;
