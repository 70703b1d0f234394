//! Arbitrary text into the rectangle readers (`read_rects_csv`, `read_rects_json`) and the
//! polygon readers (`polygons_from_csv`, `polygons_from_json`) of rmap-io.
//! Byte 0 picks the reader. Loaded rectangles must be finite with min <= max.
#![no_main]

use std::path::Path;

use rmap_io::{polygons_from_csv, polygons_from_json, read_rects_csv, read_rects_json};

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let Some((&which, body)) = data.split_first() else { return };
    let path = Path::new(rmap_fuzz::NAME);
    let text = String::from_utf8_lossy(body);
    match which % 4 {
        0 | 1 => {
            let r = if which % 4 == 0 {
                read_rects_csv(body, path)
            } else {
                read_rects_json(body, path)
            };
            match r {
                Ok(rects) => {
                    for b in &rects {
                        let (lo, hi) = (b.min, b.max);
                        assert!(
                            [lo.x, lo.y, lo.z, hi.x, hi.y, hi.z].iter().all(|v| v.is_finite()),
                            "non-finite rectangle {b:?}"
                        );
                        assert!(lo.x <= hi.x && lo.y <= hi.y && lo.z <= hi.z, "min > max: {b:?}");
                    }
                }
                Err(e) => rmap_fuzz::check_error(&e),
            }
        }
        k => {
            let r = if k == 2 {
                polygons_from_csv(&text, path)
            } else {
                polygons_from_json(&text, path)
            };
            if let Err(e) = r {
                rmap_fuzz::check_error(&e);
            }
        }
    }
});
