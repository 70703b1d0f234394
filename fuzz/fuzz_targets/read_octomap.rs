//! Arbitrary bytes as an OctoMap `.bt` / `.ot` file (`rmap_io::read_octomap`): no panic, a
//! one-line error naming the input, or a tree that, written and read again, writes the same
//! bytes (a tree rmap accepts is one it can write and read back).
#![no_main]

use rmap_io::{OctomapFormat, OctomapTree};

fn write(tree: &OctomapTree, format: OctomapFormat) -> Vec<u8> {
    let mut out = Vec::new();
    match format {
        OctomapFormat::Full => tree.write_ot(&mut out),
        // A `.bt` reads back with leaves at the clamping bounds: occupied is ≥ 0.
        OctomapFormat::Binary => tree.write_bt(0.0, &mut out),
    }
    out
}

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    match rmap_io::read_octomap(data, rmap_fuzz::NAME) {
        Ok((tree, format)) => {
            let once = write(&tree, format);
            let (back, _) =
                rmap_io::read_octomap(&once, rmap_fuzz::NAME).expect("rmap cannot read what it wrote");
            assert!(write(&back, format) == once, "a tree read back writes different bytes");
        }
        Err(e) => rmap_fuzz::check_error(&e),
    }
});
