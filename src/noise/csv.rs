//! Rate records in CSV: header `time_s,<name>,...`, one row per sample, rates in deg/s.

use std::path::Path;

/// A rate record.
#[derive(Debug, Clone, PartialEq)]
pub struct RateRecord {
    /// Channel names (header columns after `time_s`).
    pub names: Vec<String>,
    /// Sample period, s (mean step of the time column).
    pub dt_s: f64,
    /// `channels[i][k]`: channel i at row k, deg/s.
    pub channels: Vec<Vec<f64>>,
}

/// Fewest data rows accepted (an Allan deviation needs at least two clusters).
pub const MIN_ROWS: usize = 16;

/// Reads a rate CSV; errors name the file, line and column.
pub fn read(path: &Path) -> Result<RateRecord, super::NoiseError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
    parse(path, &text)
}

/// Parses rate-CSV text (`path` only names the place in errors).
pub fn parse(path: &Path, text: &str) -> Result<RateRecord, super::NoiseError> {
    parse_with_progress(path, text, &mut |_| {})
}

/// As [`parse`], calling `progress(bytes_done)` every 65 536 rows. The text is CSV as the
/// `csv` crate reads it: quoted fields, a byte-order mark, spaces around cells and blank
/// lines are accepted.
pub fn parse_with_progress(
    path: &Path,
    text: &str,
    progress: &mut dyn FnMut(u64),
) -> Result<RateRecord, super::NoiseError> {
    let p = path.display();
    let mut rdr = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .trim(csv::Trim::All)
        .from_reader(text.as_bytes());
    let mut rec = csv::ByteRecord::new();
    // Line numbers from byte offsets, counted only for an error. The csv crate's own line
    // count is off after CRLF line ends, and its record offset there points at the `\n` of
    // the `\r\n` before the record: one byte further is in the record either way.
    let line_at = |byte: u64| {
        let end = (byte as usize + 1).min(text.len());
        memchr::memchr_iter(b'\n', &text.as_bytes()[..end]).count() + 1
    };
    let read_err = |e: csv::Error| {
        let line = e.position().map_or(0, |q| line_at(q.byte()));
        super::NoiseError(format!("{p}:{line}: {e}"))
    };
    if !rdr.read_byte_record(&mut rec).map_err(read_err)? {
        return Err(format!("{p}:1: empty file (want a header `time_s,<name>,...`)").into());
    }
    // A name quoted after a space (`a, "b"`: quotes a CSV reader keeps) loses its quotes.
    let cols: Vec<String> = rec
        .iter()
        .map(|c| {
            let c = String::from_utf8_lossy(c);
            match c.strip_prefix('"').and_then(|c| c.strip_suffix('"')) {
                Some(inner) => inner.trim().to_string(),
                None => c.into_owned(),
            }
        })
        .collect();
    if cols.first().map(String::as_str) != Some("time_s") {
        return Err(format!(
            "{p}:1: column 1: header starts with {:?}, want `time_s`",
            cols.first().map_or("", String::as_str)
        )
        .into());
    }
    if cols.len() < 2 {
        return Err(format!("{p}:1: no rate columns after `time_s`").into());
    }
    let names = cols[1..].to_vec();
    let mut times: Vec<f64> = Vec::new();
    let mut channels = vec![Vec::new(); names.len()];
    let mut rows: u64 = 0;
    while rdr.read_byte_record(&mut rec).map_err(read_err)? {
        let at = rec.position().map_or(0, |q| q.byte());
        let ln = || line_at(at);
        rows += 1;
        if rows.is_multiple_of(65_536) {
            progress(rdr.position().byte());
        }
        // A line of spaces (trimmed to one empty cell).
        if rec.len() == 1 && rec[0].is_empty() {
            continue;
        }
        if rec.len() != cols.len() {
            return Err(format!(
                "{p}:{}: {} columns, the header has {} ({})",
                ln(),
                rec.len(),
                cols.len(),
                if rec.len() < cols.len() {
                    format!("missing column {} `{}`", rec.len() + 1, cols[rec.len()])
                } else {
                    "extra columns".into()
                }
            )
            .into());
        }
        for (c, cell) in rec.iter().enumerate() {
            let text = std::str::from_utf8(cell).unwrap_or("");
            let v: f64 = text.parse().map_err(|_| {
                format!(
                    "{p}:{}: column {} `{}`: {:?} is not a number",
                    ln(),
                    c + 1,
                    cols[c],
                    String::from_utf8_lossy(cell)
                )
            })?;
            if !v.is_finite() {
                return Err(format!(
                    "{p}:{}: column {} `{}`: {text} is not finite",
                    ln(),
                    c + 1,
                    cols[c]
                )
                .into());
            }
            if c == 0 {
                if let Some(&t0) = times.last()
                    && v <= t0
                {
                    return Err(format!(
                        "{p}:{}: column 1 `time_s`: {v} does not increase (previous {t0})",
                        ln()
                    )
                    .into());
                }
                times.push(v);
            } else {
                channels[c - 1].push(v);
            }
        }
    }
    if times.len() < MIN_ROWS {
        return Err(format!(
            "{p}: {} data rows; at least {MIN_ROWS} are needed",
            times.len()
        )
        .into());
    }
    let dt_s = (times[times.len() - 1] - times[0]) / (times.len() - 1) as f64;
    Ok(RateRecord {
        names,
        dt_s,
        channels,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rows(n: usize) -> String {
        let mut s = String::from("time_s,a,b\n");
        for k in 0..n {
            s.push_str(&format!("{},{},{}\n", k as f64 * 0.01, k, -(k as f64)));
        }
        s
    }

    #[test]
    fn reads_a_good_file() {
        let r = parse(Path::new("d.csv"), &rows(20)).unwrap();
        assert_eq!(r.names, ["a", "b"]);
        assert!((r.dt_s - 0.01).abs() < 1e-12);
        assert_eq!(r.channels[1][3], -3.0);
    }

    #[test]
    fn errors_name_line_and_column() {
        let p = Path::new("d.csv");
        let e = parse(p, &rows(20).replace("0.05,5,-5", "0.05,5")).unwrap_err();
        assert!(
            e.starts_with("d.csv:7:") && e.contains("missing column 3 `b`"),
            "{e}"
        );
        let e = parse(p, &rows(20).replace("0.05,5,-5", "0.05,x,-5")).unwrap_err();
        assert!(
            e.starts_with("d.csv:7:") && e.contains("column 2 `a`"),
            "{e}"
        );
        let e = parse(p, &rows(20).replace("0.05,5,-5", "0.01,5,-5")).unwrap_err();
        assert!(
            e.starts_with("d.csv:7:") && e.contains("does not increase"),
            "{e}"
        );
        let e = parse(p, &rows(5)).unwrap_err();
        assert!(e.contains("5 data rows"), "{e}");
        let e = parse(p, "t,a\n").unwrap_err();
        assert!(e.starts_with("d.csv:1:"), "{e}");
    }

    #[test]
    fn a_quoted_header_a_bom_and_crlf_lines_read_the_same() {
        let plain = parse(Path::new("d.csv"), &rows(20)).unwrap();
        let text = rows(20)
            .replacen("time_s,a,b", "\u{feff}\"time_s\",\"a\", \"b\"", 1)
            .replace('\n', "\r\n");
        assert_eq!(parse(Path::new("d.csv"), &text).unwrap(), plain);
        // Line numbers count CRLF lines too.
        let e = parse(Path::new("d.csv"), &text.replace("0.05,5,-5", "0.05,x,-5")).unwrap_err();
        assert!(e.starts_with("d.csv:7:"), "{e}");
    }
}
