//! `gyrobridge run`: bridge a board over a serial line.

use crate::board::BoardFile;
use crate::pipeline::RunOptions;
use crate::sink::{Format, TextSink};
use crate::transport::uart::{self, UartSpec};
use anyhow::Context;
use clap::Args;
use std::io::Write;
use std::path::PathBuf;

/// `run` arguments.
#[derive(Args, Debug)]
pub struct RunArgs {
    /// Serial port and optional line speed in bit/s (default 921600).
    #[arg(long, value_name = "PATH[@BAUD]")]
    pub uart: UartSpec,
    /// Board description overriding what the board reports (scale factors, nulls, signs).
    #[arg(long, value_name = "FILE")]
    pub board: Option<PathBuf>,
    /// Stop after this many seconds of streaming.
    #[arg(long)]
    pub seconds: Option<f64>,
    /// Output format.
    #[arg(long, value_enum, default_value_t = Format::Jsonl)]
    pub out: Format,
    /// Write samples here instead of stdout.
    #[arg(long, value_name = "FILE")]
    pub output: Option<PathBuf>,
    /// Add the raw ADC counts to every sample.
    #[arg(long)]
    pub raw: bool,
    /// Ask the board for this sample rate, Hz, before starting.
    #[arg(long, value_name = "HZ")]
    pub set_rate: Option<u32>,
    /// Print the final counters as one JSON object on stderr (the last line).
    #[arg(long)]
    pub json_stats: bool,
    /// No live statistics on stderr.
    #[arg(long)]
    pub quiet: bool,
}

/// Runs the bridge.
pub async fn main(a: RunArgs) -> anyhow::Result<()> {
    let board_file = a
        .board
        .as_deref()
        .map(BoardFile::load)
        .transpose()
        .map_err(anyhow::Error::msg)?;
    let link = uart::open(&a.uart).context("cannot open the serial port")?;
    let out: Box<dyn Write> = match &a.output {
        Some(p) => Box::new(
            std::fs::File::create(p).with_context(|| format!("cannot create {}", p.display()))?,
        ),
        None => Box::new(std::io::stdout().lock()),
    };
    let mut sink = TextSink::new(
        std::io::BufWriter::with_capacity(1 << 16, out),
        a.out,
        a.raw,
    );
    let opts = RunOptions {
        seconds: a.seconds,
        board_file,
        set_rate_hz: a.set_rate,
    };
    let stats = super::run_live(link, opts, &mut sink, a.quiet).await;
    eprintln!("gyrobridge run: final: {}", super::stats_line(&stats));
    if a.json_stats {
        eprintln!("{}", serde_json::to_string(&stats)?);
    }
    match stats.error {
        Some(e) => anyhow::bail!("{}: {e}", a.uart.path.display()),
        None => Ok(()),
    }
}
