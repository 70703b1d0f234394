//! Decimal numbers of text point files, correctly rounded.
//!
//! Nearly every coordinate in a scan file is a short plain decimal (`-12.3456`). Those take a
//! fast path that is exact by construction: at most 19 digits whose value is at most 2^53,
//! with at most 22 after the point, make a mantissa and a power of ten that are both exact as
//! `f64`, so one division gives the correctly rounded value (Clinger's fast path, the one
//! fast-float2 also starts from, without its general scanner around it). Everything else —
//! an exponent, more digits, `inf`, `nan`, a `+`, a bare `.5` or `5.` — goes to fast-float2,
//! so the value and the length read are fast-float2's in every case (a property test compares
//! the two on generated numbers).

/// Exact powers of ten as `f64`: 10^22 is the largest one.
const POW10: [f64; 23] = [
    1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15, 1e16,
    1e17, 1e18, 1e19, 1e20, 1e21, 1e22,
];

/// The number at the start of `bytes` and how many bytes it takes, as
/// `fast_float2::parse_partial` reads it; `None` where that finds no number.
#[inline]
pub(crate) fn parse_partial(bytes: &[u8]) -> Option<(f64, usize)> {
    match plain_decimal(bytes) {
        Some(r) => Some(r),
        None => fast_float2::parse_partial::<f64, _>(bytes).ok(),
    }
}

/// A whole field as a number (`None` unless all of it is one), as `fast_float2::parse`.
#[inline]
pub(crate) fn parse(field: &[u8]) -> Option<f64> {
    match plain_decimal(field) {
        Some((v, n)) if n == field.len() => Some(v),
        _ => fast_float2::parse(field).ok(),
    }
}

/// `-?digits(.digits)?` not followed by an exponent, when its value is exact to compute
/// (see the module comment); `None` hands the text to fast-float2.
#[inline]
fn plain_decimal(s: &[u8]) -> Option<(f64, usize)> {
    let negative = s.first() == Some(&b'-');
    let mut i = usize::from(negative);
    // One pass; past 19 digits the mantissa wraps, and the count below refuses it.
    let mut mantissa = 0u64;
    let mut digits = |i: &mut usize| {
        let start = *i;
        while let Some(&b) = s.get(*i) {
            let d = b.wrapping_sub(b'0');
            if d > 9 {
                break;
            }
            mantissa = mantissa.wrapping_mul(10).wrapping_add(u64::from(d));
            *i += 1;
        }
        *i - start
    };
    let whole = digits(&mut i);
    let mut fraction = 0;
    if s.get(i) == Some(&b'.') {
        i += 1;
        fraction = digits(&mut i);
        if fraction == 0 {
            return None;
        }
    }
    let exponent = matches!(s.get(i), Some(b'e' | b'E'));
    if whole == 0 || whole + fraction > 19 || exponent || mantissa > 1 << 53 {
        return None;
    }
    let v = mantissa as f64 / *POW10.get(fraction)?;
    Some((if negative { -v } else { v }, i))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn same(text: &str) {
        let b = text.as_bytes();
        let ours = parse_partial(b).map(|(v, n)| (v.to_bits(), n));
        let theirs = fast_float2::parse_partial::<f64, _>(b).ok().map(|(v, n)| (v.to_bits(), n));
        assert_eq!(ours, theirs, "parse_partial of {text:?}");
        let ours = parse(b).map(f64::to_bits);
        let theirs = fast_float2::parse::<f64, _>(b).ok().map(f64::to_bits);
        assert_eq!(ours, theirs, "parse of {text:?}");
    }

    #[test]
    fn edges_read_as_fast_float2_reads_them() {
        for t in [
            "0",
            "-0",
            "-0.0",
            "5.",
            ".5",
            "-.5",
            "+5",
            "1e5",
            "1.5e-3",
            "1.5E",
            "1.2.3",
            "9007199254740992",
            "9007199254740993",
            "0.0000000000000000000001",
            "0.00000000000000000000001",
            "1234567890123456789",
            "12345678901234567890",
            "inf",
            "nan",
            "-",
            ".",
            "",
            "12x",
            "3,4",
            "10.0996 -0.0662149",
            "-1.25;",
        ] {
            same(t);
        }
    }

    proptest! {
        #[test]
        fn generated_numbers_read_as_fast_float2_reads_them(
            t in "[-+]?[0-9]{0,21}(\\.[0-9]{0,24})?([eE][-+]?[0-9]{0,3})?[ ,;x.#]?[0-9]?"
        ) {
            same(&t);
        }
    }
}
