//! The run loop: a [`Processor`] driven over a live link (reads, writes, timers, shutdown,
//! reconnection) or over a recording, emitting events to an [`Output`].

use super::control::{ANSWER_WAIT_S, Call, Calls, Reply, Request};
use super::event::{Event, Output};
use super::{Phase, Processor, RunOptions, RunStats, bridge, host_now_ns};
use std::time::Duration;
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt, ReadHalf, WriteHalf};
use tokio::sync::watch;
use tokio::time::Instant;

/// How to open the link again after it was lost (an unplugged USB adapter, a pty whose
/// simulator restarted): called with backoff (50 ms doubling to 250 ms) until it succeeds,
/// the deadline passes or a shutdown is asked for.
pub type Reopen<'a, L> = &'a mut (dyn FnMut() -> std::io::Result<L> + Send);

/// A streaming link silent this long (at least; 20 sample periods for slow boards) is
/// treated as lost when it can be reopened, s.
pub const STALL_S: f64 = 2.0;

/// Longest wait between two attempts to open a lost link again, s.
pub const REOPEN_MAX_WAIT_S: f64 = 0.25;

/// Longest wait for the last bytes to reach the link at the end of a run, s.
const CLOSE_WAIT_S: f64 = 1.0;

/// Runs the bridge over `link` until the deadline, `shutdown`, or a link failure, with
/// every event to `out`. Returns the final statistics in every case; `error` says why a run
/// ended early.
pub async fn run<L>(
    link: L,
    opts: RunOptions,
    out: &mut dyn Output,
    shutdown: watch::Receiver<bool>,
) -> RunStats
where
    L: AsyncRead + AsyncWrite + Unpin,
{
    Run::new(&opts, out).live(link, None, shutdown).await
}

/// The next request, when requests are taken (else never).
async fn next_call(calls: &mut Option<Calls>) -> Option<Call> {
    match calls {
        Some(c) => c.recv().await,
        None => std::future::pending().await,
    }
}

/// The link of a live run.
pub enum LinkState<L> {
    /// Open: its read and write halves.
    Up(ReadHalf<L>, WriteHalf<L>),
    /// Lost, being opened again (the old handle closed first: a serial port is opened for
    /// exclusive use).
    Lost,
}

/// What the loop does after a step.
enum Flow {
    /// Go on.
    Go,
    /// The link went away (the text says how): open it again, or end.
    Lost(String),
    /// The run is over.
    End,
}

/// The run loop's state: the processor, the outputs, the clocks and counters around them.
pub struct Run<'o> {
    /// The bridge, the estimator and the results.
    pub processor: Processor,
    out: &'o mut dyn Output,
    seconds: Option<f64>,
    give_up_after_s: Option<f64>,
    t0: Instant,
    stream_start: Option<Instant>,
    next_stats: Instant,
    /// When the last statistics were taken, the samples and the frames lost by then.
    last_stats: (Instant, u64, u64),
    last_rx: Instant,
    reconnects: u64,
    error: Option<String>,
    shutdown_seen: bool,
    /// The board answered none of the stops (it reads nothing).
    deaf: bool,
    /// The reader of an output closed it (a broken pipe): the run ends, quietly.
    stdout_closed: bool,
    /// Bytes for the link not yet written.
    tx: Vec<u8>,
    /// When `tx` last went from empty to not empty.
    tx_since: Instant,
    /// Requests from outside the loop ([`Run::with_control`]).
    control: Option<Calls>,
    /// Requests waiting for the board's answer.
    waiting: Vec<Waiting>,
    /// Time spent handling reads since the last statistics tick.
    busy: Duration,
    /// When the last [`bridge::Notice::Overload`] was told.
    overload_told: Option<Instant>,
}

/// Share of a second spent handling the board's reads above which a live run warns that
/// it falls behind ([`bridge::Notice::Overload`]; dimensionless).
pub const OVERLOAD_BUSY: f64 = 0.8;
/// Share of a second spent handling the board's reads above which frames lost in that
/// second are taken as the bridge's doing (dimensionless): a run that handles a read for
/// longer than the link's buffer lasts loses frames in bursts while its average load is
/// well under 1 (32 gyros at 1 kHz through a 4 KiB buffer lost 19 % at 72 %).
pub const OVERLOAD_LOSS_BUSY: f64 = 0.5;
/// While the board streams, bytes for it (result frames) wait at most this long for more
/// to join them in one write, s: each write to a tty costs the kernel a wake-up of its
/// reader. Measured (`tools/soak.py --bench --gyros 32`, 2552 samples/s over a 3 Mbaud
/// pty): the bridge's CPU 37 ms per 1000 samples with a write after every read, 31 with
/// writes batched; a result reaches the board at most this much later.
pub const RESULT_BATCH_S: f64 = 0.002;
/// ... or until this many are queued, bytes.
pub const RESULT_BATCH_BYTES: usize = 4096;
/// Seconds between two overload warnings, s.
pub const OVERLOAD_REPEAT_S: u64 = 60;

/// A request waiting for the board's answer.
struct Waiting {
    /// The command's sequence number (`None`: a stop, answered at the end of the run).
    seq: Option<u32>,
    request: Request,
    reply: tokio::sync::oneshot::Sender<Reply>,
    /// When it is answered as unanswered.
    until: Instant,
}

/// When the loop must next wake, and why.
struct Wake {
    at: Instant,
    /// The bytes queued for the link are due ([`RESULT_BATCH_S`]).
    write: bool,
    deadline: Option<Instant>,
    stall: Option<(Instant, f64)>,
}

/// A [`Run`] over a recording, fed a read at a time ([`Run::replayer`]).
pub struct Replayer<'o> {
    run: Run<'o>,
    /// Pace at this multiple of the recorded run time; `None`: as fast as possible.
    pace: Option<f64>,
    start: std::time::Instant,
    /// The first read's recorded run time, s.
    first_s: Option<f64>,
}

impl Replayer<'_> {
    /// Feeds one recorded read (waiting for its time when paced). Returns false when the
    /// run has ended (a fault, or the reader of the output went away): feed no more.
    pub fn feed(&mut self, r: &super::RawRead) -> bool {
        let run = &mut self.run;
        if let Some(f) = self.pace {
            let first_s = *self.first_s.get_or_insert(r.now_s);
            let due = Duration::from_secs_f64(((r.now_s - first_s) / f).max(0.0));
            if let Some(wait) = due.checked_sub(self.start.elapsed())
                && !wait.is_zero()
            {
                let _ = run.out.flush();
                std::thread::sleep(wait);
            }
        }
        run.receive(&r.data, r.rx_ns, r.now_s);
        // What the bridge would have sent is not sent anywhere.
        run.processor.bridge.output().clear();
        !(run.processor.live.fatal.is_some() || run.error.is_some() || run.stdout_closed)
    }

    /// Calibrate with the recorded `board` should a sample come before any board info (see
    /// [`super::Bridge::use_recorded_board`]).
    pub fn use_recorded_board(&mut self, board: crate::board::Board) {
        self.run.processor.bridge.use_recorded_board(board);
    }

    /// Whether the samples so far were calibrated with a recorded board.
    pub fn board_from_record(&self) -> bool {
        self.run.processor.bridge.board_from_record()
    }

    /// Ends the replay: the final statistics.
    pub fn end(self) -> RunStats {
        self.run.end()
    }
}

impl<'o> Run<'o> {
    /// A run of `opts` with every event to `out`.
    pub fn new(opts: &RunOptions, out: &'o mut dyn Output) -> Run<'o> {
        let t0 = Instant::now();
        Run {
            processor: Processor::new(opts),
            out,
            seconds: opts.seconds,
            give_up_after_s: opts.give_up_after_s,
            t0,
            stream_start: None,
            next_stats: t0 + Duration::from_secs(1),
            last_stats: (t0, 0, 0),
            last_rx: t0,
            reconnects: 0,
            error: None,
            shutdown_seen: false,
            deaf: false,
            stdout_closed: false,
            tx: Vec::new(),
            tx_since: t0,
            control: None,
            waiting: Vec::new(),
            busy: Duration::ZERO,
            overload_told: None,
        }
    }

    /// Takes requests from `calls` while it runs live (start, stop, set rate, zero-rate,
    /// reset: [`super::control`]), each answered on its call.
    pub fn with_control(mut self, calls: Calls) -> Self {
        self.control = Some(calls);
        self
    }

    fn now_s(&self) -> f64 {
        self.t0.elapsed().as_secs_f64()
    }

    fn emit(&mut self, ev: &Event<'_>) {
        ev.trace();
        if let Err(e) = self.out.event(ev) {
            self.processor.live.output_error.get_or_insert(e);
        }
    }

    /// Runs over a live `link` (and, with `reopen`, survives its loss: it is opened again
    /// with backoff, the handshake restarts, the counters and the time mapping go on, and
    /// the frames sent meanwhile are counted lost by their sequence numbers).
    pub async fn live<L>(
        mut self,
        link: L,
        mut reopen: Option<Reopen<'_, L>>,
        mut shutdown: watch::Receiver<bool>,
    ) -> RunStats
    where
        L: AsyncRead + AsyncWrite + Unpin,
    {
        let (r, w) = tokio::io::split(link);
        let mut link = LinkState::Up(r, w);
        let mut buf = vec![0u8; 64 * 1024];
        self.processor.bridge.begin(0.0);
        let can_reopen = reopen.is_some();
        let mut control = self.control.take();
        loop {
            if let Flow::End = self.after_step() {
                break;
            }
            let LinkState::Up(r, w) = &mut link else {
                unreachable!("the link is up between steps")
            };
            let wake = self.wake(can_reopen);
            let flow = tokio::select! {
                res = r.read(&mut buf) => self.on_read(res, &buf, can_reopen),
                res = w.write(&self.tx), if wake.write => self.on_write(res, can_reopen),
                _ = tokio::time::sleep_until(wake.at) => self.on_timer(&wake),
                _ = shutdown.changed(), if !self.shutdown_seen => self.on_shutdown(),
                Some(call) = next_call(&mut control) => self.on_call(call),
            };
            let why = match flow {
                Flow::Go => continue,
                Flow::End => break,
                Flow::Lost(why) => why,
            };
            link = LinkState::Lost;
            match self
                .reconnect(&why, &mut reopen, &mut shutdown, wake.deadline)
                .await
            {
                Some(l) => {
                    let (r, w) = tokio::io::split(l);
                    link = LinkState::Up(r, w);
                }
                None => break,
            }
        }
        if let LinkState::Up(_, w) = &mut link {
            self.close(w).await;
        }
        self.answer_at_end();
        self.end()
    }

    /// Runs over a recording: each read fed in order with its recorded times, nothing sent
    /// (the board is not there), no timers. `pace`: wait for each read's recorded run time
    /// divided by this factor (outputs flushed before each wait); `None`: as fast as
    /// possible. [`Run::replayer`] does the same a read at a time.
    pub fn replay(self, reads: &[super::RawRead], pace: Option<f64>) -> RunStats {
        let mut r = self.replayer(pace);
        for read in reads {
            if !r.feed(read) {
                break;
            }
        }
        r.end()
    }

    /// A replay fed one recorded read at a time (as a session is read, in bounded memory):
    /// see [`Run::replay`].
    pub fn replayer(mut self, pace: Option<f64>) -> Replayer<'o> {
        self.processor.bridge.begin(0.0);
        self.processor.bridge.output().clear();
        Replayer {
            run: self,
            pace,
            start: std::time::Instant::now(),
            first_s: None,
        }
    }

    /// Bytes read: recorded, then through the processor.
    fn receive(&mut self, bytes: &[u8], rx_ns: i64, now_s: f64) {
        self.emit(&Event::LinkRead {
            rx_ns,
            now_s,
            bytes,
        });
        self.processor.live.tx_backlog = self.tx.len();
        let start = std::time::Instant::now();
        self.processor.receive(bytes, rx_ns, now_s, self.out);
        self.busy += start.elapsed();
        if let Some(e) = self.processor.live.output_error.take() {
            // The reader of our stdout went away (`| head`): the run ends as if stopped,
            // the session finished, no error; any other output failure is one.
            if e.kind() == std::io::ErrorKind::BrokenPipe {
                self.stdout_closed = true;
            } else {
                self.error.get_or_insert(format!("output failed: {e}"));
            }
            self.processor.bridge.finish(now_s);
        }
    }

    /// A request from outside: a board command sent (answered with its acknowledgement),
    /// a stop begun (answered at the end), the estimator's zero-rate or reset done at once.
    fn on_call(&mut self, call: Call) -> Flow {
        let Call { request, reply } = call;
        let command = match request {
            Request::Start => crate::protocol::Command::Start,
            Request::SetRate { hz } => crate::protocol::Command::SetRate { hz },
            Request::Stop => {
                // Answered when the run ends (the board's ack, or none).
                self.waiting.push(Waiting {
                    seq: None,
                    request,
                    reply,
                    until: Instant::now() + Duration::from_secs(24 * 3600),
                });
                return self.on_shutdown();
            }
            Request::ZeroRate { seconds } => {
                let r = match self.processor.zero_rate(seconds) {
                    Ok(until_s) => Reply::done(format!(
                        "zero-rate update over the next {seconds} s (until board time {until_s:.3} s)"
                    )),
                    Err(e) => Reply::failed(e),
                };
                self.answer(request, reply, r);
                return Flow::Go;
            }
            Request::ResetEstimator => {
                let r = match self.processor.reset_estimator() {
                    Ok(()) => Reply::done("estimator reset: the next sample is its first"),
                    Err(e) => Reply::failed(e),
                };
                self.answer(request, reply, r);
                return Flow::Go;
            }
        };
        let now_s = self.now_s();
        match self.processor.bridge.user_command(command, now_s) {
            Ok(seq) => self.waiting.push(Waiting {
                seq: Some(seq),
                request,
                reply,
                until: Instant::now() + Duration::from_secs_f64(ANSWER_WAIT_S),
            }),
            Err(why) => self.answer(request, reply, Reply::failed(why)),
        }
        Flow::Go
    }

    /// Tells the log and the caller how a request went.
    fn answer(&mut self, request: Request, to: tokio::sync::oneshot::Sender<Reply>, r: Reply) {
        let answer = match r.ack {
            Some(ack) => format!("board answered {ack}: {}", r.message),
            None => r.message.clone(),
        };
        self.emit(&Event::Notice {
            t_ns: host_now_ns(),
            notice: &bridge::Notice::Control {
                request: request.name(),
                answer,
            },
        });
        // A caller that went away is no error.
        let _ = to.send(r);
    }

    /// The board's answers to the requests sent to it.
    fn answer_acks(&mut self) {
        for a in self.processor.bridge.take_user_acks() {
            let Some(i) = self
                .waiting
                .iter()
                .position(|w| w.seq == Some(a.command_seq))
            else {
                continue;
            };
            let w = self.waiting.swap_remove(i);
            let ok = a.status == crate::protocol::AckStatus::Ok;
            let message = match (w.request, ok) {
                (Request::SetRate { hz }, true) => format!("sample rate {hz} Hz"),
                (Request::Start, true) => "streaming".to_string(),
                _ => format!("{} refused", w.request.name()),
            };
            let r = Reply {
                ok,
                ack: Some(a.status.name()),
                message,
            };
            self.answer(w.request, w.reply, r);
        }
    }

    /// The run is over: the stop asked for is answered with how it went; anything else
    /// still waiting, as unanswered.
    fn answer_at_end(&mut self) {
        for w in std::mem::take(&mut self.waiting) {
            let r = match (w.seq, self.processor.bridge.failure(), &self.error) {
                (None, None, None) if self.processor.bridge.phase() == Phase::Done => Reply {
                    ok: true,
                    ack: (!self.deaf).then_some("ok"),
                    message: "run ended: the board acknowledged the stop".into(),
                },
                (None, _, e) => Reply::failed(format!(
                    "run ended: {}",
                    e.as_deref()
                        .or(self.processor.bridge.failure())
                        .unwrap_or("without the board's acknowledgement")
                )),
                (Some(_), ..) => Reply::failed("the run ended before the board answered"),
            };
            self.answer(w.request, w.reply, r);
        }
        let _ = self.out.flush();
    }

    /// Between steps: what the bridge queued goes to the write queue, its CAN frames to the
    /// outputs; the run ends when the bridge is done or a fault ends it.
    fn after_step(&mut self) -> Flow {
        self.answer_acks();
        let out = self.processor.bridge.output();
        if self.tx.is_empty() && !out.is_empty() {
            self.tx_since = Instant::now();
        }
        self.tx.extend_from_slice(out);
        out.clear();
        self.processor.can_frames(host_now_ns(), self.out);
        if self.processor.live.fatal.is_some() {
            return Flow::End;
        }
        let phase = self.processor.bridge.phase();
        if phase == Phase::Done {
            if let Some(f) = self.processor.bridge.failure() {
                self.error.get_or_insert_with(|| f.to_string());
            }
            if self.processor.bridge.board().is_none() && self.error.is_none() {
                self.error = Some(self.no_board_info());
            }
            return Flow::End;
        }
        if self.stream_start.is_none() && matches!(phase, Phase::Start | Phase::Stream) {
            self.stream_start = Some(Instant::now());
        }
        Flow::Go
    }

    /// Why the run ended without board info, told apart: stopped during the handshake,
    /// board info that came but was refused, a board that streamed without it, or nothing
    /// from a board at all.
    fn no_board_info(&self) -> String {
        let bridge = &self.processor.bridge;
        let c = bridge.counters();
        let refused = c.payload_errors + c.version_errors + c.unknown_types;
        let asked = format!(
            "no board info after {} requests over {:.1} s",
            bridge::INFO_ATTEMPTS,
            f64::from(bridge::INFO_ATTEMPTS) * bridge::RETRY_S
        );
        if self.shutdown_seen {
            "stopped during the handshake, before the board sent its board info".into()
        } else if refused > 0 {
            format!(
                "the board answered, but {refused} of its frames were refused (a board info it sent out of range? see the notices above); {asked}"
            )
        } else if bridge.samples_waiting() > 0 {
            format!(
                "the board streams samples ({} received) but never sent its board info; {asked}",
                bridge.samples_waiting()
            )
        } else if c.frames > 0 || c.crc_errors > 0 {
            format!(
                "something answered ({} frames, {} CRC errors) but sent no board info; {asked}",
                c.frames, c.crc_errors
            )
        } else {
            format!("no board answered: {asked} (is a board connected, at this line speed?)")
        }
    }

    /// The next wake-up: statistics, the deadline, the bridge's retries, the stall
    /// watchdog (streaming, and nothing at all arrived for [`STALL_S`] or 20 sample
    /// periods of a slow board: the link is treated as lost when it can be reopened).
    fn wake(&self, can_reopen: bool) -> Wake {
        let bridge = &self.processor.bridge;
        let deadline = match (self.seconds, self.stream_start) {
            (Some(s), Some(st)) if bridge.phase() != Phase::Stop => {
                Some(st + Duration::from_secs_f64(s))
            }
            _ => None,
        };
        let timer = bridge
            .next_timer_s()
            .map(|s| self.t0 + Duration::from_secs_f64(s.max(0.0)));
        let stall_s = bridge.board().map_or(STALL_S, |b| {
            STALL_S.max(20.0 / f64::from(b.sample_rate_hz.max(1)))
        });
        let stall = (can_reopen && bridge.phase() == Phase::Stream)
            .then(|| (self.last_rx + Duration::from_secs_f64(stall_s), stall_s));
        let answer = self.waiting.iter().map(|w| w.until).min();
        // While the board streams, what goes back to it (the result frames) waits up to
        // RESULT_BATCH_S or RESULT_BATCH_BYTES: one write for several reads.
        let batch_until = self.tx_since + Duration::from_secs_f64(RESULT_BATCH_S);
        let write = !self.tx.is_empty()
            && (bridge.phase() != Phase::Stream
                || self.tx.len() >= RESULT_BATCH_BYTES
                || Instant::now() >= batch_until);
        let batch = (!self.tx.is_empty() && !write).then_some(batch_until);
        let at = [
            batch,
            Some(self.next_stats),
            deadline,
            timer,
            stall.map(|s| s.0),
            answer,
        ]
        .into_iter()
        .flatten()
        .min()
        .unwrap_or(self.next_stats);
        Wake {
            at,
            write,
            deadline,
            stall,
        }
    }

    fn on_read(&mut self, res: std::io::Result<usize>, buf: &[u8], can_reopen: bool) -> Flow {
        let stopping = self.processor.bridge.phase() == Phase::Stop;
        let n = match res {
            // After a stop, the board going away is the end of the run, not a fault.
            Ok(0) | Err(_) if stopping => return Flow::End,
            Ok(0) if can_reopen => return Flow::Lost("end of file".into()),
            Err(e) if can_reopen => return Flow::Lost(e.to_string()),
            Ok(0) => return self.fail("link closed (end of file)".into()),
            Err(e) => return self.fail(format!("link read failed: {e}")),
            Ok(n) => n,
        };
        self.last_rx = Instant::now();
        let now_s = self.now_s();
        self.receive(&buf[..n], host_now_ns(), now_s);
        Flow::Go
    }

    fn on_write(&mut self, res: std::io::Result<usize>, can_reopen: bool) -> Flow {
        match res {
            Ok(n) => {
                self.tx.drain(..n);
                Flow::Go
            }
            // After a stop, the board going away is the end of the run, not a fault.
            Err(_) if self.processor.bridge.phase() == Phase::Stop => Flow::End,
            Err(e) if can_reopen => Flow::Lost(format!("write failed: {e}")),
            Err(e) => self.fail(format!("link write failed: {e}")),
        }
    }

    fn fail(&mut self, why: String) -> Flow {
        self.error.get_or_insert(why);
        Flow::End
    }

    fn on_timer(&mut self, wake: &Wake) -> Flow {
        let now_i = Instant::now();
        let now_s = self.now_s();
        if let Some(n) = self.processor.bridge.tick(now_s) {
            if matches!(n, bridge::Notice::NoAnswer("stop")) {
                self.deaf = true;
            }
            self.emit(&Event::Notice {
                t_ns: host_now_ns(),
                notice: &n,
            });
        }
        if wake.deadline.is_some_and(|d| now_i >= d) {
            self.processor.bridge.finish(now_s);
        }
        for w in std::mem::take(&mut self.waiting) {
            if now_i < w.until {
                self.waiting.push(w);
                continue;
            }
            if let Some(seq) = w.seq {
                self.processor.bridge.forget_user_command(seq);
            }
            let why = format!("the board did not answer within {ANSWER_WAIT_S} s");
            self.answer(w.request, w.reply, Reply::failed(why));
        }
        if now_i >= self.next_stats {
            self.stats_tick(now_i);
        }
        match wake.stall {
            Some((at, s)) if now_i >= at => Flow::Lost(format!("stalled: no data for {s:.1} s")),
            _ => Flow::Go,
        }
    }

    fn stats_tick(&mut self, now_i: Instant) {
        let (t, n, lost_before) = self.last_stats;
        let samples = self.processor.bridge.samples();
        let lost_by_now = self.processor.bridge.counters().frames_lost;
        let span_s = now_i.duration_since(t).as_secs_f64().max(1e-9);
        let rate = (samples - n) as f64 / span_s;
        let lost = lost_by_now.saturating_sub(lost_before);
        self.last_stats = (now_i, samples, lost_by_now);
        let busy = std::mem::take(&mut self.busy).as_secs_f64() / span_s;
        let quiet = self
            .overload_told
            .is_none_or(|at| now_i.duration_since(at) >= Duration::from_secs(OVERLOAD_REPEAT_S));
        let behind = busy > OVERLOAD_BUSY || (lost > 0 && busy > OVERLOAD_LOSS_BUSY);
        if behind && quiet {
            self.overload_told = Some(now_i);
            let estimator = self.processor.estimator_name();
            self.emit(&Event::Notice {
                t_ns: host_now_ns(),
                notice: &bridge::Notice::Overload {
                    busy,
                    lost,
                    samples_per_s: rate,
                    estimator,
                },
            });
        }
        self.next_stats = now_i + Duration::from_secs(1);
        let st = self.stats(rate);
        self.emit(&Event::Stats {
            t_ns: host_now_ns(),
            stats: &st,
            last: false,
        });
        let _ = self.out.flush();
    }

    fn on_shutdown(&mut self) -> Flow {
        self.shutdown_seen = true;
        let now = self.now_s();
        self.processor.bridge.finish(now);
        Flow::Go
    }

    fn stats(&self, rate_hz: f64) -> RunStats {
        let mut st = self
            .processor
            .stats(self.t0.elapsed().as_secs_f64(), rate_hz);
        st.reconnects = self.reconnects;
        st.output_dropped = self.out.dropped();
        st
    }

    /// The link was lost: it is opened again with backoff until it comes back (the
    /// handshake restarts), or the run ends (no way to reopen, shutdown, the deadline).
    async fn reconnect<L>(
        &mut self,
        why: &str,
        reopen: &mut Option<Reopen<'_, L>>,
        shutdown: &mut watch::Receiver<bool>,
        deadline: Option<Instant>,
    ) -> Option<L> {
        let open = reopen.as_mut()?;
        self.emit(&Event::LinkLost {
            t_ns: host_now_ns(),
            why,
        });
        // What was queued was for a board that is gone.
        self.tx.clear();
        let mut wait_s = 0.05;
        let give_up = self
            .give_up_after_s
            .map(|s| Instant::now() + Duration::from_secs_f64(s));
        loop {
            if give_up.is_some_and(|g| Instant::now() >= g) {
                self.error = Some(format!(
                    "link lost: {why}; not back after {} s (--give-up-after)",
                    self.give_up_after_s.unwrap_or_default()
                ));
                return None;
            }
            let past_deadline = deadline.is_some_and(|d| Instant::now() >= d);
            if self.shutdown_seen || *shutdown.borrow() || past_deadline {
                // Ended while the link was away: the stop cannot be sent.
                if !self.shutdown_seen && !past_deadline && !*shutdown.borrow() {
                    self.error = Some(format!("link lost: {why}"));
                }
                return None;
            }
            let mut wake = Instant::now() + Duration::from_secs_f64(wait_s);
            if let Some(g) = give_up {
                wake = wake.min(g);
            }
            tokio::select! {
                _ = tokio::time::sleep_until(wake) => {}
                _ = shutdown.changed() => { self.shutdown_seen = true; }
            }
            match open() {
                Ok(l) => {
                    self.reconnects += 1;
                    self.last_rx = Instant::now();
                    let now = self.now_s();
                    self.processor.bridge.reconnect(now);
                    self.emit(&Event::LinkUp {
                        t_ns: host_now_ns(),
                    });
                    return Some(l);
                }
                Err(e) => {
                    tracing::debug!(%e, wait_s, "reopen failed; retrying");
                    wait_s = (wait_s * 2.0).min(REOPEN_MAX_WAIT_S);
                }
            }
        }
    }

    /// Everything queued goes out before the link is let go (the last results; on
    /// SocketCAN the pump task's queue), within [`CLOSE_WAIT_S`].
    async fn close<W: AsyncWrite + Unpin>(&mut self, w: &mut W) {
        if self.deaf {
            // It answered none of the stops: it reads nothing, so nothing is waited for.
            return;
        }
        let out = self.processor.bridge.output();
        self.tx.extend_from_slice(out);
        out.clear();
        let tx = std::mem::take(&mut self.tx);
        let _ = tokio::time::timeout(Duration::from_secs_f64(CLOSE_WAIT_S), async {
            w.write_all(&tx).await?;
            w.shutdown().await
        })
        .await;
    }

    /// The final statistics to the outputs, which are then finished.
    fn end(mut self) -> RunStats {
        self.processor.can_frames(host_now_ns(), self.out);
        self.processor.live.flush_notices(host_now_ns(), self.out);
        let streamed = self
            .stream_start
            .map_or(self.t0.elapsed(), |s| s.elapsed())
            .as_secs_f64();
        let mut st = self.stats(self.processor.bridge.samples() as f64 / streamed.max(1e-9));
        st.error = self.processor.live.fatal.take().or(self.error.take());
        self.emit(&Event::Stats {
            t_ns: host_now_ns(),
            stats: &st,
            last: true,
        });
        let finished = self.out.finish();
        st.output_dropped = self.out.dropped();
        let failed = self.processor.live.output_error.take().or(finished.err());
        if let Some(e) = failed.filter(|e| e.kind() != std::io::ErrorKind::BrokenPipe) {
            st.error.get_or_insert(format!("output failed: {e}"));
        }
        st
    }
}
