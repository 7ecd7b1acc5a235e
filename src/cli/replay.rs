//! `gyrobridge replay`, `info` and `export`: recorded sessions.

use crate::pipeline::{Processor, RunOptions};
use crate::session::{self, Session};
use crate::sink::{Format, TextSink};
use anyhow::Context;
use clap::Args;
use std::io::Write;
use std::path::{Path, PathBuf};

/// `replay` arguments.
#[derive(Args, Debug)]
pub struct ReplayArgs {
    /// The session (.mcap, finished or not); the parts of a rotated session in order
    /// (their link reads are played as one stream).
    #[arg(required = true, num_args = 1..)]
    pub session: Vec<PathBuf>,
    /// Another live estimator instead of the recorded one (or `none`).
    #[arg(long)]
    pub estimator: Option<String>,
    /// Another noise model (as `allan --model` writes it) for the estimator.
    #[arg(long, value_name = "FILE")]
    pub noise_model: Option<PathBuf>,
    /// Output format.
    #[arg(long, value_enum, default_value_t = Format::Jsonl)]
    pub out: Format,
    /// Write samples here instead of stdout.
    #[arg(long, value_name = "FILE")]
    pub output: Option<PathBuf>,
    /// Add the raw ADC counts to every sample.
    #[arg(long)]
    pub raw: bool,
    /// Print the final counters as one JSON object on stderr (the last line).
    #[arg(long)]
    pub json_stats: bool,
    /// Pace the replay at this multiple of the recorded time (1: as recorded, 10: ten times
    /// faster); without it, as fast as possible. Output is flushed as it is paced.
    #[arg(long, value_name = "FACTOR", value_parser = positive_factor)]
    pub speed: Option<f64>,
}

fn positive_factor(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v > 0.0 && v.is_finite() => Ok(v),
        _ => Err(format!("{s:?} is not a positive factor (e.g. 1, 0.5, 10)")),
    }
}

/// `info` arguments.
#[derive(Args, Debug)]
pub struct InfoArgs {
    /// The session.
    pub session: PathBuf,
    /// Everything as one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// `export` arguments.
#[derive(Args, Debug)]
pub struct ExportArgs {
    /// The session.
    pub session: PathBuf,
    /// A row per sample (units in the header).
    #[arg(long, value_name = "OUT.csv")]
    pub csv: Option<PathBuf>,
    /// Every CAN frame received and sent, candump -L format (CAN sessions).
    #[arg(long, value_name = "OUT.log")]
    pub candump: Option<PathBuf>,
    /// A clean, finished copy of the session (of an unfinished one: up to its last chunk).
    #[arg(long, value_name = "OUT.mcap")]
    pub mcap: Option<PathBuf>,
}

fn load(path: &Path) -> anyhow::Result<(Session, session::SessionMeta)> {
    let s = session::read(path).map_err(anyhow::Error::msg)?;
    if s.recovered {
        eprintln!(
            "gyrobridge: {} was not finished (recovered {} link reads{})",
            path.display(),
            s.raw.len(),
            s.stopped_at
                .as_ref()
                .map(|e| format!("; stopped at: {e}"))
                .unwrap_or_default()
        );
    }
    let meta = s
        .meta
        .clone()
        .with_context(|| format!("{}: no gyrobridge metadata record", path.display()))?;
    Ok((s, meta))
}

fn options(meta: &session::SessionMeta, a: Option<&ReplayArgs>) -> anyhow::Result<RunOptions> {
    let board_file = match &meta.board_toml {
        Some(t) => Some(
            crate::board::BoardFile::parse(Path::new("board.toml (recorded)"), t)
                .map_err(|e| anyhow::anyhow!("{e}"))?,
        ),
        None => None,
    };
    let mut estimator = meta.estimator.clone();
    if let Some(a) = a {
        if let Some(name) = &a.estimator {
            estimator = if name == "none" {
                None
            } else {
                anyhow::ensure!(
                    crate::estimate::LIVE.contains(&name.as_str()),
                    "unknown estimator {name:?} (live: {}, or none)",
                    crate::estimate::LIVE.join(", ")
                );
                let mut e = estimator.unwrap_or_else(|| crate::pipeline::EstimatorConfig {
                    name: name.clone(),
                    model: None,
                    default_gyro: crate::noise::model::GyroParams {
                        name: None,
                        arw_dpsh: 0.30,
                        bias_instability_dph: 4.6,
                        rrw_dphsh: 10.0,
                    },
                    tuning: crate::estimate::Tuning::default(),
                });
                e.name = name.clone();
                Some(e)
            };
        }
        if let Some(p) = &a.noise_model {
            let m = crate::noise::model::NoiseModelFile::load(p).map_err(anyhow::Error::msg)?;
            if let Some(e) = estimator.as_mut() {
                e.model = Some(m);
            }
        }
    }
    Ok(RunOptions {
        framing: meta.framing,
        estimator,
        send_results_hz: meta.send_results_hz,
        board_file,
        ..RunOptions::default()
    })
}

/// Feeds every recorded link read through a fresh pipeline into `sink`.
///
/// `speed`: pace the reads at this multiple of their recorded run times (flushing `sink`
/// before each wait), else as fast as possible.
fn play(
    s: &Session,
    opts: &RunOptions,
    sink: &mut dyn crate::pipeline::SampleSink,
    mut candump: Option<&mut crate::sink::candump::Candump<std::io::BufWriter<std::fs::File>>>,
    speed: Option<f64>,
) -> anyhow::Result<crate::pipeline::Processor> {
    let mut p = Processor::new(opts);
    p.bridge.begin(0.0);
    p.bridge.output().clear();
    let bar = indicatif::ProgressBar::new(s.raw.len() as u64);
    let start = std::time::Instant::now();
    let first_s = s.raw.first().map_or(0.0, |r| r.now_s);
    for (k, r) in s.raw.iter().enumerate() {
        if let Some(f) = speed {
            let due = std::time::Duration::from_secs_f64(((r.now_s - first_s) / f).max(0.0));
            if let Some(wait) = due.checked_sub(start.elapsed())
                && !wait.is_zero()
            {
                sink.flush()?;
                std::thread::sleep(wait);
            }
        }
        p.receive(&r.data, r.rx_ns, r.now_s, sink, None, &mut |_| {});
        // What the bridge would have sent is not sent anywhere.
        p.bridge.output().clear();
        if let Some(c) = candump.as_deref_mut() {
            for (_, f) in p.bridge.take_can_log() {
                c.write(r.rx_ns, &f)?;
            }
        }
        if let Some(e) = p.sink_error.take() {
            anyhow::bail!("output failed: {e}");
        }
        if let Some(e) = p.fatal.take() {
            anyhow::bail!("{e}");
        }
        if k % 4096 == 0 {
            bar.set_position(k as u64);
        }
    }
    bar.finish_and_clear();
    sink.flush()?;
    Ok(p)
}

/// The calibrated rates of a session as a rate record (for `allan`): the recorded link reads
/// through the pipeline without an estimator; the sample period from the board times.
pub fn rate_record(path: &Path) -> anyhow::Result<crate::noise::csv::RateRecord> {
    struct Collect {
        names: Vec<String>,
        t_ns: Vec<u64>,
        channels: Vec<Vec<f64>>,
    }
    impl crate::pipeline::SampleSink for Collect {
        fn sample(&mut self, s: &crate::pipeline::CalibratedSample) -> std::io::Result<()> {
            if self.channels.len() != s.rates_dps.len() {
                self.channels = vec![Vec::new(); s.rates_dps.len()];
                self.t_ns.clear();
            }
            self.t_ns.push(s.board_time_ns);
            for (c, r) in self.channels.iter_mut().zip(&s.rates_dps) {
                c.push(*r);
            }
            Ok(())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
        fn board(&mut self, b: &crate::board::Board) {
            self.names = b.channels.iter().map(|c| c.name.clone()).collect();
        }
    }
    let (s, meta) = load(path)?;
    let mut opts = options(&meta, None)?;
    opts.estimator = None;
    let mut c = Collect {
        names: Vec::new(),
        t_ns: Vec::new(),
        channels: Vec::new(),
    };
    play(&s, &opts, &mut c, None, None)?;
    let n = c.t_ns.len();
    anyhow::ensure!(
        n >= crate::noise::csv::MIN_ROWS,
        "{}: {n} samples, fewer than {} (too few for an Allan deviation)",
        path.display(),
        crate::noise::csv::MIN_ROWS
    );
    let dt_s = (c.t_ns[n - 1] - c.t_ns[0]) as f64 * 1e-9 / (n - 1) as f64;
    let mut names = c.names;
    names.resize_with(c.channels.len(), String::new);
    for (i, n) in names.iter_mut().enumerate() {
        if n.is_empty() {
            *n = format!("g{i}");
        }
    }
    Ok(crate::noise::csv::RateRecord {
        names,
        dt_s,
        channels: c.channels,
    })
}

/// Runs `replay`.
pub fn replay(a: ReplayArgs) -> anyhow::Result<()> {
    let (mut s, meta) = load(&a.session[0])?;
    for part in &a.session[1..] {
        let (next, m) = load(part)?;
        anyhow::ensure!(
            m.framing == meta.framing && m.version == meta.version,
            "{}: recorded with another link framing or gyrobridge version than {} (not a part of the same session)",
            part.display(),
            a.session[0].display()
        );
        s.raw.extend(next.raw);
    }
    let opts = options(&meta, Some(&a))?;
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
    let p = play(&s, &opts, &mut sink, None, a.speed)?;
    let stats = serde_json::json!({
        "samples": p.bridge.samples(),
        "link": p.bridge.counters(),
    });
    eprintln!(
        "gyrobridge replay: {} samples from {} link reads",
        p.bridge.samples(),
        s.raw.len()
    );
    if a.json_stats {
        eprintln!("{stats}");
    }
    Ok(())
}

/// Runs `info`.
pub fn info(a: InfoArgs) -> anyhow::Result<()> {
    let (s, meta) = load(&a.session)?;
    let duration_s = s.sample_span_ns.map_or(0.0, |(a, b)| (b - a) as f64 * 1e-9);
    let stats = s.last_stats.clone().unwrap_or(serde_json::Value::Null);
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "session": a.session,
                "recovered": s.recovered,
                "duration_s": duration_s,
                "messages": s.counts,
                "link_reads": s.raw.len(),
                "stats": stats,
                "board": s.board_json.as_ref().and_then(|b| serde_json::from_str::<serde_json::Value>(b).ok()),
                "meta": meta,
            }))?
        );
        return Ok(());
    }
    println!(
        "{}{}",
        a.session.display(),
        if s.recovered {
            " (recovered: not finished)"
        } else {
            ""
        }
    );
    println!("  gyrobridge {}, link {:?}", meta.version, meta.framing);
    println!(
        "  estimator: {}",
        meta.estimator
            .as_ref()
            .map_or("none".into(), |e| e.name.clone())
    );
    println!("  duration {duration_s:.3} s of samples");
    for (topic, n) in &s.counts {
        println!("  {topic}: {n} messages");
    }
    if !stats.is_null() {
        println!(
            "  last stats: samples {}, frames {}, crc errors {}, gaps {} (lost {}), rate {:.1} Hz",
            stats["samples"],
            stats["frames"],
            stats["crc_errors"],
            stats["seq_gaps"],
            stats["frames_lost"],
            stats["rate_hz"].as_f64().unwrap_or(0.0)
        );
    }
    if let Some(b) = &s.board_json
        && let Ok(v) = serde_json::from_str::<serde_json::Value>(b)
    {
        println!(
            "  board {} at {} Hz, {} gyros",
            v["serial"],
            v["sample_rate_hz"],
            v["channels"].as_array().map_or(0, Vec::len)
        );
    }
    Ok(())
}

/// Runs `export`.
pub fn export(a: ExportArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        a.csv.is_some() || a.candump.is_some() || a.mcap.is_some(),
        "give --csv OUT.csv, --candump OUT.log and/or --mcap OUT.mcap"
    );
    if let Some(out) = &a.mcap {
        let n = session::recover(&a.session, out).map_err(anyhow::Error::msg)?;
        eprintln!("gyrobridge export: {n} messages to {}", out.display());
        if a.csv.is_none() && a.candump.is_none() {
            return Ok(());
        }
    }
    let (s, meta) = load(&a.session)?;
    let mut opts = options(&meta, None)?;
    let mut candump = match &a.candump {
        None => None,
        Some(p) => {
            anyhow::ensure!(
                meta.framing != crate::pipeline::LinkFraming::Uart,
                "--candump: {} is a UART session",
                a.session.display()
            );
            opts.candump = Some((p.clone(), String::new()));
            let iface = match meta.framing {
                crate::pipeline::LinkFraming::Slcan { .. } => "slcan0",
                _ => "can0",
            };
            Some(crate::sink::candump::Candump::new(
                std::io::BufWriter::new(
                    std::fs::File::create(p)
                        .with_context(|| format!("cannot create {}", p.display()))?,
                ),
                iface,
            ))
        }
    };
    let out: Box<dyn Write> = match &a.csv {
        Some(p) => Box::new(
            std::fs::File::create(p).with_context(|| format!("cannot create {}", p.display()))?,
        ),
        None => Box::new(std::io::sink()),
    };
    let mut sink = TextSink::new(std::io::BufWriter::new(out), Format::Csv, false);
    let p = play(&s, &opts, &mut sink, candump.as_mut(), None)?;
    if let Some(c) = candump.as_mut() {
        c.flush()?;
    }
    eprintln!("gyrobridge export: {} samples", p.bridge.samples());
    Ok(())
}
