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

/// As [`parse`], calling `progress(bytes_done)` every 65 536 rows.
pub fn parse_with_progress(
    path: &Path,
    text: &str,
    progress: &mut dyn FnMut(u64),
) -> Result<RateRecord, super::NoiseError> {
    let p = path.display();
    let mut done: u64 = 0;
    let mut lines = text.lines().enumerate();
    let (_, header) = lines
        .next()
        .ok_or_else(|| format!("{p}:1: empty file (want a header `time_s,<name>,...`)"))?;
    let cols: Vec<&str> = header.split(',').map(str::trim).collect();
    if cols.first() != Some(&"time_s") {
        return Err(format!(
            "{p}:1: column 1: header starts with {:?}, want `time_s`",
            cols.first().unwrap_or(&"")
        )
        .into());
    }
    if cols.len() < 2 {
        return Err(format!("{p}:1: no rate columns after `time_s`").into());
    }
    let names: Vec<String> = cols[1..].iter().map(|s| s.to_string()).collect();
    let mut times = Vec::new();
    let mut channels = vec![Vec::new(); names.len()];
    for (i, line) in lines {
        let ln = i + 1;
        done += line.len() as u64 + 1;
        if i % 65_536 == 0 {
            progress(done);
        }
        if line.trim().is_empty() {
            continue;
        }
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        if cells.len() != cols.len() {
            return Err(format!(
                "{p}:{ln}: {} columns, the header has {} ({})",
                cells.len(),
                cols.len(),
                if cells.len() < cols.len() {
                    format!("missing column {} `{}`", cells.len() + 1, cols[cells.len()])
                } else {
                    "extra columns".into()
                }
            )
            .into());
        }
        for (c, cell) in cells.iter().enumerate() {
            let v: f64 = cell.parse().map_err(|_| {
                format!(
                    "{p}:{ln}: column {} `{}`: {cell:?} is not a number",
                    c + 1,
                    cols[c]
                )
            })?;
            if !v.is_finite() {
                return Err(format!(
                    "{p}:{ln}: column {} `{}`: {cell} is not finite",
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
                        "{p}:{ln}: column 1 `time_s`: {v} does not increase (previous {t0})"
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
}
