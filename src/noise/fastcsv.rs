//! The fast path of the rate-CSV reader: plain CSV of numbers (no quotes, no blank lines,
//! every row as long as the header), split at line ends into blocks parsed on every core
//! (rayon), each cell with `fast-float2` (correctly rounded, as `str::parse`).
//!
//! It decides nothing about errors: anything it does not expect (a quote anywhere, a row
//! of another length, a cell that is not a finite number, an empty line) makes it give up,
//! and the careful reader (`csv.rs`'s `Table`, the `csv` crate) reads the file again and
//! names the place of the first problem. On a clean file both give the same numbers.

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
    if want.is_empty() || memchr::memchr(b'"', body).is_some() || want.iter().any(|&c| c >= columns)
    {
        return None;
    }
    let blocks = split_blocks(body);
    // Rows per block (lines; a last line without its `\n` counts), so that every block
    // writes its numbers straight into its part of the columns.
    let rows: Vec<usize> = blocks
        .par_iter()
        .map(|b| memchr::memchr_iter(b'\n', b).count() + usize::from(!b.ends_with(b"\n")))
        .collect();
    let total: usize = rows.iter().sum();
    let mut out: Vec<Vec<f64>> = (0..want.len()).map(|_| vec![0.0; total]).collect();
    let mut parts: Vec<Vec<&mut [f64]>> = blocks.iter().map(|_| Vec::new()).collect();
    for col in out.iter_mut() {
        let mut rest = col.as_mut_slice();
        for (part, &r) in parts.iter_mut().zip(&rows) {
            let (mine, tail) = rest.split_at_mut(r);
            part.push(mine);
            rest = tail;
        }
    }
    let threads = rayon::current_num_threads().max(1);
    let mut done = 0u64;
    let mut work: Vec<(&[u8], Vec<&mut [f64]>)> = blocks.iter().copied().zip(parts).collect();
    // In waves of a few blocks per thread, so that the progress bar moves.
    for wave in work.chunks_mut(threads * 4) {
        let ok = wave
            .par_iter_mut()
            .all(|(b, cols)| block(b, columns, want, cols).is_some());
        if !ok {
            return None;
        }
        done += wave.iter().map(|(b, _)| b.len() as u64).sum::<u64>();
        progress(done);
    }
    Some(out)
}

/// `body` cut into blocks of about [`BLOCK_BYTES`], each ending after a `\n` (the last one
/// where `body` ends).
fn split_blocks(body: &[u8]) -> Vec<&[u8]> {
    let mut blocks = Vec::new();
    let mut start = 0;
    while start < body.len() {
        let want_end = (start + BLOCK_BYTES).min(body.len());
        let end = if want_end == body.len() {
            want_end
        } else {
            memchr::memchr(b'\n', &body[want_end..]).map_or(body.len(), |i| want_end + i + 1)
        };
        blocks.push(&body[start..end]);
        start = end;
    }
    blocks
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
                let (v, used): (f64, usize) = fast_float2::parse_partial(&b[at..]).ok()?;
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
    fn blocks_end_at_line_ends() {
        let body: Vec<u8> = (0..2_000_000)
            .flat_map(|i| format!("{i},1\n").into_bytes())
            .collect();
        let blocks = split_blocks(&body);
        assert!(blocks.len() > 2);
        assert!(blocks.iter().all(|b| b.ends_with(b"\n")));
        let got = columns(&body, 2, &[0], &mut |_| {}).unwrap();
        assert_eq!(got[0].len(), 2_000_000);
        assert!(got[0].iter().enumerate().all(|(i, v)| *v == i as f64));
    }
}
