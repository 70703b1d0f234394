//! CLI tests of `rmap approximate3d`.

#[allow(unused_imports)]
use crate::util::*;
