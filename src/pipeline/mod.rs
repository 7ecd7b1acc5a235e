//! Orchestration: a link in, events out, stats and shutdown.
//!
//! [`Run`] drives a [`Processor`] (the sans-IO [`Bridge`], the live estimator, the results
//! back) over a live link or a recording, and emits one stream of typed [`Event`]s to an
//! [`Output`] (a [`Fanout`] of any number): the board, each sample with its estimate, each
//! result, notices, statistics once a second, CAN frames, the link lost and back. On the
//! deadline or on shutdown it stops the board and drains the link before returning.

pub mod bridge;
pub mod control;
pub mod event;
pub mod processor;
pub mod record;
mod run;

pub use bridge::{Bridge, CalibratedSample, Delivery, Notice, Phase};
pub use event::{Discard, Event, Fanout, OnEvent, Output};
pub use processor::Processor;
pub use record::RawRead;
pub use run::{
    OVERLOAD_BUSY, OVERLOAD_LOSS_BUSY, OVERLOAD_REPEAT_S, REOPEN_MAX_WAIT_S, Reopen, Replayer, Run,
    STALL_S, run,
};

use crate::board::BoardFile;
use crate::protocol::LinkCounters;
use std::time::{SystemTime, UNIX_EPOCH};

/// Which array estimator runs live, and the noise model it assumes.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EstimatorConfig {
    /// Which estimator (recorded as `name`, its command-line name).
    #[serde(rename = "name")]
    pub kind: crate::estimate::EstimatorKind,
    /// The noise model the estimator assumes; `None`: `default_gyro` for every gyro,
    /// independent.
    pub model: Option<crate::noise::NoiseModel>,
    /// Per-gyro parameters used when there is no model file.
    pub default_gyro: crate::noise::GyroNoise,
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
    ) -> Result<Box<dyn crate::estimate::Estimator>, crate::estimate::EstimateError> {
        let n = board.channels.len();
        let model = match &self.model {
            Some(m) if m.n() != n => {
                return Err(crate::estimate::EstimateError::Model(format!(
                    "the noise model has {} gyros but the board has {n}",
                    m.n()
                )));
            }
            Some(m) => m.clone(),
            None => crate::noise::NoiseModel::uniform(n, self.default_gyro.clone()),
        };
        let g = &model.gyros;
        let noise = crate::estimate::ArrayNoise::from_ieee952(
            &g.iter().map(|g| g.arw_dpsh).collect::<Vec<_>>(),
            &g.iter().map(|g| g.rrw_dphsh).collect::<Vec<_>>(),
            &model.white_correlation,
            &model.drift_correlation,
            f64::from(board.sample_rate_hz),
        )
        .with_bias_instability(
            &g.iter().map(|g| g.bias_instability_dph).collect::<Vec<_>>(),
            &g.iter()
                .map(|g| g.bias_instability_tau_s)
                .collect::<Vec<_>>(),
            &model.drift_correlation,
        );
        if self.isolate {
            Ok(Box::new(crate::estimate::Isolating::new(
                self.kind,
                &noise,
                &self.tuning,
            )?))
        } else {
            crate::estimate::build(self.kind, &noise, &self.tuning)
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
    /// Emit every CAN frame received and sent as an event (CAN links only; for a capture).
    pub log_can_frames: bool,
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
    /// A lost link is reopened for at most this long, s, then the run fails; `None`: until
    /// the deadline or a signal (for ever without `seconds`).
    pub give_up_after_s: Option<f64>,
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
    /// Samples whose tick counter went backwards: their board time held at the previous
    /// sample's (a glitch, not a wrap).
    pub tick_glitches: u64,
    /// Samples with a count outside the ADC's range: delivered, flagged (`out_of_range`),
    /// those gyros' rates null, skipped by the estimator.
    pub counts_out_of_range: u64,
    /// Samples compensated for temperature (board.toml gives a temperature model and the
    /// sample carries a temperature; see `board::thermal`).
    pub samples_temperature_compensated: u64,
    /// Samples left uncompensated although a temperature model is given: they carried no
    /// temperature.
    pub samples_without_temperature: u64,
    /// Board restarts seen (a power-up status, or sequence numbers that started again:
    /// `seq_resets` counts the latter alone); each restarts the time mapping and the
    /// handshake.
    pub board_resets: u64,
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
    /// Round trip of the last command the board acknowledged, ms (from writing it to
    /// reading its ack: the handshake's, or a later request's).
    pub command_rtt_ms: Option<f64>,
    /// Times a gyro was isolated as failing.
    pub gyro_isolations: u64,
    /// Times an isolated gyro was taken back.
    pub gyro_readmissions: u64,
    /// Gyros isolated now (indices).
    pub gyros_isolated: Vec<usize>,
    /// Result frames not sent because the board was not taking what was written (the
    /// write queue to the link was full).
    pub results_dropped: u64,
    /// Result frames written to the link for the board (a board that counts what it
    /// receives should count as many).
    pub results_sent: u64,
    /// Samples an output dropped rather than block the run (stdout whose reader stopped).
    pub output_dropped: u64,
    /// Why the run ended early, if it did.
    pub error: Option<String>,
}

/// The codec of a framing.
pub fn codec_for(framing: LinkFraming, log: bool) -> Box<dyn crate::protocol::codec::Codec> {
    use crate::protocol::codec::{CanHost, UartCodec};
    match framing {
        LinkFraming::Uart => Box::new(UartCodec::new()),
        LinkFraming::Slcan {
            base,
            bitrate_index,
        } => Box::new(CanHost::slcan(base, Some(bitrate_index), log)),
        LinkFraming::SocketCan { base } => Box::new(CanHost::socketcan(base, log)),
    }
}

impl std::fmt::Display for LinkFraming {
    /// For people: `UART`, `SLCAN (base 0x100, 1000 kbit/s)`, `SocketCAN (base 0x100)`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            LinkFraming::Uart => write!(f, "UART"),
            LinkFraming::Slcan {
                base,
                bitrate_index,
            } => match crate::protocol::slcan::BITRATES.get(usize::from(*bitrate_index)) {
                Some(b) => write!(f, "SLCAN (base {base:#05x}, {} kbit/s)", b / 1000),
                None => write!(f, "SLCAN (base {base:#05x}, bitrate S{bitrate_index})"),
            },
            LinkFraming::SocketCan { base } => write!(f, "SocketCAN (base {base:#05x})"),
        }
    }
}

/// Host time now, ns since the UNIX epoch.
pub fn host_now_ns() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as i64)
}

/// A notice as one line of text.
pub fn notice_text(n: &Notice) -> String {
    match n {
        Notice::Decode(e) => format!("link: {e}"),
        Notice::Status(s) => format!("board status {} {}: {}", s.level.name(), s.code, s.text),
        Notice::Nack(c, st) => format!("board refused command {c}: {}", st.name()),
        Notice::NoAnswer(what) => format!("board did not answer {what} after every retry"),
        Notice::Board => "board info received".into(),
        Notice::Control { request, answer } => format!("request {request}: {answer}"),
        Notice::Overload {
            busy,
            lost,
            samples_per_s,
            estimator,
        } => format!(
            "warning: handling the board's data took {:.0} % of the last second ({samples_per_s:.0} samples/s){}: the bridge is falling behind and the link {}; {}",
            busy * 100.0,
            if *lost > 0 {
                format!(" and the link lost {lost} frames in it")
            } else {
                String::new()
            },
            if *lost > 0 && *busy <= OVERLOAD_BUSY {
                "loses data in bursts (its buffer fills while the bridge works on a read)"
            } else {
                "will lose data"
            },
            match estimator {
                Some(e) => format!(
                    "the {e} estimator may be too heavy for this array at this rate (README, Speed: a noise model whose gyros differ, or with bias_instability_tau_s, runs the joint filters); try --estimator optimal, or a lower rate"
                ),
                None => "fewer outputs, or a lower rate".into(),
            }
        ),
        Notice::Suppressed { kind, count } => {
            format!("{count} more {kind} notices in the last second (counted, not logged)")
        }
        Notice::OutOfRange {
            seq,
            gyro,
            count,
            range: (lo, hi),
        } => {
            let hint = if *lo < 0 && *count >= 1 << 23 {
                "; a bipolar board marks its counts signed (sample flag bit 1)"
            } else if *lo == 0 && *count < 0 {
                "; a unipolar board's counts are unsigned (sample flag bit 1 clear)"
            } else {
                ""
            };
            format!(
                "sample {seq}: gyro {gyro} count {count} is outside the ADC's {lo} ..= {hi}: not calibrated (rate null, the estimator skips the sample){hint}"
            )
        }
        Notice::BusLoad {
            need_bps: (lo, hi),
            bus_bps,
            made_of: (n, rate_hz, results_hz),
        } => {
            let bus = f64::from(bus_bps.unwrap_or(1_000_000));
            format!(
                "warning: {n} gyros at {rate_hz} Hz{} need {:.0} - {:.0} kbit/s of CAN (SPEC section 7; worst-case bit stuffing last), {:.0} - {:.0} % of {}: frames will be lost; lower the rate{}, or use a faster bus",
                if *results_hz > 0.0 {
                    format!(" with results at {results_hz:.0} Hz")
                } else {
                    String::new()
                },
                lo / 1e3,
                hi / 1e3,
                lo / bus * 100.0,
                hi / bus * 100.0,
                match bus_bps {
                    Some(b) => format!("the {} kbit/s bus", b / 1000),
                    None => "the fastest classic CAN bus (1 Mbit/s; this interface's bitrate is not known)".into(),
                },
                if *results_hz > 0.0 {
                    ", send results less often (--send-results HZ)"
                } else {
                    ""
                },
            )
        }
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
