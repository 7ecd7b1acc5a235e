//! What happens to received bytes, the same live and in replay: the bridge, the live
//! estimator, the results due back to the board, and the events they make.

use super::bridge::{Bridge, Delivery, Notice};
use super::event::{Event, Output};
use super::{EstimatorConfig, RunOptions, RunStats};
use crate::estimate::{Estimate, Estimator};
use crate::protocol::{GyroEstimate, MAX_GYROS, ResultMsg};

/// Bytes waiting to be written to the board beyond which new result frames are dropped
/// (and counted) rather than queued: a board that stops reading cannot grow the queue or
/// hold up the run. Commands are always queued (a few, retried by the bridge).
pub const TX_BACKLOG_MAX: usize = 8 * 1024;

/// Notices of one kind told in full per second (of receive time); the rest are counted and
/// summarised once the second is over ([`Notice::Suppressed`]): line noise cannot fill the
/// disk with log messages or the terminal with lines.
pub const NOTICES_PER_S: u64 = 5;

/// Per-kind counts of the notices of the current second.
#[derive(Default)]
struct NoticeLimiter {
    /// Start of the current second, ns of receive time.
    second_ns: i64,
    /// (kind, told, left out) this second.
    kinds: Vec<(&'static str, u64, u64)>,
}

impl NoticeLimiter {
    /// Whether a notice at `t_ns` is told; the summaries of a second that ended are
    /// returned first.
    fn admit(&mut self, n: &Notice, t_ns: i64, ended: &mut Vec<Notice>) -> bool {
        if t_ns - self.second_ns >= 1_000_000_000 {
            ended.extend(self.take());
            self.second_ns = t_ns;
        }
        let kind = n.kind();
        let i = match self.kinds.iter().position(|k| k.0 == kind) {
            Some(i) => i,
            None => {
                self.kinds.push((kind, 0, 0));
                self.kinds.len() - 1
            }
        };
        let k = &mut self.kinds[i];
        if k.1 < NOTICES_PER_S {
            k.1 += 1;
            true
        } else {
            k.2 += 1;
            false
        }
    }

    /// The summaries of what was left out, and a fresh second.
    fn take(&mut self) -> Vec<Notice> {
        std::mem::take(&mut self.kinds)
            .into_iter()
            .filter(|k| k.2 > 0)
            .map(|(kind, _, count)| Notice::Suppressed { kind, count })
            .collect()
    }
}

/// The bridge, the live estimator and the results due back to the board.
pub struct Processor {
    /// The sans-IO bridge.
    pub bridge: Bridge,
    /// Everything downstream of the bridge.
    pub live: Live,
}

/// The live estimator, the results due and the processor's counts.
pub struct Live {
    /// The link's framing (for the bus load of a CAN link).
    framing: super::LinkFraming,
    estimator_cfg: Option<EstimatorConfig>,
    estimator: Option<Box<dyn Estimator>>,
    /// Gyro count and sample rate (Hz) the estimator was built for.
    built_for: Option<(usize, u32)>,
    last_result_ns: Option<u64>,
    /// Board time between results, ns: `Some(0)` every sample, `None` never.
    result_period_ns: Option<u64>,
    /// Bytes written by the caller's link but not yet taken by it (set before each read).
    pub tx_backlog: usize,
    /// A fault that ends the run (a board file that does not fit, an estimator that cannot
    /// be built).
    pub fatal: Option<String>,
    /// The first output error.
    pub output_error: Option<std::io::Error>,
    /// Gyros isolated so far (events).
    pub isolations: u64,
    /// Gyros taken back so far.
    pub readmissions: u64,
    /// Gyros isolated now (bit i: gyro i).
    pub isolated_mask: u32,
    /// Result frames not queued because the link's write queue was full.
    pub results_dropped: u64,
    /// Result frames queued for the board.
    pub results_sent: u64,
    limiter: NoticeLimiter,
    /// Board time of the last sample the estimator took, s.
    last_board_s: f64,
}

fn result_msg(seq: u32, e: &Estimate) -> ResultMsg {
    ResultMsg {
        sample_seq: seq,
        fused_rate_dps: e.rate_dps as f32,
        fused_sigma_dps: e.rate_sigma_dps as f32,
        gyros: e
            .drift_dps
            .iter()
            .zip(&e.drift_sigma_dps)
            .take(MAX_GYROS)
            .map(|(&d, &s)| GyroEstimate {
                drift_dps: d as f32,
                drift_sigma_dps: s as f32,
            })
            .collect(),
    }
}

impl Processor {
    /// A processor for `opts` (framing, board file, rate, estimator, results).
    pub fn new(opts: &RunOptions) -> Processor {
        Processor {
            bridge: Bridge::with_codec(
                super::codec_for(opts.framing, opts.log_can_frames),
                opts.board_file.clone(),
                opts.set_rate_hz,
            ),
            live: Live::new(opts),
        }
    }

    /// Bytes read at UNIX time `rx_ns` and run time `now_s`: the board, samples (with
    /// estimates), notices, results and CAN frames go to `out` as events, in order; results
    /// are queued on the bridge.
    pub fn receive(&mut self, bytes: &[u8], rx_ns: i64, now_s: f64, out: &mut dyn Output) {
        let Processor { bridge, live } = self;
        let mut results = Vec::new();
        let r = bridge.receive(bytes, rx_ns, now_s, &mut |d| match d {
            Delivery::Board(b) => {
                live.board_known(b);
                live.emit(out, &Event::Board(b));
                if let Some(n) = live.bus_load(b) {
                    live.emit(
                        out,
                        &Event::Notice {
                            t_ns: rx_ns,
                            notice: &n,
                        },
                    );
                }
            }
            Delivery::Sample(s) => live.sample(s, &mut results, out),
            Delivery::Notice(n) => live.emit(
                out,
                &Event::Notice {
                    t_ns: rx_ns,
                    notice: n,
                },
            ),
        });
        if let Err(e) = r {
            live.fatal = Some(e.to_string());
        }
        for r in results {
            if bridge.output().len() + live.tx_backlog > TX_BACKLOG_MAX {
                live.results_dropped += 1;
                continue;
            }
            live.emit(
                out,
                &Event::Result {
                    t_ns: rx_ns,
                    result: &r,
                },
            );
            bridge.send_result(r);
            live.results_sent += 1;
        }
        self.can_frames(rx_ns, out);
    }

    /// The CAN frames received and sent since the last call, as events at their kernel
    /// receive times where known (SocketCAN), else at `t_ns`.
    pub fn can_frames(&mut self, t_ns: i64, out: &mut dyn Output) {
        for e in self.bridge.take_can_log() {
            self.live.emit(
                out,
                &Event::CanFrame {
                    t_ns: e.t_ns.unwrap_or(t_ns),
                    sent: e.sent,
                    frame: &e.frame,
                },
            );
        }
    }

    /// A zero-rate update over the next `seconds` of board time (the array held still):
    /// returns the board time it lasts until, s, or why the estimator cannot.
    pub fn zero_rate(&mut self, seconds: f64) -> Result<f64, String> {
        if !(seconds.is_finite() && seconds > 0.0) {
            return Err(format!("seconds must be a positive number, not {seconds}"));
        }
        let live = &mut self.live;
        let est = live
            .estimator
            .as_mut()
            .ok_or("no estimator runs (none chosen, or no board info yet)")?;
        let until_s = live.last_board_s + seconds;
        est.zero_rate_until(until_s)?;
        Ok(until_s)
    }

    /// The live estimator's name, if one runs.
    pub fn estimator_name(&self) -> Option<&'static str> {
        self.live.estimator.as_ref().map(|e| e.name())
    }

    /// The live estimator built afresh for the board (its drifts and isolations forgotten):
    /// the next sample is its first.
    pub fn reset_estimator(&mut self) -> Result<(), String> {
        let board = self
            .bridge
            .board()
            .ok_or("no board info yet: nothing to reset")?;
        let live = &mut self.live;
        let cfg = live
            .estimator_cfg
            .as_ref()
            .ok_or("no estimator runs (--estimator none)")?;
        live.estimator = Some(
            cfg.build(board)
                .map_err(|e| format!("estimator {}: {e}", cfg.kind))?,
        );
        live.isolated_mask = 0;
        Ok(())
    }

    /// The run's statistics now: the bridge's counters and the processor's own.
    pub fn stats(&self, elapsed_s: f64, rate_hz: f64) -> RunStats {
        let b = &self.bridge;
        let mut st = RunStats {
            samples: b.samples(),
            link: *b.counters(),
            channel_mismatch: b.channel_mismatch(),
            samples_dropped_early: b.samples_dropped_early(),
            samples_kernel_timed: b.samples_link_timed(),
            tick_glitches: b.tick_glitches(),
            counts_out_of_range: b.counts_out_of_range(),
            samples_temperature_compensated: b.temperature_counts().0,
            samples_without_temperature: b.temperature_counts().1,
            board_resets: b.board_resets(),
            elapsed_s,
            rate_hz,
            clock_drift_ppm: b.clock().drift_ppm(),
            board_serial: b.board().map(|x| x.serial.clone()),
            board_rate_hz: b.board().map(|x| x.sample_rate_hz),
            command_rtt_ms: b.command_rtt_s().map(|s| s * 1e3),
            ..RunStats::default()
        };
        self.live.fill_stats(&mut st);
        st
    }
}

impl Live {
    fn new(opts: &RunOptions) -> Live {
        Live {
            estimator_cfg: opts.estimator.clone(),
            framing: opts.framing,
            estimator: None,
            built_for: None,
            last_result_ns: None,
            result_period_ns: match opts.send_results_hz {
                None => Some(0u64),
                Some(hz) if hz > 0.0 => Some((1e9 / hz) as u64),
                Some(_) => None,
            },
            tx_backlog: 0,
            fatal: None,
            output_error: None,
            isolations: 0,
            readmissions: 0,
            isolated_mask: 0,
            results_dropped: 0,
            results_sent: 0,
            limiter: NoticeLimiter::default(),
            last_board_s: 0.0,
        }
    }

    fn emit(&mut self, out: &mut dyn Output, ev: &Event<'_>) {
        if let Event::Notice { t_ns, notice } = ev {
            let mut ended = Vec::new();
            let told = self.limiter.admit(notice, *t_ns, &mut ended);
            for n in &ended {
                self.emit_now(
                    out,
                    &Event::Notice {
                        t_ns: *t_ns,
                        notice: n,
                    },
                );
            }
            if !told {
                return;
            }
        }
        self.emit_now(out, ev);
    }

    /// The summaries of notices left out in the second still open (at the end of a run).
    pub fn flush_notices(&mut self, t_ns: i64, out: &mut dyn Output) {
        for n in self.limiter.take() {
            self.emit_now(out, &Event::Notice { t_ns, notice: &n });
        }
    }

    fn emit_now(&mut self, out: &mut dyn Output, ev: &Event<'_>) {
        ev.trace();
        if let Err(e) = out.event(ev) {
            self.output_error.get_or_insert(e);
        }
    }

    /// A warning when the board's CAN frames and our results need more than the bus
    /// carries (with worst-case bit stuffing); `None` on a UART or when they fit.
    fn bus_load(&self, b: &crate::board::Board) -> Option<Notice> {
        let bus_bps = match self.framing {
            super::LinkFraming::Uart => return None,
            super::LinkFraming::Slcan { bitrate_index, .. } => crate::protocol::slcan::BITRATES
                .get(usize::from(bitrate_index))
                .copied(),
            super::LinkFraming::SocketCan { .. } => None,
        };
        let rate_hz = f64::from(b.sample_rate_hz);
        let results_hz = match (&self.estimator_cfg, self.result_period_ns) {
            (Some(_), Some(0)) => rate_hz,
            (Some(_), Some(p)) => (1e9 / p as f64).min(rate_hz),
            _ => 0.0,
        };
        let n = b.channels.len();
        let need_bps =
            crate::protocol::can::bus_load_bps(n, b.has_temperature, rate_hz, results_hz);
        (need_bps.1 > f64::from(bus_bps.unwrap_or(1_000_000))).then_some(Notice::BusLoad {
            need_bps,
            bus_bps,
            made_of: (n, b.sample_rate_hz, results_hz),
        })
    }

    /// Builds the estimator for a board, again only when the array changed: board info
    /// repeated after a reset or a reconnection keeps the drift estimates (the same gyros).
    fn board_known(&mut self, b: &crate::board::Board) {
        let shape = (b.channels.len(), b.sample_rate_hz);
        if let Some(cfg) = &self.estimator_cfg
            && (self.estimator.is_none() || self.built_for != Some(shape))
        {
            self.built_for = Some(shape);
            match cfg.build(b) {
                Ok(e) => self.estimator = Some(e),
                Err(e) => self.fatal = Some(format!("estimator {}: {e}", cfg.kind)),
            }
        }
    }

    fn sample(
        &mut self,
        s: &super::CalibratedSample,
        results: &mut Vec<ResultMsg>,
        out: &mut dyn Output,
    ) {
        // A late sample is older than what the estimator has seen, and an uncalibrated
        // count is no measurement: skipped.
        let Some(est) = self
            .estimator
            .as_mut()
            .filter(|_| !s.late && s.out_of_range == 0)
        else {
            return self.emit(out, &Event::Sample(s));
        };
        let mut owned = s.clone();
        self.last_board_s = s.board_time_ns as f64 * 1e-9;
        let e = est.update(self.last_board_s, &s.rates_dps);
        let due = self
            .result_period_ns
            .is_some_and(|p| self.last_result_ns.is_none_or(|l| s.board_time_ns >= l + p));
        if due {
            self.last_result_ns = Some(s.board_time_ns);
            results.push(result_msg(s.seq, e));
        }
        owned.estimate = Some(e.clone());
        let events = est.take_isolation_events();
        self.emit(out, &Event::Sample(&owned));
        for ev in events {
            if ev.isolated {
                self.isolations += 1;
                self.isolated_mask |= 1 << ev.gyro;
            } else {
                self.readmissions += 1;
                self.isolated_mask &= !(1 << ev.gyro);
            }
            let notice = Notice::Isolation(ev);
            self.emit(
                out,
                &Event::Notice {
                    t_ns: s.rx_time_ns,
                    notice: &notice,
                },
            );
        }
    }

    /// Puts the processor's own counts (isolation, dropped results) into `st`.
    pub fn fill_stats(&self, st: &mut RunStats) {
        st.gyro_isolations = self.isolations;
        st.gyro_readmissions = self.readmissions;
        st.gyros_isolated = super::record::Mask(self.isolated_mask).indices().collect();
        st.results_dropped = self.results_dropped;
        st.results_sent = self.results_sent;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::OnEvent;

    /// Issue 14, item 6: line noise cannot turn every bad frame into a log line: five a
    /// second in full, the rest counted in one summary.
    #[test]
    fn a_flood_of_bad_frames_gives_a_few_notices_and_a_count() {
        let mut p = Processor::new(&RunOptions::default());
        let mut texts = Vec::new();
        let mut out = OnEvent(|ev: &Event<'_>| {
            if let Some(t) = ev.log_text() {
                texts.push(t);
            }
        });
        // 1000 frames that fail their CRC, in one read.
        let garbage: Vec<u8> = (0..1000).flat_map(|_| [3u8, 1, 2, 0]).collect();
        p.receive(&garbage, 0, 0.0, &mut out);
        p.receive(&[3, 1, 2, 0], 1_500_000_000, 1.5, &mut out);
        p.live.flush_notices(2_000_000_000, &mut out);
        let told = texts.iter().filter(|t| t.starts_with("link:")).count();
        assert_eq!(told, 6, "{texts:?}");
        assert!(
            texts
                .iter()
                .any(|t| t.starts_with("995 more link decode error")),
            "{texts:?}"
        );
        assert_eq!(p.bridge.counters().resyncs, 1001);
    }
}
