//! Small pieces shared by the binary backends (PLY, PCD): reading a text header up to
//! its last line, filling buffers, and decoding fixed-size numbers of any type.

use std::io::{BufRead, Read};

use crate::reader::Ctx;
use crate::{Location, Result};

/// A header larger than this is not a header (a binary file given as text, say).
const MAX_HEADER_BYTES: usize = 1 << 20;

/// A text header read up to and including its last line.
pub(crate) struct HeaderText {
    /// The header's bytes, newlines included.
    pub(crate) bytes: Vec<u8>,
    /// Lines in the header (the body's first line is `lines + 1`).
    pub(crate) lines: u64,
}

impl HeaderText {
    /// The 1-based line `n` of the header, without its line break, as text.
    pub(crate) fn line(&self, n: u64) -> Option<String> {
        let line = self.bytes.split(|&b| b == b'\n').nth(n.checked_sub(1)? as usize)?;
        Some(String::from_utf8_lossy(line).trim_end_matches('\r').to_owned())
    }
}

/// Read header lines until `is_last` says a line ends the header.
///
/// Errors name the byte where the input ended, or say the header is too long or
/// holds binary data (which is what a binary file given in the wrong format looks like).
pub(crate) fn read_header(
    read: &mut dyn BufRead,
    ctx: &Ctx,
    what: &str,
    is_last: impl Fn(&str) -> bool,
) -> Result<HeaderText> {
    let mut bytes = Vec::with_capacity(1024);
    let mut lines = 0u64;
    loop {
        let start = bytes.len();
        let n = read
            .take((MAX_HEADER_BYTES + 1 - start) as u64)
            .read_until(b'\n', &mut bytes)
            .map_err(|e| ctx.io(e))?;
        if n == 0 {
            let msg = if bytes.is_empty() {
                "empty file".to_owned()
            } else {
                format!("truncated {what} header: the input ends before its last line")
            };
            return Err(ctx.invalid(Location::Byte(bytes.len() as u64), msg));
        }
        lines += 1;
        let line = &bytes[start..];
        if line.contains(&0) || std::str::from_utf8(line).is_err() {
            return Err(ctx.invalid(
                Location::Line(lines),
                format!("binary data in the {what} header (not a {what} file? see --input-format)"),
            ));
        }
        if bytes.len() > MAX_HEADER_BYTES {
            return Err(ctx.invalid(
                Location::Line(lines),
                format!(
                    "no end of the {what} header within {MAX_HEADER_BYTES} bytes (1 MiB; not a {what} file?)"
                ),
            ));
        }
        let text = String::from_utf8_lossy(line);
        if is_last(text.trim()) {
            return Ok(HeaderText { bytes, lines });
        }
    }
}

/// The most bytes a backend reads into its record buffer at once: with wide records
/// (a header may declare thousands of properties) a chunk holds fewer points instead
/// of a buffer of gigabytes.
pub(crate) const MAX_BUFFER_BYTES: usize = 1 << 23;

/// How many records of `size` bytes to read at once, at most `want`, at least one.
pub(crate) fn records_per_read(want: u64, size: usize) -> u64 {
    want.min((MAX_BUFFER_BYTES / size.max(1)) as u64).max(1)
}

/// Fill `buf` as far as the stream allows; returns the bytes read (short only at the end).
pub(crate) fn read_full(read: &mut dyn Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match read.read(&mut buf[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(n)
}

/// Skip `n` bytes of a stream; returns how many were there.
pub(crate) fn skip(read: &mut dyn Read, n: u64) -> std::io::Result<u64> {
    std::io::copy(&mut read.take(n), &mut std::io::sink())
}

/// Read a stream to its end: how many bytes were left, and whether they were all zero
/// (PCL pads binary_compressed files with zeros). Memory: one buffer of the stream's.
pub(crate) fn rest_of(read: &mut dyn BufRead) -> std::io::Result<(u64, bool)> {
    let (mut n, mut zero) = (0u64, true);
    loop {
        let buf = match read.fill_buf() {
            Ok([]) => return Ok((n, zero)),
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(e) => return Err(e),
        };
        zero = zero && buf.iter().all(|&b| b == 0);
        let k = buf.len();
        n += k as u64;
        read.consume(k);
    }
}

/// A fixed-size number type in a binary record.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    I64,
    U64,
    F32,
    F64,
}

impl Scalar {
    /// Bytes one value takes.
    pub(crate) fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::I64 | Scalar::U64 | Scalar::F64 => 8,
        }
    }

    /// Decode the value at the start of `bytes` (zero if `bytes` is too short, which the
    /// callers rule out by sizing records from the header).
    #[inline]
    pub(crate) fn decode(self, bytes: &[u8], big_endian: bool) -> f64 {
        macro_rules! num {
            ($t:ty) => {{
                const N: usize = std::mem::size_of::<$t>();
                let mut a = [0u8; N];
                if let Some(s) = bytes.get(..N) {
                    a.copy_from_slice(s);
                }
                if big_endian {
                    <$t>::from_be_bytes(a) as f64
                } else {
                    <$t>::from_le_bytes(a) as f64
                }
            }};
        }
        match self {
            Scalar::I8 => num!(i8),
            Scalar::U8 => num!(u8),
            Scalar::I16 => num!(i16),
            Scalar::U16 => num!(u16),
            Scalar::I32 => num!(i32),
            Scalar::U32 => num!(u32),
            Scalar::I64 => num!(i64),
            Scalar::U64 => num!(u64),
            Scalar::F32 => num!(f32),
            Scalar::F64 => num!(f64),
        }
    }

    /// Decode an integer count (for PLY list lengths); `None` if negative or not an integer type.
    pub(crate) fn decode_count(self, bytes: &[u8], big_endian: bool) -> Option<u64> {
        let v = self.decode(bytes, big_endian);
        match self {
            Scalar::F32 | Scalar::F64 => None,
            _ if v < 0.0 => None,
            _ => Some(v as u64),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decodes_every_type_both_endians() {
        assert_eq!(Scalar::I8.decode(&[0xff], false), -1.0);
        assert_eq!(Scalar::U16.decode(&[0x01, 0x02], false), 513.0);
        assert_eq!(Scalar::U16.decode(&[0x01, 0x02], true), 258.0);
        assert_eq!(Scalar::F32.decode(&1.5f32.to_be_bytes(), true), 1.5);
        assert_eq!(Scalar::F64.decode(&(-2.25f64).to_le_bytes(), false), -2.25);
        assert_eq!(Scalar::I32.decode(&(-7i32).to_le_bytes(), false), -7.0);
        assert_eq!(Scalar::I16.decode_count(&(-1i16).to_le_bytes(), false), None);
        assert_eq!(Scalar::U8.decode_count(&[3], false), Some(3));
        // Too short never panics.
        assert_eq!(Scalar::F64.decode(&[1, 2], false), 0.0);
    }
}
