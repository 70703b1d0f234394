//! The OctoMap peer (work in progress).
