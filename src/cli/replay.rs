//! `gyrobridge replay`, `info` and `export`: recorded sessions.

use crate::pipeline::RunOptions;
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
    /// (their link reads are played as one stream); or a candump `-L` log of the board's
    /// CAN frames (from `run --candump`, candump or python-can), as canplayer plays one.
    #[arg(required = true, num_args = 1..)]
    pub session: Vec<PathBuf>,
    /// Another live estimator instead of the recorded one (or `none`).
    #[arg(long, value_enum)]
    pub estimator: Option<super::run::EstimatorArg>,
    /// Another noise model (as `allan --model` writes it) for the estimator.
    #[arg(long, value_name = "FILE")]
    pub noise_model: Option<PathBuf>,
    /// Detect and isolate failing gyros (true) or not (false); default: as recorded.
    #[arg(long, value_name = "BOOL")]
    pub isolate: Option<bool>,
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
    #[arg(long, value_name = "FACTOR", value_parser = super::values::speed)]
    pub speed: Option<f64>,
    /// Serve the session to the Foxglove app (or Lichtblick) over WebSocket at HOST:PORT
    /// (default 127.0.0.1:8765) instead of printing it: the topics of `run --foxglove`,
    /// with the app's playback controls (play, pause, seek, speed; --speed the first
    /// speed). Plays when a client connects; runs until Ctrl-C.
    #[arg(long, value_name = "HOST:PORT", num_args = 0..=1, default_missing_value = crate::sink::foxglove::DEFAULT_ADDR, conflicts_with_all = ["serve", "output"])]
    pub foxglove: Option<String>,
    /// Play the session back as a board instead (re-simulation from a real recording): its
    /// board info and recorded ADC counts, at its sample rate, on a pty (`uart`, or `slcan`
    /// behind a simulated adapter) or a SocketCAN interface (`can`). The board stops after
    /// the last recorded sample; with `--once` the command ends at the host's next stop.
    #[arg(long, value_enum, value_name = "LINK")]
    pub serve: Option<ServeLink>,
    /// With --serve uart|slcan: also make this symlink to the pty.
    #[arg(long, requires = "serve")]
    pub link: Option<PathBuf>,
    /// With --serve can: the SocketCAN interface.
    #[arg(long, default_value = "vcan0", requires = "serve")]
    pub iface: String,
    /// With --serve slcan|can, or a candump log: base CAN id (default: the recorded one,
    /// else 0x100).
    #[arg(long, value_parser = super::run::parse_can_id)]
    pub can_base: Option<u16>,
    /// With --serve: end when the host stops the stream (after the recording ran out).
    #[arg(long, requires = "serve")]
    pub once: bool,
}

/// The link a played-back session is served on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ServeLink {
    /// UART protocol v1 on a pseudo-tty.
    Uart,
    /// The CAN mapping behind a simulated SLCAN adapter on a pseudo-tty.
    Slcan,
    /// The CAN mapping on a SocketCAN interface.
    Can,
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

/// A byte progress bar over the reading of `path` (drawn on a terminal only).
fn reading_bar() -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(0);
    bar.set_style(
        indicatif::ProgressStyle::with_template("reading {bar:40} {bytes}/{total_bytes}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar
}

/// Reads `path` as a stream, each link read handed to `on_read` (see [`session::stream`]),
/// with a progress bar; says on stderr what was recovered or skipped.
pub(super) fn read_session(
    path: &Path,
    on_read: &mut session::OnRead<'_>,
) -> anyhow::Result<Session> {
    let bar = reading_bar();
    let s = session::stream(
        path,
        &mut |done, total| {
            bar.set_length(total);
            bar.set_position(done);
        },
        on_read,
    )
    .map_err(anyhow::Error::msg)?;
    bar.finish_and_clear();
    if s.recovered {
        eprintln!(
            "gyrobridge: {} was not finished (recovered {} link reads{})",
            path.display(),
            s.link_reads,
            s.stopped_at
                .as_ref()
                .map(|e| format!("; stopped at: {e}"))
                .unwrap_or_default()
        );
    }
    for (i, why) in s.skipped.iter().enumerate().take(SKIPPED_SHOWN) {
        eprintln!("gyrobridge: {}: damaged, skipped: {why}", path.display());
        if i + 1 == SKIPPED_SHOWN && s.skipped.len() > SKIPPED_SHOWN {
            eprintln!(
                "gyrobridge: {}: {} more damaged parts skipped",
                path.display(),
                s.skipped.len() - SKIPPED_SHOWN
            );
        }
    }
    Ok(s)
}

/// The `gyrobridge` metadata of the session at `path`, read from its start (its first
/// chunk): what a replay is set up from before its link reads are played.
fn meta_of(path: &Path) -> anyhow::Result<session::SessionMeta> {
    head_of(path)?
        .meta
        .with_context(|| format!("{}: no gyrobridge metadata record", path.display()))
}

/// The session at `path` read up to its first link read: its metadata and board records.
fn head_of(path: &Path) -> anyhow::Result<Session> {
    session::stream(path, &mut |_, _| {}, &mut |_, _| Ok(false)).map_err(anyhow::Error::msg)
}

/// The board the session at `path` records (board.toml applied), if any.
pub(super) fn recorded_board(path: &Path) -> anyhow::Result<Option<crate::board::Board>> {
    let Some(json) = head_of(path)?.board_json else {
        return Ok(None);
    };
    serde_json::from_str(&json)
        .map(Some)
        .with_context(|| format!("{}: its board record does not read", path.display()))
}

/// The metadata of a session's first part, each further part checked to be of the same
/// session (link framing and version).
fn meta_of_parts(parts: &[PathBuf]) -> anyhow::Result<session::SessionMeta> {
    let meta = meta_of(&parts[0])?;
    for part in &parts[1..] {
        let m = meta_of(part)?;
        anyhow::ensure!(
            m.framing == meta.framing && m.version == meta.version,
            "{}: recorded with another link framing or gyrobridge version than {} (not a part of the same session)",
            part.display(),
            parts[0].display()
        );
    }
    Ok(meta)
}

/// Damaged parts named one by one on stderr; the rest as a count.
const SKIPPED_SHOWN: usize = 5;

/// The error a command ends with, after doing its work on everything else, when it read a
/// damaged session (`skipped`: its damaged parts): a damaged file never passes as whole.
pub fn damaged(path: &Path, skipped: &[String]) -> anyhow::Result<()> {
    match skipped.first() {
        None => Ok(()),
        Some(first) => anyhow::bail!(
            "{}: damaged: {} part(s) skipped (the first: {first}); everything else was read",
            path.display(),
            skipped.len()
        ),
    }
}

/// A live estimator of `kind` with the defaults `run` starts from (the MPU-6000 noise).
fn fresh_estimator(kind: crate::estimate::EstimatorKind) -> crate::pipeline::EstimatorConfig {
    crate::pipeline::EstimatorConfig {
        kind,
        model: None,
        default_gyro: crate::noise::GyroNoise {
            arw_dpsh: 0.30,
            bias_instability_dph: 4.6,
            rrw_dphsh: 10.0,
            ..Default::default()
        },
        tuning: crate::estimate::Tuning::default(),
        isolate: true,
    }
}

pub(super) fn options(
    meta: &session::SessionMeta,
    a: Option<&ReplayArgs>,
) -> anyhow::Result<RunOptions> {
    let board_file = match &meta.board_toml {
        Some(t) => Some(
            crate::board::BoardFile::parse(Path::new("board.toml (recorded)"), t)
                .map_err(|e| anyhow::anyhow!("{e}"))?,
        ),
        None => None,
    };
    let mut estimator = meta.estimator.clone();
    if let Some(a) = a {
        if let Some(choice) = a.estimator {
            estimator = choice.kind().map(|kind| {
                let mut e = estimator.unwrap_or_else(|| fresh_estimator(kind));
                e.kind = kind;
                e
            });
        }
        if let (Some(on), Some(e)) = (a.isolate, estimator.as_mut()) {
            e.isolate = on;
        }
        if let Some(p) = &a.noise_model {
            let m = crate::noise::NoiseModel::load(p).map_err(anyhow::Error::msg)?;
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

/// What [`play`] played.
struct Played {
    /// The run's final statistics.
    stats: crate::pipeline::RunStats,
    /// Link reads played.
    link_reads: u64,
    /// The damaged parts skipped (of a part after the first: with its name).
    skipped: Vec<String>,
}

/// Feeds every recorded link read of the session's `parts`, in order as one stream, through
/// a fresh pipeline (the run driver over the recording) into `out`, as the files are read
/// (one chunk in memory at a time). `speed`: pace the reads at this multiple of their
/// recorded run times, else as fast as possible. A fault is an error.
fn play(
    parts: &[PathBuf],
    opts: &RunOptions,
    out: &mut dyn crate::pipeline::Output,
    speed: Option<f64>,
) -> anyhow::Result<Played> {
    let mut replay = crate::pipeline::Run::new(opts, out).replayer(speed);
    let mut skipped = Vec::new();
    let mut link_reads = 0;
    let mut ended = false;
    for (i, part) in parts.iter().enumerate() {
        // A later part of a rotated session, played on its own, has no board info on its
        // link: its own board record calibrates it.
        if let Some(b) = recorded_board(part)? {
            replay.use_recorded_board(b);
        }
        let s = read_session(part, &mut |_, r| {
            ended = !replay.feed(&r);
            Ok(!ended)
        })?;
        link_reads += s.link_reads;
        if i == 0 && replay.board_from_record() {
            eprintln!(
                "gyrobridge: {}: no board info before its first sample (a later part of a rotated session?): calibrated with the board it records; board times start at its first sample",
                part.display()
            );
        }
        skipped.extend(s.skipped.into_iter().map(|w| match i {
            0 => w,
            _ => format!("{}: {w}", part.display()),
        }));
        if ended {
            break;
        }
    }
    let stats = replay.end();
    match stats.error {
        Some(e) => anyhow::bail!("{e}"),
        None => Ok(Played {
            stats,
            link_reads,
            skipped,
        }),
    }
}

/// The calibrated rates of a session (its `parts` in order) as a rate record (for `allan`):
/// the recorded link reads through the pipeline without an estimator; the sample period
/// from the board times. Also returns the damaged parts skipped (see [`damaged`]).
pub fn rate_record(
    parts: &[PathBuf],
) -> anyhow::Result<(crate::noise::csv::RateRecord, Vec<String>)> {
    let path = parts[0].as_path();
    struct Collect {
        names: Vec<String>,
        t_ns: Vec<u64>,
        channels: Vec<Vec<f64>>,
        /// The first and last sequence numbers.
        seqs: Option<(u32, u32)>,
    }
    impl crate::pipeline::Output for Collect {
        fn event(&mut self, ev: &crate::pipeline::Event<'_>) -> std::io::Result<()> {
            use crate::pipeline::Event;
            match ev {
                Event::Board(b) => self.names = b.channels.iter().map(|c| c.name.clone()).collect(),
                Event::Sample(s) => {
                    if self.channels.len() != s.rates_dps.len() {
                        self.channels = vec![Vec::new(); s.rates_dps.len()];
                        self.t_ns.clear();
                        self.seqs = None;
                    }
                    let first = self.seqs.map_or(s.seq, |(f, _)| f);
                    self.seqs = Some((first, s.seq));
                    self.t_ns.push(s.board_time_ns);
                    for (c, r) in self.channels.iter_mut().zip(&s.rates_dps) {
                        c.push(*r);
                    }
                }
                _ => {}
            }
            Ok(())
        }
    }
    let meta = meta_of_parts(parts)?;
    let mut opts = options(&meta, None)?;
    opts.estimator = None;
    let mut c = Collect {
        names: Vec::new(),
        t_ns: Vec::new(),
        channels: Vec::new(),
        seqs: None,
    };
    let played = play(parts, &opts, &mut c, None)?;
    let n = c.t_ns.len();
    anyhow::ensure!(
        n >= crate::noise::csv::MIN_ROWS,
        "{}: {n} samples, fewer than {} (too few for an Allan deviation)",
        path.display(),
        crate::noise::csv::MIN_ROWS
    );
    let seq_steps = c.seqs.map_or(0, |(f, l)| l.wrapping_sub(f));
    let dt_s = crate::noise::csv::sample_period_s(
        (c.t_ns[n - 1] as f64 - c.t_ns[0] as f64) * 1e-9,
        n,
        f64::from(seq_steps),
    );
    anyhow::ensure!(
        dt_s > 0.0,
        "{}: board time does not advance over its {n} samples (a frozen tick counter)",
        path.display()
    );
    let mut names = c.names;
    names.resize_with(c.channels.len(), String::new);
    for (i, n) in names.iter_mut().enumerate() {
        if n.is_empty() {
            *n = format!("g{i}");
        }
    }
    Ok((
        crate::noise::csv::RateRecord {
            names,
            dt_s,
            channels: c.channels,
        },
        played.skipped,
    ))
}

/// The recorded board and ADC counts of a session (or candump log) as a simulated board's
/// configuration: `feed` plays the recording into the output it is given.
fn playback_config(
    feed: &mut dyn FnMut(&mut dyn crate::pipeline::Output) -> anyhow::Result<()>,
) -> anyhow::Result<crate::sim::board::SimConfig> {
    let mut counts = Vec::new();
    let mut board = None;
    let mut c = |ev: &crate::pipeline::Event<'_>| match ev {
        crate::pipeline::Event::Board(b) => board = Some((*b).clone()),
        crate::pipeline::Event::Sample(s) => counts.push(crate::sim::board::Playback {
            counts: s.counts,
            temperature_centi_c: s.temperature_c.map(|t| (t * 100.0).round() as i16),
        }),
        _ => {}
    };
    feed(&mut crate::pipeline::OnEvent(&mut c))?;
    let board = board.context("the recording has no board info (nothing to play back)")?;
    anyhow::ensure!(
        !counts.is_empty(),
        "the recording has no samples to play back"
    );
    let n = board.channels.len();
    let mut cfg = crate::sim::board::SimConfig::new(crate::noise::NoiseModel::uniform(
        n,
        crate::noise::GyroNoise::default(),
    ));
    cfg.serial = board.serial.clone();
    cfg.rate_hz = board.sample_rate_hz;
    cfg.tick_rate_hz = board.tick_rate_hz;
    cfg.adc_bits = board.adc.bits;
    cfg.vref_v = board.adc.vref_v;
    cfg.polarity = board.adc.polarity;
    cfg.temperature = board.has_temperature;
    cfg.scale_factor_mv_per_dps = board
        .channels
        .iter()
        .map(|ch| ch.scale_factor_mv_per_dps)
        .collect();
    cfg.null_v = board.channels.iter().map(|ch| ch.null_v).collect();
    cfg.playback = Some(counts.into());
    Ok(cfg)
}

/// Whether `path` is a candump `-L` log (its first byte `(`) rather than a session.
fn is_candump(path: &Path) -> bool {
    use std::io::Read as _;
    let mut first = [0u8; 1];
    std::fs::File::open(path).is_ok_and(|mut f| f.read_exact(&mut first).is_ok())
        && first[0] == b'('
}

/// Plays the board's frames of the candump `-L` log at `path` (every frame but those marked
/// ` T`, sent by the host that logged them) through a fresh pipeline into `out` (as SLCAN
/// text at their logged times, identifiers from `base`), as the file is read; an estimator
/// only if `opts` has one. Bad lines are errors naming the line.
fn play_candump(
    path: &Path,
    base: u16,
    opts: &RunOptions,
    out: &mut dyn crate::pipeline::Output,
) -> anyhow::Result<crate::pipeline::RunStats> {
    use std::io::BufRead as _;
    anyhow::ensure!(
        std::fs::metadata(path).is_ok_and(|m| m.is_file()),
        "{}: not a regular file",
        path.display()
    );
    let file =
        std::fs::File::open(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut opts = opts.clone();
    opts.framing = crate::pipeline::LinkFraming::Slcan {
        base,
        bitrate_index: 8,
    };
    let mut replay = crate::pipeline::Run::new(&opts, out).replayer(None);
    let mut first_ns = None;
    let mut text = Vec::with_capacity(32);
    for (i, line) in std::io::BufReader::new(file).lines().enumerate() {
        let line = line.with_context(|| format!("{}:{}", path.display(), i + 1))?;
        if line.trim().is_empty() {
            continue;
        }
        let l = crate::sink::candump::parse_line(&line)
            .map_err(|e| anyhow::anyhow!("{}:{}: {e}", path.display(), i + 1))?;
        if l.sent == Some(true) {
            continue;
        }
        let t0 = *first_ns.get_or_insert(l.t_ns);
        text.clear();
        crate::protocol::slcan::write_frame(&l.frame, None, &mut text);
        let read = crate::pipeline::RawRead {
            rx_ns: l.t_ns,
            now_s: (l.t_ns - t0) as f64 * 1e-9,
            data: text.clone(),
        };
        if !replay.feed(&read) {
            break;
        }
    }
    let stats = replay.end();
    match stats.error {
        Some(e) => anyhow::bail!("{e}"),
        None => Ok(stats),
    }
}

/// Runs `replay --serve`: the session (or candump log) as a board.
async fn serve(a: &ReplayArgs, opts: &RunOptions, how: ServeLink) -> anyhow::Result<()> {
    let recorded_base = match opts.framing {
        crate::pipeline::LinkFraming::Slcan { base, .. }
        | crate::pipeline::LinkFraming::SocketCan { base } => Some(base),
        crate::pipeline::LinkFraming::Uart => None,
    };
    let base = a.can_base.or(recorded_base).unwrap_or(0x100);
    let mut cfg = if is_candump(&a.session[0]) {
        let mut opts = opts.clone();
        opts.estimator = None;
        playback_config(&mut |out| play_candump(&a.session[0], base, &opts, out).map(|_| ()))?
    } else {
        let mut opts = opts.clone();
        opts.estimator = None;
        playback_config(&mut |out| play(&a.session, &opts, out, None).map(|_| ()))?
    };
    if how == ServeLink::Can {
        // No serial line: pace by the sample clock only.
        cfg.baud = 100_000_000;
    }
    let samples = cfg.playback.as_ref().map_or(0, |p| p.len());
    eprintln!(
        "gyrobridge replay: serving {samples} recorded samples of {} as a board",
        a.session[0].display()
    );
    super::sim::serve(
        cfg,
        super::sim::Serving {
            bitrate_bps: None,
            link: a.link.clone(),
            can_base: (how != ServeLink::Uart).then_some(base),
            iface: (how == ServeLink::Can).then(|| a.iface.clone()),
            opts: crate::sim::serve::ServeOptions {
                once: a.once,
                ..Default::default()
            },
            unplug_at_s: Vec::new(),
            replug_after_s: 0.0,
            stall_at_s: Vec::new(),
            stall_for_s: 0.0,
            json_stats: a.json_stats,
        },
    )
    .await
}

/// `replay` of a candump `-L` log (`--serve`: as a board; else its samples calibrated as
/// the board describes itself, with `--estimator` if given).
async fn replay_candump(a: &ReplayArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        a.session.len() == 1,
        "a candump log is replayed on its own (several inputs are the parts of one session)"
    );
    let opts = RunOptions {
        estimator: a.estimator.and_then(|c| c.kind()).map(|kind| {
            let mut e = fresh_estimator(kind);
            e.isolate = a.isolate.unwrap_or(true);
            e
        }),
        ..RunOptions::default()
    };
    if let Some(how) = a.serve {
        return serve(a, &opts, how).await;
    }
    let base = a.can_base.unwrap_or(0x100);
    let mut sink = super::text_sink(a.output.as_deref(), a.out, a.raw, false)?;
    let st = play_candump(&a.session[0], base, &opts, &mut sink)?;
    sink.finish()?;
    eprintln!(
        "gyrobridge replay: {} samples from the candump log {}",
        st.samples,
        a.session[0].display()
    );
    if a.json_stats {
        eprintln!(
            "{}",
            serde_json::json!({ "samples": st.samples, "link": st.link })
        );
    }
    Ok(())
}

/// Runs `replay`.
pub async fn replay(a: ReplayArgs) -> anyhow::Result<()> {
    if let Some(out) = &a.output {
        let mut inputs: Vec<(&str, &Path)> =
            a.session.iter().map(|p| ("SESSION", p.as_path())).collect();
        if let Some(m) = &a.noise_model {
            inputs.push(("--noise-model", m));
        }
        super::files::distinct(&inputs, &[("--output", out)])?;
    }
    if is_candump(&a.session[0]) {
        return replay_candump(&a).await;
    }
    let meta = meta_of_parts(&a.session)?;
    if let Some(how) = a.serve {
        let opts = options(&meta, None)?;
        return serve(&a, &opts, how).await;
    }
    let opts = options(&meta, Some(&a))?;
    if let Some(addr) = &a.foxglove {
        return super::playback::serve(a.session.clone(), opts, addr, a.speed).await;
    }
    let mut sink = super::text_sink(a.output.as_deref(), a.out, a.raw, false)?;
    let played = play(&a.session, &opts, &mut sink, a.speed)?;
    let st = &played.stats;
    let stats = serde_json::json!({
        "samples": st.samples,
        "link": st.link,
    });
    eprintln!(
        "gyrobridge replay: {} samples from {} link reads",
        st.samples, played.link_reads
    );
    if a.json_stats {
        eprintln!("{stats}");
    }
    damaged(&a.session[0], &played.skipped)
}

/// Runs `info`.
pub fn info(a: InfoArgs) -> anyhow::Result<()> {
    let s = read_session(&a.session, &mut |_, _| Ok(true))?;
    let meta = s
        .meta
        .clone()
        .with_context(|| format!("{}: no gyrobridge metadata record", a.session.display()))?;
    let duration_s = s.sample_span_ns.map_or(0.0, |(a, b)| (b - a) as f64 * 1e-9);
    let stats = s.last_stats.clone().unwrap_or(serde_json::Value::Null);
    if a.json {
        super::outln!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "session": a.session,
                "recovered": s.recovered,
                "duration_s": duration_s,
                "messages": s.counts,
                "link_reads": s.link_reads,
                "skipped": s.skipped,
                "stats": stats,
                "board": s.board_json.as_ref().and_then(|b| serde_json::from_str::<serde_json::Value>(b).ok()),
                "meta": meta,
            }))?
        );
        return damaged(&a.session, &s.skipped);
    }
    super::outln!(
        "{}{}",
        a.session.display(),
        if s.recovered {
            " (recovered: not finished)"
        } else {
            ""
        }
    );
    super::outln!("  gyrobridge {}, link {}", meta.version, meta.framing);
    super::outln!(
        "  estimator: {}",
        meta.estimator.as_ref().map_or("none", |e| e.kind.name())
    );
    super::outln!("  duration {duration_s:.3} s of samples");
    for (topic, n) in &s.counts {
        super::outln!("  {topic}: {n} messages");
    }
    if !stats.is_null() {
        super::outln!(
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
        super::outln!(
            "  board {} at {} Hz, {} gyros",
            v["serial"],
            v["sample_rate_hz"],
            v["channels"].as_array().map_or(0, Vec::len)
        );
    }
    if !s.skipped.is_empty() {
        super::outln!("  damaged: {} part(s) skipped", s.skipped.len());
    }
    damaged(&a.session, &s.skipped)
}

/// Runs `export`.
pub fn export(a: ExportArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        a.csv.is_some() || a.candump.is_some() || a.mcap.is_some(),
        "give --csv OUT.csv, --candump OUT.log and/or --mcap OUT.mcap"
    );
    let outputs = super::files::given(&[
        ("--csv", a.csv.as_deref()),
        ("--candump", a.candump.as_deref()),
        ("--mcap", a.mcap.as_deref()),
    ]);
    super::files::distinct(&[("SESSION", &a.session)], &outputs)?;
    if let Some(out) = &a.mcap {
        // Written beside OUT and put in place when whole: a damaged session that stops
        // the copy half-way leaves nothing behind.
        let f = super::files::NewFile::create(out)?;
        let (n, end) = session::recover(&a.session, f.tmp_path()).map_err(anyhow::Error::msg)?;
        f.commit()?;
        eprintln!("gyrobridge export: {n} messages to {}", out.display());
        if a.csv.is_none() && a.candump.is_none() {
            return damaged(&a.session, &end.skipped);
        }
    }
    let meta = meta_of(&a.session)?;
    let mut opts = options(&meta, None)?;
    let candump = match &a.candump {
        None => None,
        Some(p) => {
            anyhow::ensure!(
                meta.framing != crate::pipeline::LinkFraming::Uart,
                "--candump: {} is a UART session",
                a.session.display()
            );
            opts.log_can_frames = true;
            // The interface the session was recorded on; an SLCAN adapter's frames as
            // slcan0 (the name slcand gives it).
            let iface = match (meta.framing, &meta.link) {
                (crate::pipeline::LinkFraming::Slcan { .. }, _) => "slcan0",
                (_, Some(l)) => l.as_str(),
                _ => "can0",
            };
            let f = super::files::NewFile::create(p)?;
            let c = crate::sink::candump::Candump::new(std::io::BufWriter::new(f.writer()?), iface);
            Some((c, f))
        }
    };
    let csv = a
        .csv
        .as_deref()
        .map(super::files::NewFile::create)
        .transpose()?;
    let out: Box<dyn Write> = match &csv {
        Some(f) => Box::new(f.writer()?),
        None => Box::new(std::io::sink()),
    };
    let mut fan = crate::pipeline::Fanout::new();
    fan.add(TextSink::new(
        std::io::BufWriter::new(out),
        Format::Csv,
        false,
    ));
    let candump = candump.map(|(c, f)| {
        fan.add(c);
        f
    });
    let played = play(std::slice::from_ref(&a.session), &opts, &mut fan, None)?;
    drop(fan);
    // Complete: put in place.
    for f in csv.into_iter().chain(candump) {
        f.commit()?;
    }
    eprintln!("gyrobridge export: {} samples", played.stats.samples);
    damaged(&a.session, &played.skipped)
}
