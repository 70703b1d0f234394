//! Arbitrary bytes into the riegl reader (Format::RieglTxt) from a stream; see rmap_fuzz::read_stream.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| rmap_fuzz::read_stream(data, rmap_io::Format::RieglTxt));
