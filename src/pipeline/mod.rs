//! Orchestration: a link (any async byte stream) in, sinks out, stats and shutdown.
//!
//! [`run`] drives a [`Bridge`] (the sans-IO link logic) over a transport, hands every
//! calibrated sample to a [`SampleSink`], reports [`RunStats`] once a second, and on the
//! deadline or on shutdown stops the board and drains the link before returning.

pub mod bridge;
pub mod record;

pub use bridge::{Bridge, CalibratedSample, Notice, Output, Phase};

use crate::board::BoardFile;
use crate::protocol::LinkCounters;
use std::time::{Duration, SystemTime, UNIX_EPOCH};
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};
use tokio::sync::watch;
use tokio::time::Instant;

/// Where calibrated samples go.
pub trait SampleSink {
    /// One calibrated sample.
    fn sample(&mut self, s: &CalibratedSample) -> std::io::Result<()>;
    /// Called about once a second and at the end: push buffered output out.
    fn flush(&mut self) -> std::io::Result<()>;
    /// The board description, whenever it becomes known or changes (before its samples).
    fn board(&mut self, _board: &crate::board::Board) {}
}

/// Which array estimator runs live, and the noise model it assumes.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EstimatorConfig {
    /// Estimator name (see [`crate::estimate::LIVE`]).
    pub name: String,
    /// The noise model the estimator assumes; `None`: `default_gyro` for every gyro,
    /// independent.
    pub model: Option<crate::noise::model::NoiseModelFile>,
    /// Per-gyro parameters used when there is no model file.
    pub default_gyro: crate::noise::model::GyroParams,
    /// Tuning (paper rho, jerk PSD, zero-rate period, drift prior).
    pub tuning: crate::estimate::Tuning,
    /// Detect failing gyros and leave them out ([`crate::estimate::Isolating`]). Sessions
    /// recorded before this existed ran without: they read as `false`.
    #[serde(default)]
    pub isolate: bool,
}

impl EstimatorConfig {
    /// The estimator for `board` (its gyro count and sample rate).
    pub fn build(
        &self,
        board: &crate::board::Board,
    ) -> Result<Box<dyn crate::estimate::Estimator>, String> {
        let n = board.channels.len();
        let model = match &self.model {
            Some(m) if m.n() != n => {
                return Err(format!(
                    "the noise model has {} gyros but the board has {n}",
                    m.n()
                ));
            }
            Some(m) => m.clone(),
            None => crate::noise::model::NoiseModelFile {
                rate_hz: None,
                white_correlation: None,
                drift_correlation: None,
                gyro: vec![self.default_gyro.clone(); n],
            },
        };
        let mat = |v: Vec<Vec<f64>>| nalgebra::DMatrix::from_fn(n, n, |i, j| v[i][j]);
        let noise = crate::estimate::ArrayNoise::from_ieee952(
            &model.gyro.iter().map(|g| g.arw_dpsh).collect::<Vec<_>>(),
            &model.gyro.iter().map(|g| g.rrw_dphsh).collect::<Vec<_>>(),
            &mat(model.white()),
            &mat(model.drift()),
            f64::from(board.sample_rate_hz),
        );
        if self.isolate {
            Ok(Box::new(crate::estimate::Isolating::new(
                &self.name,
                &noise,
                &self.tuning,
            )?))
        } else {
            crate::estimate::build(&self.name, &noise, &self.tuning)
        }
    }
}

/// The framing on the link.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum LinkFraming {
    /// Protocol frames on a serial line.
    #[default]
    Uart,
    /// CAN frames through an SLCAN adapter on a serial line.
    Slcan {
        /// Base identifier of the board's frames.
        base: u16,
        /// Bitrate index `S0` .. `S8` the adapter is opened at.
        bitrate_index: u8,
    },
    /// CAN frames of a SocketCAN interface, as the SocketCAN transport's SLCAN text.
    SocketCan {
        /// Base identifier of the board's frames.
        base: u16,
    },
}

/// What a run is told.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// The framing on the link.
    pub framing: LinkFraming,
    /// Write every CAN frame received and sent here, candump `-L` format, on this interface
    /// name (CAN links only).
    pub candump: Option<(std::path::PathBuf, String)>,
    /// The live estimator, if any.
    pub estimator: Option<EstimatorConfig>,
    /// Result frames back to the board: `None` every sample, `Some(0.0)` never, else at most
    /// this many per second (Hz of board time).
    pub send_results_hz: Option<f64>,
    /// Stop after this many seconds of streaming (host time).
    pub seconds: Option<f64>,
    /// Overrides of the board description.
    pub board_file: Option<BoardFile>,
    /// Sample rate to ask the board for, Hz.
    pub set_rate_hz: Option<u32>,
}

/// Counters and rates of a run.
#[derive(Debug, Clone, Default, serde::Serialize, schemars::JsonSchema)]
pub struct RunStats {
    /// Calibrated samples delivered.
    pub samples: u64,
    /// Link counters (frames, bytes, CRC errors, gaps, ...).
    #[serde(flatten)]
    pub link: LinkCounters,
    /// Samples refused for a channel count that differs from the board's.
    pub channel_mismatch: u64,
    /// Samples lost because board info never arrived.
    pub samples_dropped_early: u64,
    /// Samples stamped with the link's own receive time (SocketCAN kernel timestamps).
    pub samples_kernel_timed: u64,
    /// Time since the run began, s.
    pub elapsed_s: f64,
    /// Sample rate over the last report interval, Hz.
    pub rate_hz: f64,
    /// Estimated board-clock drift against the host, ppm.
    pub clock_drift_ppm: f64,
    /// Board serial, once known.
    pub board_serial: Option<String>,
    /// Board sample rate, Hz, once known.
    pub board_rate_hz: Option<u32>,
    /// Times the link was lost and opened again.
    pub reconnects: u64,
    /// Times a gyro was isolated as failing.
    pub gyro_isolations: u64,
    /// Times an isolated gyro was taken back.
    pub gyro_readmissions: u64,
    /// Gyros isolated now (indices).
    pub gyros_isolated: Vec<usize>,
    /// Why the run ended early, if it did.
    pub error: Option<String>,
}

fn result_msg(seq: u32, e: &crate::estimate::Estimate) -> crate::protocol::ResultMsg {
    crate::protocol::ResultMsg {
        sample_seq: seq,
        fused_rate_dps: e.rate_dps as f32,
        fused_sigma_dps: e.rate_sigma_dps as f32,
        gyros: e
            .drift_dps
            .iter()
            .zip(&e.drift_sigma_dps)
            .take(crate::protocol::MAX_GYROS)
            .map(|(&d, &s)| crate::protocol::GyroEstimate {
                drift_dps: d as f32,
                drift_sigma_dps: s as f32,
            })
            .collect(),
    }
}

/// A session being recorded: what `run` hands to it (see `crate::session`).
pub trait Recorder {
    /// Bytes as read from the link at UNIX time `rx_ns` and run time `now_s` (s since the
    /// run began).
    fn raw(&mut self, rx_ns: i64, now_s: f64, bytes: &[u8]) -> std::io::Result<()>;
    /// A calibrated sample (with its estimate).
    fn sample(&mut self, s: &CalibratedSample) -> std::io::Result<()>;
    /// The board, once known.
    fn board(&mut self, _b: &crate::board::Board) -> std::io::Result<()> {
        Ok(())
    }
    /// Statistics, once a second and at the end.
    fn stats(&mut self, rx_ns: i64, s: &RunStats) -> std::io::Result<()>;
    /// A notice (decode error, status, nack), as text.
    fn notice(&mut self, rx_ns: i64, text: &str) -> std::io::Result<()>;
    /// A result sent back to the board.
    fn result(&mut self, rx_ns: i64, r: &crate::protocol::ResultMsg) -> std::io::Result<()>;
}

/// What happens to received bytes, the same live and in replay: the bridge, the live
/// estimator, the results due back to the board.
pub struct Processor {
    /// The sans-IO bridge.
    pub bridge: Bridge,
    estimator_cfg: Option<EstimatorConfig>,
    estimator: Option<Box<dyn crate::estimate::Estimator>>,
    /// Results queued for the board since the last [`Processor::take_results`].
    results: Vec<crate::protocol::ResultMsg>,
    last_result_ns: Option<u64>,
    result_period_ns: Option<u64>,
    /// A fault that ends the run (a board file that does not fit, an estimator that cannot
    /// be built).
    pub fatal: Option<String>,
    /// The first sink error.
    pub sink_error: Option<std::io::Error>,
    /// Isolation events not yet handed on.
    isolation: Vec<crate::estimate::IsolationEvent>,
    /// Gyros isolated so far (events), and taken back.
    pub isolations: u64,
    /// Gyros taken back so far.
    pub readmissions: u64,
    /// Gyros isolated now (bit i: gyro i).
    pub isolated_mask: u32,
    /// Gyro count and sample rate (Hz) the estimator was built for.
    built_for: Option<(usize, u32)>,
}

/// The codec of a framing.
pub fn codec_for(framing: LinkFraming, log: bool) -> Box<dyn crate::protocol::codec::Codec> {
    use crate::protocol::codec::{SlcanHost, UartCodec};
    match framing {
        LinkFraming::Uart => Box::new(UartCodec::new()),
        LinkFraming::Slcan {
            base,
            bitrate_index,
        } => Box::new(SlcanHost::new(base, Some(bitrate_index), log)),
        LinkFraming::SocketCan { base } => Box::new(SlcanHost::new(base, None, log)),
    }
}

impl Processor {
    /// A processor for `opts` (framing, board file, rate, estimator, results).
    pub fn new(opts: &RunOptions) -> Processor {
        Processor {
            bridge: Bridge::with_codec(
                codec_for(opts.framing, opts.candump.is_some()),
                opts.board_file.clone(),
                opts.set_rate_hz,
            ),
            estimator_cfg: opts.estimator.clone(),
            estimator: None,
            results: Vec::new(),
            last_result_ns: None,
            result_period_ns: match opts.send_results_hz {
                None => Some(0u64),
                Some(hz) if hz > 0.0 => Some((1e9 / hz) as u64),
                Some(_) => None,
            },
            fatal: None,
            sink_error: None,
            isolation: Vec::new(),
            isolations: 0,
            readmissions: 0,
            isolated_mask: 0,
            built_for: None,
        }
    }

    /// Bytes read at UNIX time `rx_ns` and run time `now_s`: samples (with estimates) go to
    /// `sink` and `recorder`, results are queued on the bridge.
    pub fn receive(
        &mut self,
        bytes: &[u8],
        rx_ns: i64,
        now_s: f64,
        sink: &mut dyn SampleSink,
        mut recorder: Option<&mut (dyn Recorder + '_)>,
        on_notice: &mut dyn FnMut(&Notice),
    ) {
        let Processor {
            bridge,
            estimator_cfg,
            estimator,
            results,
            last_result_ns,
            result_period_ns,
            fatal,
            sink_error,
            isolation,
            built_for,
            ..
        } = self;
        let mut emit = |o: Output<'_>| match o {
            Output::Board(b) => {
                sink.board(b);
                if let Some(r) = recorder.as_deref_mut()
                    && let Err(e) = r.board(b)
                {
                    sink_error.get_or_insert(e);
                }
                // Built again only when the array changed: board info repeated after a reset
                // or a reconnection keeps the drift estimates (the same gyros).
                let shape = (b.channels.len(), b.sample_rate_hz);
                if let Some(cfg) = estimator_cfg
                    && (estimator.is_none() || *built_for != Some(shape))
                {
                    *built_for = Some(shape);
                    match cfg.build(b) {
                        Ok(e) => *estimator = Some(e),
                        Err(e) => *fatal = Some(format!("estimator {}: {e}", cfg.name)),
                    }
                }
            }
            Output::Sample(s) => {
                let mut owned;
                let s = match estimator.as_mut() {
                    // A late sample is older than what the estimator has seen: skipped.
                    Some(est) if !s.late => {
                        owned = s.clone();
                        let e = est.update(s.board_time_ns as f64 * 1e-9, &s.rates_dps);
                        let due = result_period_ns.is_some_and(|p| {
                            last_result_ns.is_none_or(|l| s.board_time_ns >= l + p)
                        });
                        if due {
                            *last_result_ns = Some(s.board_time_ns);
                            results.push(result_msg(s.seq, e));
                        }
                        owned.estimate = Some(e.clone());
                        isolation.extend(est.take_isolation_events());
                        &owned
                    }
                    _ => s,
                };
                if sink_error.is_none()
                    && let Err(e) = sink.sample(s)
                {
                    *sink_error = Some(e);
                }
                if let Some(r) = recorder.as_deref_mut()
                    && let Err(e) = r.sample(s)
                {
                    sink_error.get_or_insert(e);
                }
            }
        };
        if let Err(e) = bridge.receive(bytes, rx_ns, now_s, &mut emit, &mut |n| on_notice(&n)) {
            *fatal = Some(e.to_string());
        }
        for ev in std::mem::take(isolation) {
            if ev.isolated {
                self.isolations += 1;
                self.isolated_mask |= 1 << ev.gyro;
            } else {
                self.readmissions += 1;
                self.isolated_mask &= !(1 << ev.gyro);
            }
            on_notice(&Notice::Isolation(ev));
        }
        let rs = std::mem::take(results);
        for r in rs {
            if let Some(rec) = recorder.as_deref_mut()
                && let Err(e) = rec.result(rx_ns, &r)
            {
                sink_error.get_or_insert(e);
            }
            bridge.send_result(r);
        }
    }
}

impl Processor {
    /// Puts the isolation counts into `st`.
    pub fn isolation_stats(&self, st: &mut RunStats) {
        st.gyro_isolations = self.isolations;
        st.gyro_readmissions = self.readmissions;
        st.gyros_isolated = (0..32)
            .filter(|i| self.isolated_mask >> i & 1 == 1)
            .collect();
    }
}

/// Host time now, ns since the UNIX epoch.
pub fn host_now_ns() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as i64)
}

fn stats_of(b: &Bridge, t0: Instant, rate_hz: f64) -> RunStats {
    RunStats {
        samples: b.samples(),
        link: *b.counters(),
        channel_mismatch: b.channel_mismatch(),
        samples_dropped_early: b.samples_dropped_early(),
        samples_kernel_timed: b.samples_link_timed(),
        elapsed_s: t0.elapsed().as_secs_f64(),
        rate_hz,
        clock_drift_ppm: b.clock().drift_ppm(),
        board_serial: b.board().map(|x| x.serial.clone()),
        board_rate_hz: b.board().map(|x| x.sample_rate_hz),
        reconnects: 0,
        gyro_isolations: 0,
        gyro_readmissions: 0,
        gyros_isolated: Vec::new(),
        error: None,
    }
}

/// Runs the bridge over `link` until the deadline, `shutdown`, or a link failure. Returns
/// the final statistics in every case; `error` says why a run ended early. Sink errors end
/// the run too (e.g. a closed stdout).
pub async fn run<L>(
    link: L,
    opts: RunOptions,
    sink: &mut dyn SampleSink,
    on_stats: &mut dyn FnMut(&RunStats),
    on_notice: &mut dyn FnMut(&Notice),
    shutdown: watch::Receiver<bool>,
) -> RunStats
where
    L: AsyncRead + AsyncWrite + Unpin,
{
    run_recorded(link, opts, sink, on_stats, on_notice, shutdown, None, None).await
}

/// How to open the link again after it was lost (an unplugged USB adapter, a pty whose
/// simulator restarted): called with backoff (50 ms doubling to 250 ms) until it succeeds,
/// the deadline passes or a shutdown is asked for.
pub type Reopen<'a, L> = &'a mut (dyn FnMut() -> std::io::Result<L> + Send);

/// A streaming link silent this long (at least; 20 sample periods for slow boards) is
/// treated as lost when it can be reopened, s.
pub const STALL_S: f64 = 2.0;

/// Longest wait between two attempts to open a lost link again, s.
pub const REOPEN_MAX_WAIT_S: f64 = 0.25;

/// [`run`], recording the session into `recorder`: every read from the link (for an exact
/// replay), every sample, notice, result and the statistics; and, with `reopen`, surviving
/// the loss of the link (EOF, EIO, hang-up): it is opened again with backoff, the handshake
/// restarts, the counters and the time mapping go on, and the frames sent meanwhile are
/// counted lost by their sequence numbers.
#[allow(clippy::too_many_arguments)] // each is a different role: link, config, outputs, hooks
pub async fn run_recorded<L>(
    link: L,
    opts: RunOptions,
    sink: &mut dyn SampleSink,
    on_stats: &mut dyn FnMut(&RunStats),
    on_notice: &mut dyn FnMut(&Notice),
    mut shutdown: watch::Receiver<bool>,
    mut recorder: Option<&mut (dyn Recorder + '_)>,
    mut reopen: Option<Reopen<'_, L>>,
) -> RunStats
where
    L: AsyncRead + AsyncWrite + Unpin,
{
    let mut reconnects = 0u64;
    let mut last_rx = Instant::now();
    // None only while a lost link is being opened again (its old handle closed first: a
    // serial port is opened for exclusive use).
    let mut link = Some(link);
    let t0 = Instant::now();
    let mono = |t: Instant| t.duration_since(t0).as_secs_f64();
    let mut p = Processor::new(&opts);
    let mut candump = match &opts.candump {
        None => None,
        Some((path, iface)) => match std::fs::File::create(path) {
            Ok(f) => Some(crate::sink::candump::Candump::new(
                std::io::BufWriter::new(f),
                iface,
            )),
            Err(e) => {
                return RunStats {
                    error: Some(format!("cannot create {}: {e}", path.display())),
                    ..RunStats::default()
                };
            }
        },
    };
    p.bridge.begin(0.0);
    let mut buf = vec![0u8; 64 * 1024];
    let mut stream_start: Option<Instant> = None;
    let mut next_stats = t0 + Duration::from_secs(1);
    let (mut last_samples, mut last_stats_t) = (0u64, t0);
    let mut error: Option<String> = None;
    let mut shutdown_seen = false;
    let notice_log = |rec: &mut Option<&mut (dyn Recorder + '_)>, n: &Notice| {
        if let Some(r) = rec.as_deref_mut() {
            let _ = r.notice(host_now_ns(), &notice_text(n));
        }
    };
    loop {
        // Set when the link went away (a read or a write failed, or the watchdog fired):
        // handled after the select, where nothing borrows the link.
        let mut lost: Option<String> = None;
        if !p.bridge.output().is_empty() {
            let Some(l) = link.as_mut() else { break };
            match l.write_all(p.bridge.output()).await {
                Ok(()) => {}
                // After a stop, the board going away is the end of the run, not a fault.
                Err(_) if p.bridge.phase() == Phase::Stop => break,
                Err(e) if reopen.is_some() => lost = Some(format!("write failed: {e}")),
                Err(e) => {
                    error = Some(format!("link write failed: {e}"));
                    break;
                }
            }
            // What could not be written was for a board that is gone.
            p.bridge.output().clear();
        }
        if let Some(c) = candump.as_mut() {
            let t = host_now_ns();
            for (_, f) in p.bridge.take_can_log() {
                if let Err(e) = c.write(t, &f) {
                    error = Some(format!("candump write failed: {e}"));
                }
            }
            if error.is_some() {
                break;
            }
        }
        if p.bridge.phase() == Phase::Done {
            if p.bridge.board().is_none() && error.is_none() {
                error = Some(format!(
                    "no board answered: no board info after {} requests over {:.1} s (is a board connected, at this line speed?)",
                    bridge::INFO_ATTEMPTS,
                    f64::from(bridge::INFO_ATTEMPTS) * bridge::RETRY_S
                ));
            }
            break;
        }
        if stream_start.is_none() && matches!(p.bridge.phase(), Phase::Start | Phase::Stream) {
            stream_start = Some(Instant::now());
        }
        let deadline = match (opts.seconds, stream_start) {
            (Some(s), Some(st)) if p.bridge.phase() != Phase::Stop => {
                Some(st + Duration::from_secs_f64(s))
            }
            _ => None,
        };
        let timer = p
            .bridge
            .next_timer_s()
            .map(|s| t0 + Duration::from_secs_f64(s.max(0.0)));
        // Stall watchdog: streaming, and nothing at all arrived for STALL_S (or 20 sample
        // periods of a slow board): the link is treated as lost when it can be reopened.
        let stall_s = p.bridge.board().map_or(STALL_S, |b| {
            STALL_S.max(20.0 / f64::from(b.sample_rate_hz.max(1)))
        });
        let stall_at = (reopen.is_some() && p.bridge.phase() == Phase::Stream)
            .then(|| last_rx + Duration::from_secs_f64(stall_s));
        let wake = [Some(next_stats), deadline, timer, stall_at]
            .into_iter()
            .flatten()
            .min()
            .expect("stats tick always set");
        if lost.is_none() {
            tokio::select! {
                r = link.as_mut().expect("open while running").read(&mut buf) => {
                    let n = match r {
                        // After a stop, the board going away is the end of the run, not a fault.
                        Ok(0) if p.bridge.phase() == Phase::Stop => break,
                        Err(_) if p.bridge.phase() == Phase::Stop => break,
                        Ok(0) if reopen.is_some() => { lost = Some("end of file".to_string()); 0 }
                        Err(e) if reopen.is_some() => { lost = Some(e.to_string()); 0 }
                        Ok(0) => { error = Some("link closed (end of file)".into()); break; }
                        Ok(n) => n,
                        Err(e) => { error = Some(format!("link read failed: {e}")); break; }
                    };
                    // n == 0: the link was lost, handled after the select (the read no longer
                    // borrows the link there).
                    if n > 0 {
                        let rx_ns = host_now_ns();
                        last_rx = Instant::now();
                        let now = mono(Instant::now());
                        if let Some(r) = recorder.as_deref_mut()
                            && let Err(e) = r.raw(rx_ns, now, &buf[..n])
                        {
                            p.sink_error.get_or_insert(e);
                        }
                        let mut notices = Vec::new();
                        p.receive(&buf[..n], rx_ns, now, sink, recorder.as_deref_mut(), &mut |n| {
                            notices.push(n.clone())
                        });
                        for n in &notices {
                            on_notice(n);
                            notice_log(&mut recorder, n);
                        }
                        if let Some(c) = candump.as_mut() {
                            // Received frames carry the time their bytes arrived; frames sent in
                            // answer the time they were queued.
                            let t_tx = host_now_ns();
                            for (sent, f) in p.bridge.take_can_log() {
                                if let Err(e) = c.write(if sent { t_tx } else { rx_ns }, &f) {
                                    p.fatal = Some(format!("candump write failed: {e}"));
                                }
                            }
                        }
                        if let Some(e) = p.sink_error.take() {
                            error = Some(format!("output failed: {e}"));
                            p.bridge.finish(now);
                        }
                        if p.fatal.is_some() {
                            break;
                        }
                    }
                }
                _ = tokio::time::sleep_until(wake) => {
                    let now_i = Instant::now();
                    let now = mono(now_i);
                    if stall_at.is_some_and(|d| now_i >= d) {
                        lost = Some(format!("stalled: no data for {stall_s:.1} s"));
                    }
                    if let Some(n) = p.bridge.tick(now) {
                        on_notice(&n);
                        notice_log(&mut recorder, &n);
                    }
                    if deadline.is_some_and(|d| now_i >= d) {
                        p.bridge.finish(now);
                    }
                    if now_i >= next_stats {
                        let dt = now_i.duration_since(last_stats_t).as_secs_f64();
                        let rate = (p.bridge.samples() - last_samples) as f64 / dt.max(1e-9);
                        last_samples = p.bridge.samples();
                        last_stats_t = now_i;
                        next_stats = now_i + Duration::from_secs(1);
                        let _ = sink.flush();
                        let mut st = stats_of(&p.bridge, t0, rate);
                        st.reconnects = reconnects;
                        p.isolation_stats(&mut st);
                        if let Some(r) = recorder.as_deref_mut() {
                            let _ = r.stats(host_now_ns(), &st);
                        }
                        on_stats(&st);
                    }
                }
                _ = shutdown.changed(), if !shutdown_seen => {
                    shutdown_seen = true;
                    p.bridge.finish(mono(Instant::now()));
                }
            }
        }
        if let (Some(why), Some(open)) = (lost, reopen.as_deref_mut()) {
            let n = Notice::LinkLost(why.clone());
            link = None;
            on_notice(&n);
            notice_log(&mut recorder, &n);
            let mut wait_s = 0.05;
            let back = loop {
                let past_deadline = deadline.is_some_and(|d| Instant::now() >= d);
                if shutdown_seen || *shutdown.borrow() || past_deadline {
                    break None;
                }
                tokio::select! {
                    _ = tokio::time::sleep(Duration::from_secs_f64(wait_s)) => {}
                    _ = shutdown.changed() => { shutdown_seen = true; }
                }
                match open() {
                    Ok(l) => break Some(l),
                    Err(_) => wait_s = (wait_s * 2.0).min(REOPEN_MAX_WAIT_S),
                }
            };
            match back {
                Some(l) => {
                    link = Some(l);
                    reconnects += 1;
                    last_rx = Instant::now();
                    p.bridge.reconnect(mono(Instant::now()));
                    on_notice(&Notice::Reconnected);
                    notice_log(&mut recorder, &Notice::Reconnected);
                }
                None => {
                    // Ended while the link was away: the stop cannot be sent.
                    if !shutdown_seen && deadline.is_none_or(|d| Instant::now() < d) {
                        error = Some(format!("link lost: {why}"));
                    }
                    break;
                }
            }
        }
    }
    let _ = sink.flush();
    // Everything queued goes out before the link is let go (the last results; on SocketCAN
    // the pump task's queue).
    if let Some(l) = link.as_mut() {
        let _ = tokio::time::timeout(Duration::from_secs(1), l.shutdown()).await;
    }
    if let Some(c) = candump.as_mut() {
        let t = host_now_ns();
        for (_, f) in p.bridge.take_can_log() {
            let _ = c.write(t, &f);
        }
        if let Err(e) = c.flush() {
            error.get_or_insert(format!("candump write failed: {e}"));
        }
    }
    let total = t0.elapsed().as_secs_f64();
    let streamed = stream_start.map_or(total, |s| s.elapsed().as_secs_f64());
    let mut stats = stats_of(
        &p.bridge,
        t0,
        p.bridge.samples() as f64 / streamed.max(1e-9),
    );
    stats.error = p.fatal.take().or(error);
    stats.reconnects = reconnects;
    p.isolation_stats(&mut stats);
    if let Some(r) = recorder {
        let _ = r.stats(host_now_ns(), &stats);
    }
    stats
}

/// A notice as one line of text.
pub fn notice_text(n: &Notice) -> String {
    match n {
        Notice::Decode(e) => format!("link: {e}"),
        Notice::Status(s) => format!("board status {:?} {}: {}", s.level, s.code, s.text),
        Notice::Nack(c, st) => format!("board refused command {c}: {st:?}"),
        Notice::NoAnswer(what) => format!("board did not answer {what} after every retry"),
        Notice::Board => "board info received".into(),
        Notice::LinkLost(why) => format!("link lost ({why}); reconnecting"),
        Notice::Reconnected => "link reconnected; handshake again".into(),
        Notice::BoardReset => {
            "board reset (sequence numbers started again): time mapping restarted; handshake again"
                .into()
        }
        Notice::Isolation(e) if e.isolated => format!(
            "gyro {} isolated at board time {:.3} s: {} test at {:.1} x its threshold",
            e.gyro,
            e.t_s,
            e.test.name(),
            e.ratio
        ),
        Notice::Isolation(e) => format!(
            "gyro {} taken back at board time {:.3} s: every test passed for {} s",
            e.gyro,
            e.t_s,
            crate::estimate::isolate::READMIT_S
        ),
    }
}
