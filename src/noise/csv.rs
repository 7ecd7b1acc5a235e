//! Rate records in CSV: header `time_s,<name>,...`, one row per sample, rates in deg/s.

use std::io::Read;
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

/// Largest rate a rate record may hold, deg/s: far past any gyro's range; larger values
/// are a broken file (squared in the Allan variance, they overflow to a "zero noise").
pub const MAX_RATE_DPS: f64 = 1e6;

/// Fewest data rows accepted (an Allan deviation needs at least two clusters).
pub const MIN_ROWS: usize = 16;

/// Reads a rate CSV; errors name the file, line and column.
pub fn read(path: &Path) -> Result<RateRecord, super::NoiseError> {
    read_with_progress(path, &mut |_| {})
}

/// Parses rate-CSV text (`path` only names the place in errors).
pub fn parse(path: &Path, text: &str) -> Result<RateRecord, super::NoiseError> {
    parse_with_progress(path, text, &mut |_| {})
}

/// A CSV of numbers under a header line, as the `csv` crate reads it: quoted fields, a
/// byte-order mark, CRLF line ends, spaces around cells and blank lines are accepted. Every
/// error names the file, the line and the column.
pub struct Table<'t> {
    path: &'t Path,
    text: &'t str,
    rdr: csv::Reader<&'t [u8]>,
    rec: csv::ByteRecord,
    /// Byte offset of the row last read.
    at: u64,
    /// The header's column names.
    pub columns: Vec<String>,
    /// Rows read so far.
    pub rows: u64,
}

impl<'t> Table<'t> {
    /// Reads the header of `text` (`path` only names the place in errors); `want` says what
    /// the header should be, for the error of an empty file.
    pub fn new(path: &'t Path, text: &'t str, want: &str) -> Result<Table<'t>, super::NoiseError> {
        let rdr = csv::ReaderBuilder::new()
            .has_headers(false)
            .flexible(true)
            .trim(csv::Trim::All)
            .from_reader(text.as_bytes());
        let mut t = Table {
            path,
            text,
            rdr,
            rec: csv::ByteRecord::new(),
            at: 0,
            columns: Vec::new(),
            rows: 0,
        };
        if !t.read()? {
            return Err(format!("{}:1: empty file (want a header {want})", path.display()).into());
        }
        // A name quoted after a space (`a, "b"`: quotes a CSV reader keeps) loses them.
        t.columns = t
            .rec
            .iter()
            .map(|c| {
                let c = String::from_utf8_lossy(c);
                match c.strip_prefix('"').and_then(|c| c.strip_suffix('"')) {
                    Some(inner) => inner.trim().to_string(),
                    None => c.into_owned(),
                }
            })
            .collect();
        Ok(t)
    }

    /// Line of a byte offset. The csv crate's own line count is off after CRLF line ends,
    /// and its record offset there points at the `\n` of the `\r\n` before the record: one
    /// byte further is in the record either way. Counted only for an error.
    fn line_at(&self, byte: u64) -> usize {
        let end = (byte as usize + 1).min(self.text.len());
        memchr::memchr_iter(b'\n', &self.text.as_bytes()[..end]).count() + 1
    }

    /// `PATH:LINE` of the row last read.
    pub fn place(&self) -> String {
        format!("{}:{}", self.path.display(), self.line_at(self.at))
    }

    /// `PATH:LINE: column C `NAME`` of column `c` (from 0) of the row last read.
    pub fn cell_place(&self, c: usize) -> String {
        let name = self.columns.get(c).map_or("", String::as_str);
        format!("{}: column {} `{name}`", self.place(), c + 1)
    }

    /// The text after the header line (for the fast reader).
    fn body(&self) -> &'t [u8] {
        let at = (self.bytes_read() as usize).min(self.text.len());
        &self.text.as_bytes()[at..]
    }

    /// Bytes read so far.
    pub fn bytes_read(&self) -> u64 {
        self.rdr.position().byte()
    }

    /// Cell `c` of the row last read as a finite number.
    fn number(&self, c: usize) -> Result<f64, super::NoiseError> {
        let cell = self.rec.get(c).unwrap_or_default();
        let text = std::str::from_utf8(cell).unwrap_or("");
        if text.is_empty() {
            return Err(format!(
                "{}: empty (no value: in a run's CSV, a count outside the ADC's range)",
                self.cell_place(c)
            )
            .into());
        }
        let v: f64 = text.parse().map_err(|_| {
            format!(
                "{}: {:?} is not a number",
                self.cell_place(c),
                String::from_utf8_lossy(cell)
            )
        })?;
        if !v.is_finite() {
            return Err(format!("{}: {text} is not finite", self.cell_place(c)).into());
        }
        Ok(v)
    }

    fn read(&mut self) -> Result<bool, super::NoiseError> {
        match self.rdr.read_byte_record(&mut self.rec) {
            Ok(more) => {
                self.at = self.rec.position().map_or(0, |q| q.byte());
                Ok(more)
            }
            Err(e) => {
                let line = e.position().map_or(0, |q| self.line_at(q.byte()));
                Err(format!("{}:{line}: {e}", self.path.display()).into())
            }
        }
    }

    /// The next row's numbers into `out` (one per column); `false` at the end. A row of
    /// another length, or a cell that is not a finite number, is an error.
    pub fn next_row(&mut self, out: &mut Vec<f64>) -> Result<bool, super::NoiseError> {
        self.next_row_of(None, out)
    }

    /// As [`next_row`](Table::next_row), the numbers of columns `cols` only (from 0, in
    /// that order; the other cells may hold anything), or of every column for `None`.
    pub fn next_row_of(
        &mut self,
        cols: Option<&[usize]>,
        out: &mut Vec<f64>,
    ) -> Result<bool, super::NoiseError> {
        loop {
            if !self.read()? {
                return Ok(false);
            }
            // A line of spaces, trimmed to one empty cell.
            if !(self.rec.len() == 1 && self.rec[0].is_empty()) {
                break;
            }
        }
        self.rows += 1;
        let (n, want) = (self.rec.len(), self.columns.len());
        if n != want {
            let what = if n < want {
                format!("missing column {} `{}`", n + 1, self.columns[n])
            } else {
                "extra columns".into()
            };
            return Err(format!(
                "{}: {n} columns, the header has {want} ({what})",
                self.place()
            )
            .into());
        }
        out.clear();
        match cols {
            Some(cols) => {
                for &c in cols {
                    out.push(self.number(c)?);
                }
            }
            None => {
                for c in 0..n {
                    out.push(self.number(c)?);
                }
            }
        }
        Ok(true)
    }
}

/// The header a rate CSV starts with, as errors name it.
const HEADER: &str = "`time_s,<name>,...`";

/// As [`parse`], calling `progress(bytes_done)` as the rows are read; the text as [`Table`]
/// reads it.
pub fn parse_with_progress(
    path: &Path,
    text: &str,
    progress: &mut dyn FnMut(u64),
) -> Result<RateRecord, super::NoiseError> {
    let t = Table::new(path, text, HEADER)?;
    let layout = Layout::of(&t)?;
    let fast = super::fastcsv::columns(t.body(), layout.columns, &layout.want, progress);
    if let Some(rec) = fast.and_then(|cols| layout.record(cols)) {
        return Ok(rec);
    }
    layout.careful(t, progress)
}

/// As [`read`], calling `progress(bytes_done)` as the rows are read. A plain file (see
/// `fastcsv`) is parsed as it is read, block by block on every core, never held whole; any
/// other file, or one whose rows fail a check, is read again whole by the careful reader,
/// which names the place of the first problem.
pub fn read_with_progress(
    path: &Path,
    progress: &mut dyn FnMut(u64),
) -> Result<RateRecord, super::NoiseError> {
    let cannot = |e: std::io::Error| format!("{}: cannot read: {e}", path.display());
    let size = crate::input::check(path, None).map_err(cannot)?;
    let mut file = std::fs::File::open(path).map_err(cannot)?;
    // The header line, and the first bytes of the rows read with it.
    let mut head = Vec::new();
    let line_end = loop {
        let from = head.len();
        let n = Read::take(&mut file, 64 << 10)
            .read_to_end(&mut head)
            .map_err(cannot)?;
        if let Some(i) = memchr::memchr(b'\n', &head[from..]) {
            break Some(from + i + 1);
        }
        if n == 0 {
            break None;
        }
    };
    // Streamed only when the first line, read alone as the csv crate reads it (no quote
    // open at its end), is a good header; anything else (a blank first line, which the csv
    // crate skips; a bad header) goes to the careful reader of the whole text, which gives
    // the error of the file as a whole.
    let line = line_end
        .and_then(|end| std::str::from_utf8(&head[..end]).ok())
        .filter(|l| l.bytes().filter(|&c| c == b'"').count() % 2 == 0);
    if let Some(line) = line
        && let Ok(t) = Table::new(path, line, HEADER)
        && t.bytes_read() == line.len() as u64
        && let Ok(layout) = Layout::of(&t)
    {
        let done = line.len() as u64;
        let mut rows = (&head[line.len()..]).chain(&mut file);
        let fast = super::fastcsv::columns_from(
            &mut rows,
            size.saturating_sub(done),
            layout.columns,
            &layout.want,
            &mut |b| progress(done + b),
        )
        .map_err(cannot)?;
        if let Some(rec) = fast.and_then(|cols| layout.record(cols)) {
            return Ok(rec);
        }
    }
    let text = crate::input::data_text(path).map_err(cannot)?;
    let t = Table::new(path, &text, HEADER)?;
    let layout = Layout::of(&t)?;
    layout.careful(t, progress)
}

/// What a rate CSV's header says to read: a `time_s` column then rates, or the CSV that
/// `run --out csv` writes (`seq,board_time_ns,host_time_ns,rx_time_ns,<name>_dps...`, then
/// temperature, estimates and counts, which are not read: the time from the board's, the
/// rates from the `_dps` columns before any other).
struct Layout {
    /// The rate channels' names.
    names: Vec<String>,
    /// Cells per row.
    columns: usize,
    /// The columns read (from 0): every one, or for a run's CSV `seq`, `board_time_ns` and
    /// the rates.
    want: Vec<usize>,
    /// A run's CSV.
    run: bool,
}

impl Layout {
    /// The layout of the header `t` read; an error names what is wrong with it.
    fn of(t: &Table<'_>) -> Result<Layout, super::NoiseError> {
        let p = t.path.display();
        let columns = t.columns.len();
        if t.columns.first().map(String::as_str) == Some("seq") {
            const HEAD: [&str; 4] = ["seq", "board_time_ns", "host_time_ns", "rx_time_ns"];
            if columns < 5 || t.columns[..4] != HEAD {
                return Err(format!(
                    "{p}:1: a header starting `seq` is read as `run --out csv` writes it: {}, <name>_dps, ...",
                    HEAD.join(",")
                )
                .into());
            }
            let rate_cols: Vec<usize> = (4..columns)
                .take_while(|&c| t.columns[c].ends_with("_dps") && t.columns[c] != "fused_dps")
                .collect();
            if rate_cols.is_empty() {
                return Err(
                    format!("{p}:1: no `<name>_dps` rate columns after `rx_time_ns`").into(),
                );
            }
            let names = rate_cols
                .iter()
                .map(|&c| t.columns[c].trim_end_matches("_dps").to_string())
                .collect();
            let want = [0, 1].into_iter().chain(rate_cols).collect();
            return Ok(Layout {
                names,
                columns,
                want,
                run: true,
            });
        }
        if t.columns.first().map(String::as_str) != Some("time_s") {
            return Err(format!(
                "{p}:1: column 1: header starts with {:?}, want `time_s` (or `seq`, as `run --out csv` writes)",
                t.columns.first().map_or("", String::as_str)
            )
            .into());
        }
        if columns < 2 {
            return Err(format!("{p}:1: no rate columns after `time_s`").into());
        }
        Ok(Layout {
            names: t.columns[1..].to_vec(),
            columns,
            want: (0..columns).collect(),
            run: false,
        })
    }

    /// The record of the fast reader's columns (`want`'s, in order), or `None` when a row
    /// fails a check (the careful reader then names it).
    fn record(&self, mut cols: Vec<Vec<f64>>) -> Option<RateRecord> {
        let names = || self.names.clone();
        if self.run {
            let channels = cols.split_off(2);
            let (seq, ns) = (&cols[0], &cols[1]);
            let rows = ns.len();
            let ok = rows >= MIN_ROWS && increasing(ns) && channels.iter().all(|c| rates_ok(c));
            ok.then(|| RateRecord {
                names: names(),
                dt_s: sample_period_s((ns[rows - 1] - ns[0]) * 1e-9, rows, seq[rows - 1] - seq[0]),
                channels,
            })
        } else {
            let times = cols.remove(0);
            let rows = times.len();
            let ok = rows >= MIN_ROWS && increasing(&times) && cols.iter().all(|c| rates_ok(c));
            ok.then(|| RateRecord {
                names: names(),
                dt_s: (times[rows - 1] - times[0]) / (rows - 1) as f64,
                channels: cols,
            })
        }
    }

    /// The careful reader's record of the rows after the header `t` read: the first
    /// problem is an error naming its place.
    fn careful(
        self,
        mut t: Table<'_>,
        progress: &mut dyn FnMut(u64),
    ) -> Result<RateRecord, super::NoiseError> {
        if self.run {
            return parse_run_csv(t, self, progress);
        }
        let p = t.path.display().to_string();
        let names = self.names;
        let mut times: Vec<f64> = Vec::new();
        let mut channels = vec![Vec::new(); names.len()];
        let mut row = Vec::with_capacity(t.columns.len());
        while t.next_row(&mut row)? {
            if t.rows.is_multiple_of(65_536) {
                progress(t.bytes_read());
            }
            if let Some(&t0) = times.last()
                && row[0] <= t0
            {
                return Err(format!(
                    "{}: {} does not increase (previous {t0})",
                    t.cell_place(0),
                    row[0]
                )
                .into());
            }
            times.push(row[0]);
            for (c, (ch, v)) in channels.iter_mut().zip(&row[1..]).enumerate() {
                if v.abs() > MAX_RATE_DPS {
                    return Err(format!(
                        "{}: {v} deg/s is not a rate a gyro measures (|rate| <= {MAX_RATE_DPS:e})",
                        t.cell_place(c + 1)
                    )
                    .into());
                }
                ch.push(*v);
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
}

/// Every value larger than the one before.
fn increasing(v: &[f64]) -> bool {
    v.windows(2).all(|w| w[1] > w[0])
}

/// Every value a rate a gyro measures (`|v| <= MAX_RATE_DPS`).
fn rates_ok(v: &[f64]) -> bool {
    v.iter().all(|x| x.abs() <= MAX_RATE_DPS)
}

/// The sample period, s, of `rows` samples over `span_s` of board time whose sequence
/// numbers advanced by `seq_steps`: the span over the steps when they number between every
/// row and twice as many (lost samples do not stretch the period), else over the rows (a
/// board reset restarted the numbers).
pub fn sample_period_s(span_s: f64, rows: usize, seq_steps: f64) -> f64 {
    let row_steps = rows.saturating_sub(1).max(1) as f64;
    let steps = if (row_steps..=2.0 * row_steps).contains(&seq_steps) {
        seq_steps
    } else {
        row_steps
    };
    span_s / steps
}

/// The careful reader of a run's CSV (see [`Layout`]). A second block (the board changed
/// under the run) ends the reading with an error naming its line.
fn parse_run_csv(
    mut t: Table<'_>,
    layout: Layout,
    progress: &mut dyn FnMut(u64),
) -> Result<RateRecord, super::NoiseError> {
    let p = t.path.display().to_string();
    let Layout {
        names, want: cols, ..
    } = layout;
    let rate_cols = &cols[2..];
    let mut first = None;
    let mut last_ns = 0.0;
    let mut last_seq = 0.0;
    let mut rows = 0usize;
    let mut channels = vec![Vec::new(); names.len()];
    let mut row = Vec::with_capacity(cols.len());
    loop {
        let more = t.next_row_of(Some(&cols), &mut row).map_err(|e| {
            if t.rec.get(0) == Some(b"seq".as_slice()) {
                format!(
                    "{}: a new block (the board changed under the run): analyse each block on its own",
                    t.place()
                )
                .into()
            } else {
                e
            }
        })?;
        if !more {
            break;
        }
        if t.rows.is_multiple_of(65_536) {
            progress(t.bytes_read());
        }
        if first.is_some() && row[1] <= last_ns {
            return Err(format!(
                "{}: {} does not increase (previous {last_ns})",
                t.cell_place(1),
                row[1]
            )
            .into());
        }
        first.get_or_insert((row[0], row[1]));
        last_ns = row[1];
        last_seq = row[0];
        rows += 1;
        for ((ch, v), &c) in channels.iter_mut().zip(&row[2..]).zip(rate_cols) {
            if v.abs() > MAX_RATE_DPS {
                return Err(format!(
                    "{}: {v} deg/s is not a rate a gyro measures (|rate| <= {MAX_RATE_DPS:e})",
                    t.cell_place(c)
                )
                .into());
            }
            ch.push(*v);
        }
    }
    if rows < MIN_ROWS {
        return Err(format!("{p}: {rows} data rows; at least {MIN_ROWS} are needed").into());
    }
    let (seq0, t0) = first.unwrap_or_default();
    let dt_s = sample_period_s((last_ns - t0) * 1e-9, rows, last_seq - seq0);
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
    fn the_fast_reader_and_the_careful_one_agree() {
        // Large enough for several blocks of the fast reader; CRLF, a byte-order mark and
        // spaces around cells it reads itself; a quote sends the file to the careful reader.
        let text = rows(400_000);
        let crlf = format!("\u{feff}{}", text.replace('\n', "\r\n").replace(",", " , "));
        let quoted = text.replace("time_s,a,b\n0,", "time_s,a,b\n\"0\",");
        let p = Path::new("d.csv");
        let want = parse(p, &text).unwrap();
        assert_eq!(want.channels[0].len(), 400_000);
        assert_eq!(parse(p, &crlf).unwrap(), want);
        assert_eq!(parse(p, &quoted).unwrap(), want);
        // A bad cell deep in the file is found and named by the careful reader.
        let bad = text.replace("\n3000.01,300001,", "\n3000.01,30x0001,");
        let e = parse(p, &bad).unwrap_err();
        assert!(e.starts_with("d.csv:300003: column 2 `a`"), "{e}");
        let e = parse(p, &text.replace("\n3000.01,", "\n2000,")).unwrap_err();
        assert!(e.starts_with("d.csv:300003: column 1 `time_s`"), "{e}");
    }

    #[test]
    fn a_file_read_as_it_streams_reads_as_its_text_parses() {
        // Every form the text parser takes, written to a file and read from it: the same
        // record, or the same error naming the same place.
        let dir = tempfile::tempdir().unwrap();
        let text = rows(400_000);
        let run = {
            let mut s = String::from("seq,board_time_ns,host_time_ns,rx_time_ns,a_dps,t_c\n");
            for k in 0..100 {
                s.push_str(&format!("{k},{},0,0,{}.5,x y\n", k * 1000, k));
            }
            s
        };
        let cases = [
            text.clone(),
            format!("\u{feff}{}", text.replace('\n', "\r\n")),
            text.replacen("time_s,a,b", "\"time_s\",\"a\", \"b\"", 1),
            text.replacen("time_s,a,b", "\"time_s\n\",a,b", 1),
            format!("\n{text}"),
            text.replace("\n3000.01,300001,", "\n3000.01,30x0001,"),
            text.replace("\n3000.01,", "\n2000,"),
            rows(5),
            "time_s,a\n".into(),
            "t,a\n".into(),
            "time_s,a".into(),
            String::new(),
            run.clone(),
            run.replace("\n7,7000,", "\n7,6000,"),
        ];
        for (k, case) in cases.iter().enumerate() {
            let path = dir.path().join("d.csv");
            std::fs::write(&path, case).unwrap();
            let mut calls = 0;
            let got = read_with_progress(&path, &mut |_| calls += 1);
            let want = parse(&path, case);
            assert_eq!(got, want, "case {k}");
            if k == 0 {
                assert!(calls > 0 && got.unwrap().channels[0].len() == 400_000);
            }
        }
        // Not UTF-8, and not a file at all.
        let path = dir.path().join("b.csv");
        std::fs::write(&path, b"time_s,a\n0,1\n1,2\xff\n").unwrap();
        let e = read(&path).unwrap_err();
        assert!(
            e.contains("b.csv: cannot read") && e.contains("UTF-8"),
            "{e}"
        );
        let e = read(dir.path()).unwrap_err();
        assert!(e.contains("cannot read") && e.contains("directory"), "{e}");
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
