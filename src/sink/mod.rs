//! Outputs for calibrated samples: JSON lines and CSV.

use crate::pipeline::{CalibratedSample, SampleSink};
use std::io::Write;

/// Output format of `run`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// One JSON object per line.
    Jsonl,
    /// Comma-separated values with a header line.
    Csv,
}

/// Writes samples as JSON lines or CSV to any writer.
///
/// JSON line keys: `seq`, `board_time_ns`, `host_time_ns`, `rx_time_ns`, `rate_dps` (array,
/// one per gyro, deg/s), `temperature_c` (when present), `counts` (with `raw`).
/// CSV columns: `seq,board_time_ns,host_time_ns,rx_time_ns,<name>_dps...[,temperature_c]`.
pub struct TextSink<W: Write> {
    out: W,
    format: Format,
    names: Vec<String>,
    raw: bool,
    header_done: bool,
    line: String,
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
        }
    }
}

impl<W: Write> SampleSink for TextSink<W> {
    fn sample(&mut self, s: &CalibratedSample) -> std::io::Result<()> {
        use std::fmt::Write as _;
        let l = &mut self.line;
        l.clear();
        match self.format {
            Format::Jsonl => {
                let _ = write!(
                    l,
                    "{{\"seq\":{},\"board_time_ns\":{},\"host_time_ns\":{},\"rx_time_ns\":{},\"rate_dps\":[",
                    s.seq, s.board_time_ns, s.host_time_ns, s.rx_time_ns
                );
                for (i, r) in s.rates_dps.iter().enumerate() {
                    let _ = write!(l, "{}{}", if i > 0 { "," } else { "" }, r);
                }
                l.push(']');
                if let Some(t) = s.temperature_c {
                    let _ = write!(l, ",\"temperature_c\":{t}");
                }
                if self.raw {
                    l.push_str(",\"counts\":[");
                    for (i, c) in s.counts.as_slice().iter().enumerate() {
                        let _ = write!(l, "{}{}", if i > 0 { "," } else { "" }, c);
                    }
                    l.push(']');
                }
                l.push_str("}\n");
            }
            Format::Csv => {
                if !self.header_done {
                    self.header_done = true;
                    let mut h = String::from("seq,board_time_ns,host_time_ns,rx_time_ns");
                    for i in 0..s.rates_dps.len() {
                        let name = self.names.get(i).cloned().unwrap_or(format!("g{i}"));
                        let _ = write!(h, ",{name}_dps");
                    }
                    if s.temperature_c.is_some() {
                        h.push_str(",temperature_c");
                    }
                    if self.raw {
                        for i in 0..s.rates_dps.len() {
                            let name = self.names.get(i).cloned().unwrap_or(format!("g{i}"));
                            let _ = write!(h, ",{name}_counts");
                        }
                    }
                    h.push('\n');
                    self.out.write_all(h.as_bytes())?;
                }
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
                if self.raw {
                    for c in s.counts.as_slice() {
                        let _ = write!(l, ",{c}");
                    }
                }
                l.push('\n');
            }
        }
        self.out.write_all(self.line.as_bytes())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }

    fn board(&mut self, board: &crate::board::Board) {
        self.names = board.channels.iter().map(|c| c.name.clone()).collect();
    }
}

/// A sink that keeps nothing (for the demo, which only summarises).
pub struct NullSink;

impl SampleSink for NullSink {
    fn sample(&mut self, _: &CalibratedSample) -> std::io::Result<()> {
        Ok(())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}
