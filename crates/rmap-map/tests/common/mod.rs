//! Shared helpers of the integration tests: the real-data folder.

pub use rmap_testdata::data;
