//! The fast path of the rate-CSV reader: plain CSV of numbers (no quotes, no blank lines,
//! every row as long as the header), read by a thread in blocks that end at line ends and
//! parsed on every core (rayon) as they come; each cell a plain decimal on the exact path
//! ([`plain_decimal`]) or else with `fast-float2` (both correctly rounded, as `str::parse`).
//!
//! It decides nothing about errors: anything it does not expect (a quote anywhere, a row
//! of another length, a cell that is not a finite number, an empty line) makes it give up,
//! and the careful reader (`csv.rs`'s `Table`, the `csv` crate) reads the file again and
//! names the place of the first problem. On a clean file both give the same numbers.

use std::io::Read;

use rayon::prelude::*;

/// Bytes per block (blocks end at a line end).
const BLOCK_BYTES: usize = 4 << 20;

/// The numbers of columns `want` (from 0, in that order) of every row of `body` (the text
/// after the header line), each row holding `columns` cells; `None` when `body` is not the
/// plain form (see the module doc). `progress(bytes_done)` is called as blocks finish.
pub(crate) fn columns(
    body: &[u8],
    columns: usize,
    want: &[usize],
    progress: &mut dyn FnMut(u64),
) -> Option<Vec<Vec<f64>>> {
    let mut src = body;
    let hint = body.len() as u64;
    read_columns(&mut src, hint, BLOCK_BYTES, columns, want, progress)
        .ok()
        .flatten()
}

/// As [`columns`], the text read from `src` (from the first row on) as it is parsed: a
/// thread reads blocks into a few buffers used again and again while the blocks before are
/// parsed on every core, so a file is neither held whole in memory nor waited for.
/// `size_hint` is the bytes expected (the columns are sized from it and the first blocks'
/// rows). An error of `src` is returned as it is.
pub(crate) fn columns_from(
    src: &mut (dyn Read + Send),
    size_hint: u64,
    columns: usize,
    want: &[usize],
    progress: &mut dyn FnMut(u64),
) -> std::io::Result<Option<Vec<Vec<f64>>>> {
    read_columns(src, size_hint, BLOCK_BYTES, columns, want, progress)
}

/// [`columns_from`] with blocks of about `block_bytes`.
fn read_columns(
    src: &mut (dyn Read + Send),
    size_hint: u64,
    block_bytes: usize,
    columns: usize,
    want: &[usize],
    progress: &mut dyn FnMut(u64),
) -> std::io::Result<Option<Vec<Vec<f64>>>> {
    if want.is_empty() || want.iter().any(|&c| c >= columns) {
        return Ok(None);
    }
    let threads = rayon::current_num_threads().max(1);
    std::thread::scope(|s| {
        // Blocks in order, at most a wave ahead of the parsing; their buffers come back.
        let (full_tx, full) = std::sync::mpsc::sync_channel(threads);
        let (free, free_rx) = std::sync::mpsc::channel::<Vec<u8>>();
        s.spawn(move || read_blocks(src, block_bytes, &full_tx, &free_rx));
        let mut out: Vec<Vec<f64>> = Vec::new();
        let (mut rows_done, mut bytes_done) = (0usize, 0u64);
        let mut wave: Vec<Vec<u8>> = Vec::with_capacity(threads);
        loop {
            while wave.len() < threads {
                match full.recv() {
                    Ok(block) => wave.push(block?),
                    Err(_) => break,
                }
            }
            if wave.is_empty() {
                break;
            }
            // Rows per block (lines; a last line without its `\n` counts); a block of text
            // that is not UTF-8 or holds a quote is not the plain form.
            let rows: Option<Vec<usize>> = wave
                .par_iter()
                .map(|b| {
                    let plain = memchr::memchr(b'"', b).is_none() && std::str::from_utf8(b).is_ok();
                    plain.then(|| {
                        memchr::memchr_iter(b'\n', b).count() + usize::from(!b.ends_with(b"\n"))
                    })
                })
                .collect();
            let Some(rows) = rows else {
                return Ok(None);
            };
            let wave_rows: usize = rows.iter().sum();
            let wave_bytes: u64 = wave.iter().map(|b| b.len() as u64).sum();
            if out.is_empty() {
                // Sized for the whole file from the first wave's rows per byte (zeroed
                // pages the parsing touches first, on every core); grown if short.
                let per_byte = wave_rows as f64 / wave_bytes.max(1) as f64;
                let rows = (size_hint as f64 * per_byte * 1.01) as usize + wave_rows + 1024;
                out = (0..want.len()).map(|_| vec![0.0; rows]).collect();
            }
            if out[0].len() < rows_done + wave_rows {
                let len = (2 * out[0].len()).max(rows_done + wave_rows);
                out.iter_mut().for_each(|c| c.resize(len, 0.0));
            }
            // Each block writes its numbers straight into its part of the columns.
            let mut parts: Vec<Vec<&mut [f64]>> = wave.iter().map(|_| Vec::new()).collect();
            for col in out.iter_mut() {
                let mut rest = &mut col[rows_done..rows_done + wave_rows];
                for (part, &r) in parts.iter_mut().zip(&rows) {
                    let (mine, tail) = rest.split_at_mut(r);
                    part.push(mine);
                    rest = tail;
                }
            }
            let ok = wave
                .par_iter()
                .zip(parts.par_iter_mut())
                .all(|(b, cols)| block(b, columns, want, cols).is_some());
            if !ok {
                return Ok(None);
            }
            rows_done += wave_rows;
            bytes_done += wave_bytes;
            progress(bytes_done);
            for b in wave.drain(..) {
                let _ = free.send(b);
            }
        }
        if out.is_empty() {
            out = vec![Vec::new(); want.len()];
        }
        for c in &mut out {
            c.truncate(rows_done);
            c.shrink_to_fit();
        }
        Ok(Some(out))
    })
}

/// The reading thread of [`read_columns`]: `src` in blocks of about `block_bytes`, each
/// ending after a `\n` (a longer line read on to its end; the last block where `src`
/// ends), into buffers from `free` (or new ones), sent in order; an error is sent and ends
/// the reading, as does a parser that stopped listening.
fn read_blocks(
    src: &mut (dyn Read + Send),
    block_bytes: usize,
    full: &std::sync::mpsc::SyncSender<std::io::Result<Vec<u8>>>,
    free: &std::sync::mpsc::Receiver<Vec<u8>>,
) {
    let mut carry: Vec<u8> = Vec::new();
    loop {
        let mut buf = free
            .try_recv()
            .unwrap_or_else(|_| Vec::with_capacity(block_bytes + block_bytes / 8));
        buf.clear();
        buf.append(&mut carry);
        let eof = loop {
            match Read::take(&mut *src, block_bytes as u64).read_to_end(&mut buf) {
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => {
                    let _ = full.send(Err(e));
                    return;
                }
                Ok(n) if n < block_bytes => break true,
                // A line longer than the block: read on to its end.
                Ok(_) => {
                    if let Some(i) = memchr::memrchr(b'\n', &buf) {
                        carry.extend_from_slice(&buf[i + 1..]);
                        buf.truncate(i + 1);
                        break false;
                    }
                }
            }
        };
        if buf.is_empty() || full.send(Ok(buf)).is_err() || eof {
            return;
        }
    }
}

/// The wanted columns of one block's rows into `out` (one slice per wanted column, as many
/// numbers as the block has rows), or `None` at the first thing out of the plain form. One pass over the bytes: each wanted cell parsed where it starts, the others
/// skipped to the next `,`.
fn block(b: &[u8], columns: usize, want: &[usize], out: &mut [&mut [f64]]) -> Option<()> {
    // The slot in `out` of each column, or none.
    let mut slot = vec![usize::MAX; columns];
    for (k, &c) in want.iter().enumerate() {
        slot[c] = k;
    }
    let mut at = 0;
    let mut k = 0;
    while at < b.len() {
        if k >= out[0].len() {
            return None;
        }
        for (c, &s) in slot.iter().enumerate() {
            let last = c + 1 == columns;
            if s == usize::MAX {
                // A cell not read: anything up to the next separator.
                let sep = if last { b'\n' } else { b',' };
                let end = memchr::memchr(sep, &b[at..]).map_or(b.len(), |i| at + i);
                if !last && memchr::memchr(b'\n', &b[at..end]).is_some() {
                    return None;
                }
                at = end;
            } else {
                while at < b.len() && matches!(b[at], b' ' | b'\t') {
                    at += 1;
                }
                let (v, used): (f64, usize) = match plain_decimal(&b[at..]) {
                    Some(p) => p,
                    None => fast_float2::parse_partial(&b[at..]).ok()?,
                };
                if !v.is_finite() || used == 0 {
                    return None;
                }
                out[s][k] = v;
                at += used;
                while at < b.len() && matches!(b[at], b' ' | b'\t') {
                    at += 1;
                }
            }
            // The separator: `,` between cells, a line end (or the block's end) after the last.
            if last {
                if b.get(at) == Some(&b'\r') {
                    at += 1;
                }
                match b.get(at) {
                    None => {}
                    Some(b'\n') => at += 1,
                    _ => return None,
                }
            } else {
                if b.get(at) != Some(&b',') {
                    return None;
                }
                at += 1;
            }
        }
        k += 1;
    }
    (k == out[0].len()).then_some(())
}

/// Powers of ten exact in f64 (10^22 is the largest).
const POW10: [f64; 23] = [
    1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15, 1e16,
    1e17, 1e18, 1e19, 1e20, 1e21, 1e22,
];

/// 10^k for k = 0..8.
const TEN_TO: [u64; 9] = [
    1,
    10,
    100,
    1_000,
    10_000,
    100_000,
    1_000_000,
    10_000_000,
    100_000_000,
];

/// The bytes of `v` (little-endian) that are not ASCII digits, as their top bits: a byte
/// below '0' sets its top bit in the difference, one above '9' in the sum. Exact up to the
/// first such byte (the bytes above it may be marked by its carry or borrow).
fn non_digits(v: u64) -> u64 {
    (v.wrapping_add(0x4646_4646_4646_4646) | v.wrapping_sub(0x3030_3030_3030_3030))
        & 0x8080_8080_8080_8080
}

/// The value of eight ASCII digits (little-endian: the first digit in the low byte).
fn eight_digit_value(v: u64) -> u64 {
    const MASK: u64 = 0x0000_00FF_0000_00FF;
    const MUL1: u64 = 0x000F_4240_0000_0064;
    const MUL2: u64 = 0x0000_2710_0000_0001;
    let v = v - 0x3030_3030_3030_3030;
    let v = v * 10 + (v >> 8);
    let hi = (v & MASK).wrapping_mul(MUL1);
    let lo = ((v >> 16) & MASK).wrapping_mul(MUL2);
    u64::from(((hi.wrapping_add(lo)) >> 32) as u32)
}

/// The digits of `b` from `i` on, a byte at a time, onto `m` (`i` left after them). Wrapping:
/// more than 19 digits (which may wrap) are refused by the caller.
fn digits_bytewise(b: &[u8], i: &mut usize, m: &mut u64) {
    while let Some(d) = b.get(*i).map(|c| c.wrapping_sub(b'0')).filter(|&d| d <= 9) {
        *m = m.wrapping_mul(10).wrapping_add(u64::from(d));
        *i += 1;
    }
}

/// A number at the start of `b` written as `[+-]digits[.digits]` whose digits, as an
/// integer, are at most 2^53 with at most 22 after the point: its value (the integer over
/// the power of ten: both exact, so the division rounds once, correctly, as `str::parse`
/// does) and its length in bytes. `None` for anything else (an exponent, more digits, no
/// digit), which [`fast_float2`] then reads.
#[inline]
fn plain_decimal(b: &[u8]) -> Option<(f64, usize)> {
    let (neg, mut i) = match b.first() {
        Some(b'-') => (true, 1),
        Some(b'+') => (false, 1),
        _ => (false, 0),
    };
    let start = i;
    let mut m: u64 = 0;
    digits_bytewise(b, &mut i, &mut m);
    let whole = i - start;
    let mut frac = 0;
    if b.get(i) == Some(&b'.') {
        i += 1;
        let from = i;
        // Eight bytes at a time: the digits before the first byte that is not one (all
        // eight, or fewer shifted into place behind '0's), without a branch on their count;
        // the last bytes of a block a byte at a time.
        while let Some(c) = b.get(i..i + 8) {
            let v = u64::from_le_bytes(c.try_into().ok()?);
            let k = (non_digits(v).trailing_zeros() / 8) as usize;
            let digits = v.checked_shl(8 * (8 - k) as u32).unwrap_or(0)
                | 0x3030_3030_3030_3030u64
                    .checked_shr(8 * k as u32)
                    .unwrap_or(0);
            m = m
                .wrapping_mul(TEN_TO[k])
                .wrapping_add(eight_digit_value(digits));
            i += k;
            if k < 8 {
                break;
            }
        }
        digits_bytewise(b, &mut i, &mut m);
        frac = i - from;
    }
    let digits = whole + frac;
    if digits == 0 || digits > 19 || m > 1 << 53 || matches!(b.get(i), Some(b'e' | b'E')) {
        return None;
    }
    let v = m as f64 / *POW10.get(frac)?;
    Some((if neg { -v } else { v }, i))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_plain_rows_and_gives_up_on_the_rest() {
        let mut none = |_| {};
        let got = columns(b"1,2.5,x\n2, -3e-2 ,y\r\n3,4,z", 3, &[0, 1], &mut none).unwrap();
        assert_eq!(got, vec![vec![1.0, 2.0, 3.0], vec![2.5, -0.03, 4.0]]);
        for bad in [
            &b"1,2\n\n3,4\n"[..],
            b"1,2\n3\n",
            b"1,2\n3,4,5\n",
            b"1,\"2\"\n",
            b"1,inf\n",
            b"1,nan\n",
            b"1,2x\n",
            b"1,\n",
        ] {
            assert!(columns(bad, 2, &[0, 1], &mut none).is_none(), "{bad:?}");
        }
    }

    #[test]
    fn parses_as_the_standard_library_does() {
        for s in [
            "0.1",
            "1e-300",
            "4.9e-324",
            "+7",
            ".5",
            "5.",
            "1E5",
            "-0",
            "123456789012345678901234567890",
        ] {
            let ours: f64 = fast_float2::parse(s).unwrap();
            assert_eq!(ours.to_bits(), s.parse::<f64>().unwrap().to_bits(), "{s}");
        }
        for s in ["1e", ".", "e5", "--1", "1.2.3", "0x10"] {
            assert!(fast_float2::parse::<f64, _>(s).is_err(), "{s}");
            assert!(s.parse::<f64>().is_err(), "{s}");
        }
    }

    #[test]
    fn plain_decimals_read_as_the_standard_library_reads_them() {
        // The exact path's edges: 2^53 and past it, 22 digits after the point and past,
        // halfway cases, signs, no digits, exponents (left to fast-float2).
        for s in [
            "0.1",
            "-0.0651977095",
            "9007199254740992",
            "9007199254740993",
            "0.9007199254740993",
            "0.0000000000000000000001",
            "0.00000000000000000000001",
            "1.0000000000000002220446",
            "123456789.12345678",
            "-0",
            "+7",
            ".5",
            "5.",
            "0.001",
            "18446744073709551616",
            "1e5",
            "2.5E-3",
        ] {
            let want: f64 = s.parse().unwrap();
            let (got, used) = plain_decimal(s.as_bytes())
                .or_else(|| fast_float2::parse_partial(s.as_bytes()).ok())
                .unwrap();
            assert_eq!((got.to_bits(), used), (want.to_bits(), s.len()), "{s}");
        }
        for s in ["", "-", ".", "+.", "x1", "inf", "nan"] {
            assert!(plain_decimal(s.as_bytes()).is_none(), "{s}");
        }
        // Where the number ends: at the first byte that is not part of it.
        assert_eq!(plain_decimal(b"1.25,3"), Some((1.25, 4)));
        assert_eq!(
            plain_decimal(b"12345678.1234567\n"),
            Some((12345678.1234567, 16))
        );
        // Many random decimals of 1-17 digits, the point anywhere: the same bits as std.
        let mut x = 0x9E37_79B9_7F4A_7C15u64;
        for _ in 0..200_000 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let digits = (x % 17 + 1) as usize;
            let text = format!("{:0digits$}", x >> 8, digits = digits);
            let text = &text[text.len() - digits..];
            let point = (x >> 40) as usize % (digits + 1);
            let s = format!(
                "{}{}.{}",
                if x & 1 == 1 { "-" } else { "" },
                &text[..point],
                &text[point..]
            );
            if let Some((got, used)) = plain_decimal(s.as_bytes()) {
                let want: f64 = s.parse().unwrap();
                assert_eq!((got.to_bits(), used), (want.to_bits(), s.len()), "{s}");
            }
        }
    }

    #[test]
    fn blocks_end_at_line_ends() {
        let body: Vec<u8> = (0..2_000_000)
            .flat_map(|i| format!("{i},1\n").into_bytes())
            .collect();
        let mut calls = 0;
        let got = columns(&body, 2, &[0], &mut |_| calls += 1).unwrap();
        assert!(calls >= 1);
        assert_eq!(got[0].len(), 2_000_000);
        assert!(got[0].iter().enumerate().all(|(i, v)| *v == i as f64));
        // Blocks of a few bytes: rows cut anywhere, lines longer than a block, a size
        // hint far off, a last line without its line end.
        let text = b"1,22,x\n3,4,yyyyyyyyyyyyyyyyyyyyyy\n5.5,-6,z\n7,8,w";
        for block_bytes in [1, 2, 3, 5, 8, 64] {
            for hint in [0, 5, 1000] {
                let got = read_columns(&mut &text[..], hint, block_bytes, 3, &[1, 0], &mut |_| {})
                    .unwrap()
                    .unwrap();
                assert_eq!(
                    got,
                    vec![vec![22.0, 4.0, -6.0, 8.0], vec![1.0, 3.0, 5.5, 7.0]]
                );
            }
        }
        // An error of the source is returned, not taken for the end.
        struct Broken;
        impl Read for Broken {
            fn read(&mut self, _: &mut [u8]) -> std::io::Result<usize> {
                Err(std::io::Error::other("disk gone"))
            }
        }
        let e = columns_from(&mut Broken, 0, 2, &[0], &mut |_| {}).unwrap_err();
        // No rows: every column, empty.
        let got = columns(b"", 3, &[2, 0], &mut |_| {}).unwrap();
        assert_eq!(got, vec![Vec::<f64>::new(); 2]);
        assert_eq!(e.to_string(), "disk gone");
    }
}
