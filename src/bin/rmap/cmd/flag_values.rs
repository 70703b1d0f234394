//! The parsers of flag values (`--scan-range A..B`, `--origin X,Y,Z`, `--clamp MIN,MAX`):
//! functions of a string alone, in a module of their own so that the `cli_values` fuzz target
//! includes them by path without the rest of the binary.

use std::ops::Range;

/// Parse `A..B`, `A..=B` or a single scan number `A`.
pub fn parse_range(s: &str) -> Result<Range<usize>, String> {
    let num =
        |t: &str| t.trim().parse::<usize>().map_err(|_| format!("{t:?} is not a scan number"));
    // `A..=B` and `A` end one past their last scan: past usize::MAX there is none.
    let past = |t: &str| {
        num(t)?.checked_add(1).ok_or_else(|| format!("{t:?} is past the last scan number"))
    };
    let r = if let Some((a, b)) = s.split_once("..=") {
        num(a)?..past(b)?
    } else if let Some((a, b)) = s.split_once("..") {
        num(a)?..num(b)?
    } else {
        num(s)?..past(s)?
    };
    if r.start >= r.end {
        return Err(format!("the range {s:?} holds no scan"));
    }
    Ok(r)
}

/// Clamping probabilities `MIN,MAX` (`--clamp`): two numbers; the sensor model's
/// `validate` (`SensorModelArgs::apply`) checks their range and order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Clamp {
    /// The lowest probability a cell keeps.
    pub min: f64,
    /// The highest probability a cell keeps.
    pub max: f64,
}

/// Parse `--clamp MIN,MAX`.
pub fn parse_clamp(s: &str) -> Result<Clamp, String> {
    let v = parse_floats(s, 2)?;
    Ok(Clamp { min: v[0], max: v[1] })
}

/// Parse `x,y,z` (three finite numbers).
pub fn parse_vec3(s: &str) -> Result<[f64; 3], String> {
    let v = parse_floats(s, 3)?;
    Ok([v[0], v[1], v[2]])
}

/// Parse exactly `n` comma-separated finite numbers.
pub fn parse_floats(s: &str, n: usize) -> Result<Vec<f64>, String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|t| t.trim().parse::<f64>().map_err(|_| format!("{t:?} is not a number")))
        .collect::<Result<_, _>>()?;
    if v.len() != n {
        return Err(format!("expected {n} comma-separated numbers, got {}", v.len()));
    }
    if v.iter().any(|x| !x.is_finite()) {
        return Err("numbers must be finite".to_owned());
    }
    Ok(v)
}
