//! The value parsers of the binary's flags (src/bin/rmap/cmd/flag_values.rs, included by
//! path: the binary is no library, and running it per input is too slow): `--scans A..B`,
//! `--origin X,Y,Z` and friends. A parse that succeeds must give what the flag promises.
#![no_main]

#[allow(dead_code)]
#[path = "../../src/bin/rmap/cmd/flag_values.rs"]
mod common;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let Ok(s) = std::str::from_utf8(data) else { return };
    if let Ok(r) = common::parse_range(s) {
        assert!(r.start < r.end, "parse_range({s:?}) = {r:?} holds no scan");
    }
    if let Ok(v) = common::parse_vec3(s) {
        assert!(v.iter().all(|x| x.is_finite()), "parse_vec3({s:?}) = {v:?}");
    }
    for n in 0..5 {
        if let Ok(v) = common::parse_floats(s, n) {
            assert!(v.len() == n && v.iter().all(|x| x.is_finite()), "parse_floats({s:?}, {n})");
        }
    }
});
