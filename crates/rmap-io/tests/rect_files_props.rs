//! The rectangle readers (`read_rects_csv`, `read_rects_json`) and the polygon readers
//! (`polygons_from_csv`, `polygons_from_json`) on arbitrary and mutated text: never a
//! panic; an error names the file; loaded rectangles are finite with min <= max.

use std::path::Path;

use proptest::prelude::*;
use rmap_io::{polygons_from_csv, polygons_from_json, read_rects_csv, read_rects_json};

const RECT_CSV: &str =
    "id,min_x,min_y,min_z,max_x,max_y,max_z\n0,0,0,0,1,1,1\n1,-2.5,0,1e3,-1,4,1001\n";
const RECT_JSON: &str = r#"{"rectangles": [{"bounds": {"min": [0, 0, 0], "max": [1, 1, 1]}}, {"bounds": {"min": [-2.5, 0, 1e3], "max": [-1, 4, 1001]}}]}"#;
const POLY_CSV: &str = "polygon,x,y,z\n0,0,0,0\n0,1,0,0\n0,1,1,0\n1,5,5,5\n1,6,5,5\n1,6,6,5\n";
const POLY_JSON: &str =
    r#"{"polygons": [{"vertices": [[0,0,0],[1,0,0],[1,1,0]]}, [[5,5,5],[6,5,5],[6,6,5]]]}"#;

fn check_all(text: &str) {
    let path = Path::new("fuzz.csv");
    let named = |e: rmap_io::Error| {
        let msg = e.to_string();
        assert!(msg.contains("fuzz.csv") && !msg.contains('\n'), "{msg}");
    };
    for r in [read_rects_csv(text.as_bytes(), path), read_rects_json(text.as_bytes(), path)] {
        match r {
            Ok(rects) => {
                for b in &rects {
                    let v = [b.min.x, b.min.y, b.min.z, b.max.x, b.max.y, b.max.z];
                    assert!(v.iter().all(|x| x.is_finite()), "non-finite rectangle {b:?}");
                    assert!(
                        b.min.x <= b.max.x && b.min.y <= b.max.y && b.min.z <= b.max.z,
                        "{b:?}"
                    );
                }
            }
            Err(e) => named(e),
        }
    }
    for r in [polygons_from_csv(text, path), polygons_from_json(text, path)] {
        if let Err(e) = r {
            named(e);
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_text(text in "[0-9a-z_,.\\-+e\n\\[\\]{}\":  ]{0,200}") {
        check_all(&text);
    }

    #[test]
    fn mutated_files(
        which in 0usize..4,
        edits in prop::collection::vec((0.0f64..1.0, prop::sample::select(b"0-.e,\n[]{}\"x9 ".to_vec())), 1..4),
    ) {
        let mut b = [RECT_CSV, RECT_JSON, POLY_CSV, POLY_JSON][which].as_bytes().to_vec();
        for (at, byte) in edits {
            let i = ((b.len() as f64) * at) as usize;
            let last = b.len() - 1;
            b[i.min(last)] = byte;
        }
        check_all(&String::from_utf8_lossy(&b));
    }
}

#[test]
fn seeds_load() {
    let path = Path::new("seed");
    assert_eq!(read_rects_csv(RECT_CSV.as_bytes(), path).unwrap().len(), 2);
    assert_eq!(read_rects_json(RECT_JSON.as_bytes(), path).unwrap().len(), 2);
    assert_eq!(polygons_from_csv(POLY_CSV, path).unwrap().len(), 2);
    assert_eq!(polygons_from_json(POLY_JSON, path).unwrap().len(), 2);
}
