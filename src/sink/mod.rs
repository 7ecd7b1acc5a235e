//! Outputs ([`crate::pipeline::Output`]): JSON lines and CSV (here), the UDP JSON stream
//! (`udp`), raw CAN captures (`candump`).

pub mod candump;
pub mod detached;
pub mod udp;

pub use detached::{Detached, Drain};

use crate::pipeline::record::SampleLine;
use crate::pipeline::{CalibratedSample, Event, Output};
use std::io::Write;

/// Output format of `run`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// One JSON object per line.
    Jsonl,
    /// Comma-separated values with a header line.
    Csv,
}

/// Writes samples as JSON lines or CSV to any writer.
///
/// JSON line keys: `seq`, `board_time_ns`, `host_time_ns`, `rx_time_ns`, `rate_dps` (array,
/// one per gyro, deg/s), `temperature_c` (when present), `lost_before` (sequence numbers
/// missing just before this sample, when any), `late` (true when it arrived after a later
/// one); with an estimator `fused_dps`, `fused_sigma_dps`, `drift_dps`, `drift_sigma_dps`
/// (arrays, deg/s; null for an isolated gyro), `nis` and `isolated` (indices of the gyros
/// left out as failing, when any); `counts` (with `raw`).
/// CSV columns: `seq,board_time_ns,host_time_ns,rx_time_ns,<name>_dps...[,temperature_c]`.
pub struct TextSink<W: Write> {
    out: W,
    format: Format,
    names: Vec<String>,
    raw: bool,
    header_done: bool,
    line: String,
    json: Vec<u8>,
}

impl<W: Write> TextSink<W> {
    /// A sink in `format`; `raw` adds the ADC counts. CSV columns take the board's channel names.
    pub fn new(out: W, format: Format, raw: bool) -> TextSink<W> {
        TextSink {
            out,
            format,
            names: Vec::new(),
            raw,
            header_done: false,
            line: String::with_capacity(256),
            json: Vec::with_capacity(256),
        }
    }
}

impl<W: Write> TextSink<W> {
    fn sample(&mut self, s: &CalibratedSample) -> std::io::Result<()> {
        match self.format {
            Format::Jsonl => {
                // The record every output shares (`pipeline::record`), one line of JSON.
                self.json.clear();
                serde_json::to_writer(&mut self.json, &SampleLine::of(s, self.raw))
                    .map_err(std::io::Error::other)?;
                self.json.push(b'\n');
                self.out.write_all(&self.json)
            }
            Format::Csv => {
                if !self.header_done {
                    self.header_done = true;
                    let h = self.csv_header(s);
                    self.out.write_all(h.as_bytes())?;
                }
                self.csv_row(s);
                self.out.write_all(self.line.as_bytes())
            }
        }
    }

    /// The CSV header for samples shaped like `s` (units in the column names).
    fn csv_header(&self, s: &CalibratedSample) -> String {
        let n = s.rates_dps.len();
        let names = |suffix: &str| -> String {
            (0..n)
                .map(|i| match self.names.get(i) {
                    Some(name) => format!(",{name}{suffix}"),
                    None => format!(",g{i}{suffix}"),
                })
                .collect()
        };
        let mut h = String::from("seq,board_time_ns,host_time_ns,rx_time_ns");
        h += &names("_dps");
        if s.temperature_c.is_some() {
            h.push_str(",temperature_c");
        }
        if s.estimate.is_some() {
            h.push_str(",fused_dps,fused_sigma_dps");
            h += &names("_drift_dps");
            h.push_str(",nis");
        }
        if self.raw {
            h += &names("_counts");
        }
        h.push('\n');
        h
    }

    /// One CSV row of `s` into `self.line`.
    fn csv_row(&mut self, s: &CalibratedSample) {
        use std::fmt::Write as _;
        let l = &mut self.line;
        l.clear();
        let _ = write!(
            l,
            "{},{},{},{}",
            s.seq, s.board_time_ns, s.host_time_ns, s.rx_time_ns
        );
        for r in &s.rates_dps {
            let _ = write!(l, ",{r}");
        }
        if let Some(t) = s.temperature_c {
            let _ = write!(l, ",{t}");
        }
        if let Some(e) = &s.estimate {
            let _ = write!(l, ",{},{}", e.rate_dps, e.rate_sigma_dps);
            for d in &e.drift_dps {
                let _ = write!(l, ",{d}");
            }
            match e.nis {
                Some(n) => {
                    let _ = write!(l, ",{n}");
                }
                None => l.push(','),
            }
        }
        if self.raw {
            for c in s.counts.as_slice() {
                let _ = write!(l, ",{c}");
            }
        }
        l.push('\n');
    }
}

impl<W: Write + Drain> Output for TextSink<W> {
    fn event(&mut self, ev: &Event<'_>) -> std::io::Result<()> {
        match ev {
            Event::Board(b) => {
                self.names = b.channels.iter().map(|c| c.name.clone()).collect();
                Ok(())
            }
            Event::Sample(s) => self.sample(s),
            _ => Ok(()),
        }
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }

    fn finish(&mut self) -> std::io::Result<()> {
        self.out.flush()?;
        // A reader that stopped does not hold up the end of the run for long.
        self.out.drain(std::time::Duration::from_secs(1))
    }

    fn dropped(&self) -> u64 {
        self.out.dropped()
    }
}
