//! Arbitrary bytes into the ply reader (Format::Ply) from a stream; see rmap_fuzz::read_stream.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| rmap_fuzz::read_stream(data, rmap_io::Format::Ply));
