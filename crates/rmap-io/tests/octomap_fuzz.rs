//! Property tests of the `.bt`/`.ot` readers: random trees round-trip, and flipped or cut
//! bytes of a valid file are an error or a tree — never a panic.

use proptest::prelude::*;
use rmap_io::{OctomapNode, OctomapTree, OctomapTreeId, read_octomap};

/// A random tree in pre-order from a stream of choices: masks, leaf values.
fn tree(seed: &[u8], depth_limit: u32) -> OctomapTree {
    let mut t = OctomapTree::new(OctomapTreeId::OcTree, 0.1);
    let mut it = seed.iter().copied().cycle();
    fn node(t: &mut OctomapTree, it: &mut impl Iterator<Item = u8>, depth: u32, limit: u32) {
        let b = it.next().unwrap_or(0);
        let mask =
            if depth < limit && !b.is_multiple_of(3) { it.next().unwrap_or(1).max(1) } else { 0 };
        let v = (b as f32 - 128.0) / 32.0;
        t.nodes.push(OctomapNode { log_odds: v, children: mask });
        for c in 0..8 {
            if mask >> c & 1 == 1 {
                node(t, it, depth + 1, limit);
            }
        }
    }
    node(&mut t, &mut it, 0, depth_limit);
    t
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn random_trees_round_trip(seed in proptest::collection::vec(any::<u8>(), 1..64), limit in 0u32..5) {
        let t = tree(&seed, limit);
        let mut ot = Vec::new();
        t.write_ot(&mut ot);
        let (back, _) = read_octomap(&ot, "t.ot").unwrap();
        prop_assert_eq!(&back, &t);
        let mut bt = Vec::new();
        t.write_bt(0.0, &mut bt);
        let (back, _) = read_octomap(&bt, "t.bt").unwrap();
        let masks = |t: &OctomapTree| t.nodes.iter().map(|n| n.children).collect::<Vec<_>>();
        prop_assert_eq!(masks(&back), masks(&t));
        // Each leaf keeps its state (but the root: a .bt codes only the root's children).
        for (a, b) in back.nodes.iter().zip(&t.nodes).skip(1) {
            if a.children == 0 {
                prop_assert_eq!(a.log_odds >= 0.0, b.log_odds >= 0.0);
            }
        }
        // Every cut of a file is an error.
        for f in [&ot, &bt] {
            let start = f.windows(5).position(|w| w == b"data\n").unwrap() + 5;
            for n in start..f.len() {
                prop_assert!(read_octomap(&f[..n], "cut").is_err());
            }
        }
    }

    #[test]
    fn flipped_bytes_never_panic(seed in proptest::collection::vec(any::<u8>(), 1..64), at in any::<usize>(), bit in 0u8..8) {
        let t = tree(&seed, 4);
        for bt in [false, true] {
            let mut b = Vec::new();
            if bt { t.write_bt(0.0, &mut b) } else { t.write_ot(&mut b) }
            let i = at % b.len();
            b[i] ^= 1 << bit;
            if let Err(e) = read_octomap(&b, "flip") {
                let e = e.to_string();
                prop_assert!(!e.contains('\n'), "{}", e);
            }
        }
    }
}
