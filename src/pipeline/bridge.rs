//! The bridge's link logic without I/O: handshake, calibration, time mapping, stop.
//! Bytes and times go in; frames to send and calibrated samples come out.

use crate::board::{Board, BoardFile, BoardFileError};
use crate::calibrate::{Calibration, HostClock, TickUnwrapper};
use crate::protocol::codec::{Codec, UartCodec};
use crate::protocol::{
    AckStatus, Command, CommandKind, Counts, DecodeError, Event, EventRef, Frame, LinkCounters,
    Message, Sample,
};

/// A calibrated, timestamped sample: what every sink receives.
#[derive(Debug, Clone)]
pub struct CalibratedSample {
    /// Sequence number of the sample frame.
    pub seq: u32,
    /// Board time since the first sample, ns (from the unwrapped tick counter).
    pub board_time_ns: u64,
    /// Board time mapped to host time (UNIX epoch), ns.
    pub host_time_ns: i64,
    /// Host time when the bytes were read (UNIX epoch), ns.
    pub rx_time_ns: i64,
    /// Rate of each gyro, deg/s.
    pub rates_dps: Vec<f64>,
    /// Raw ADC counts as received.
    pub counts: Counts,
    /// Board temperature, degrees Celsius.
    pub temperature_c: Option<f64>,
    /// The array estimator's output for this sample, when one runs.
    pub estimate: Option<crate::estimate::Estimate>,
    /// Sequence numbers found missing just before this sample (frames lost on the link;
    /// never filled in).
    pub lost_before: u32,
    /// The sample arrived after a later one (reordered on the link): it is delivered with
    /// its own board time, out of order, and the estimator skips it.
    pub late: bool,
    /// Its tick counter went backwards (a glitch): its board time is held at the previous
    /// sample's, and `tick_glitches` counts it.
    pub tick_glitch: bool,
    /// Gyros whose count is outside the ADC's range (bit i: gyro i; see SPEC section 4):
    /// not calibrated (their rate is NaN, null in every output), the estimator skips the
    /// sample, and `counts_out_of_range` counts it.
    pub out_of_range: u32,
}

/// What the bridge delivers downstream, in order.
#[derive(Debug, Clone, Copy)]
pub enum Delivery<'a> {
    /// The board description (first, and again whenever it changes).
    Board(&'a Board),
    /// A calibrated sample.
    Sample(&'a CalibratedSample),
    /// Something the caller should know about.
    Notice(&'a Notice),
}

/// Where the bridge is in its conversation with the board.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// Asking for board info.
    Info,
    /// Board known; waiting for the start acknowledgement (samples already accepted).
    Start,
    /// Streaming.
    Stream,
    /// Stop sent; draining until its acknowledgement.
    Stop,
    /// Finished.
    Done,
}

/// Something the bridge wants the caller to know about.
#[derive(Debug, Clone)]
pub enum Notice {
    /// A decode error (already counted).
    Decode(DecodeError),
    /// The board reported a status.
    Status(crate::protocol::Status),
    /// The board refused a command.
    Nack(u8, AckStatus),
    /// The board did not answer a command after every retry.
    NoAnswer(&'static str),
    /// Board info received (or changed).
    Board,
    /// The board started again (its sequence numbers and ticks restarted): the time mapping
    /// restarts and the handshake runs again.
    BoardReset,
    /// The board's CAN frames and the results sent back need more than the bus carries
    /// (SPEC section 7's bus load): frames will be lost.
    BusLoad {
        /// Bits per second needed: unstuffed, and with worst-case bit stuffing.
        need_bps: (f64, f64),
        /// The bus bitrate, bit/s (`None`: not known, as on vcan; compared with the
        /// 1 Mbit/s of the fastest classic CAN bus).
        bus_bps: Option<u32>,
        /// Gyros, sample rate (Hz), results per second (Hz): what the load is made of.
        made_of: (usize, u32, f64),
    },
    /// A sample held a count outside the ADC's range (the first of a gyro: the first bad
    /// count seen).
    OutOfRange {
        /// Sequence number of the sample.
        seq: u32,
        /// The gyro.
        gyro: usize,
        /// Its count.
        count: i32,
        /// The counts the ADC can give (inclusive).
        range: (i32, i32),
    },
    /// A gyro was isolated as failing, or taken back.
    Isolation(crate::estimate::IsolationEvent),
    /// A request from outside the run loop ([`crate::pipeline::control`]) and its answer.
    Control {
        /// The request's name (`stop`, `set_rate`, ...).
        request: &'static str,
        /// Its answer, for people.
        answer: String,
    },
    /// More notices of one kind came in the last second than are told in full
    /// ([`crate::pipeline::processor::NOTICES_PER_S`]): how many were left out (all of them
    /// are counted in the statistics).
    Suppressed {
        /// The kind: `link` (decode errors), `board status`, ...
        kind: &'static str,
        /// Notices of that kind left out over the second.
        count: u64,
    },
    /// The bridge spent more than [`crate::pipeline::OVERLOAD_BUSY`] of the last
    /// second handling what the board sent (decode, estimator, outputs), or more than
    /// [`crate::pipeline::OVERLOAD_LOSS_BUSY`] of it while the link lost frames: it cannot
    /// keep up, and the link's buffers overflow.
    Overload {
        /// Share of the second spent handling reads (dimensionless, 0..1 and above).
        busy: f64,
        /// Frames the link lost over the second (sequence gaps).
        lost: u64,
        /// Samples per second received over it, 1/s.
        samples_per_s: f64,
        /// The live estimator's name, if one runs.
        estimator: Option<&'static str>,
    },
}

impl Notice {
    /// The kind of notice, for rate limiting and summaries.
    pub fn kind(&self) -> &'static str {
        match self {
            Notice::Decode(_) => "link decode error",
            Notice::Status(_) => "board status",
            Notice::Nack(..) => "refused command",
            Notice::NoAnswer(_) => "unanswered command",
            Notice::Board => "board info",
            Notice::BoardReset => "board reset",
            Notice::OutOfRange { .. } => "count out of range",
            Notice::BusLoad { .. } => "bus load",
            Notice::Isolation(_) => "isolation",
            Notice::Control { .. } => "control",
            Notice::Suppressed { .. } => "suppressed",
            Notice::Overload { .. } => "overload",
        }
    }
}

/// Retry period for commands, s.
pub const RETRY_S: f64 = 0.3;
/// Attempts before giving up on board info.
pub const INFO_ATTEMPTS: u32 = 10;
/// Attempts for start.
pub const CMD_ATTEMPTS: u32 = 5;
/// Attempts for stop: three, [`STOP_RETRY_S`] apart, so a run ends within a second of its
/// deadline or a signal even when the board never answers (a deaf board).
pub const STOP_ATTEMPTS: u32 = 3;
/// Retry period for stop, s: given up 0.75 s after the first.
pub const STOP_RETRY_S: f64 = 0.25;
/// Tries of a command the board refused as busy (it may pass later), the waits between
/// them doubling from [`BUSY_BACKOFF_S`]; any other refusal fails at once.
pub const BUSY_RETRIES: u32 = 4;
/// The first wait after a busy refusal, s (then 0.4, 0.8, 1.6: 3 s in all).
pub const BUSY_BACKOFF_S: f64 = 0.2;
/// Samples kept while board info is not yet known.
pub const MAX_EARLY_SAMPLES: usize = 100_000;

/// The sans-IO bridge.
pub struct Bridge {
    codec: Box<dyn Codec>,
    /// The calibrated-rate buffer lent to each output sample, deg/s.
    rates_buf: Vec<f64>,
    out: Vec<u8>,
    phase: Phase,
    attempts: u32,
    retry_at_s: f64,
    pending_cmd: Vec<u32>,
    board_file: Option<BoardFile>,
    board: Option<Board>,
    cal: Option<Calibration>,
    ticks: TickUnwrapper,
    clock: HostClock,
    early: Vec<(u32, Sample, i64)>,
    samples: u64,
    samples_dropped_early: u64,
    samples_link_timed: u64,
    channel_mismatch: u64,
    counts_out_of_range: u64,
    /// Samples compensated for temperature, and those a model was given for but that
    /// carried no temperature.
    temperature_counts: (u64, u64),
    set_rate_hz: Option<u32>,
    /// The codec's `seq_resets` already handled.
    resets_seen: u64,
    /// Board resets handled.
    board_resets: u64,
    /// The next sample's tick starts the counter again (after a reset).
    reanchor: bool,
    /// Board time and receive time of the last sample delivered in order, ns.
    last_times_ns: Option<(u64, i64)>,
    /// Tick glitches counted by unwrappers replaced since (a new tick rate).
    tick_glitches_before: u64,
    /// Frames found missing before other frames since the last sample (a gap seen at the
    /// handshake after a reconnection): flagged on the next sample.
    lost_pending: u32,
    /// Busy refusals of the current command so far.
    busy: u32,
    /// Why the run failed on the board's side (a refused or unanswered start or stop).
    failure: Option<String>,
    /// The board as a recording holds it, for samples that come before any board info.
    recorded_board: Option<Board>,
    /// The board in use came from [`Bridge::use_recorded_board`].
    board_from_record: bool,
    /// Sequence numbers of commands asked from outside ([`Bridge::user_command`]) not yet
    /// acknowledged.
    user_cmds: Vec<u32>,
    /// Their acknowledgements, for [`Bridge::take_user_acks`].
    user_acks: Vec<crate::protocol::Ack>,
    /// The last commands sent: sequence number and monotonic send time, s.
    sent_at: Vec<(u32, f64)>,
    /// Round trip of the last command acknowledged (sent to its ack), s.
    last_rtt_s: Option<f64>,
}

impl Bridge {
    /// A bridge that will override the board's description with `board_file`, and ask for
    /// `set_rate_hz` before starting when given.
    pub fn new(board_file: Option<BoardFile>, set_rate_hz: Option<u32>) -> Bridge {
        Bridge::with_codec(Box::new(UartCodec::new()), board_file, set_rate_hz)
    }

    /// The same over another link framing (CAN: [`crate::protocol::codec::CanHost`]).
    pub fn with_codec(
        codec: Box<dyn Codec>,
        board_file: Option<BoardFile>,
        set_rate_hz: Option<u32>,
    ) -> Bridge {
        Bridge {
            codec,
            rates_buf: Vec::new(),
            out: Vec::new(),
            phase: Phase::Info,
            attempts: 0,
            retry_at_s: 0.0,
            pending_cmd: Vec::new(),
            board_file,
            board: None,
            cal: None,
            ticks: TickUnwrapper::new(1),
            clock: HostClock::new(),
            early: Vec::new(),
            samples: 0,
            samples_dropped_early: 0,
            samples_link_timed: 0,
            counts_out_of_range: 0,
            temperature_counts: (0, 0),
            channel_mismatch: 0,
            set_rate_hz,
            resets_seen: 0,
            board_resets: 0,
            reanchor: false,
            last_times_ns: None,
            lost_pending: 0,
            tick_glitches_before: 0,
            busy: 0,
            failure: None,
            recorded_board: None,
            board_from_record: false,
            user_cmds: Vec::new(),
            user_acks: Vec::new(),
            sent_at: Vec::new(),
            last_rtt_s: None,
        }
    }

    /// The board as a recording holds it (its `board` record, board.toml applied): used when
    /// a sample arrives before any board info frame, as in a later part of a rotated session
    /// replayed on its own (the board's info is in the first part). Board info on the link
    /// always wins.
    pub fn use_recorded_board(&mut self, board: Board) {
        self.recorded_board = Some(board);
    }

    /// The samples were calibrated with a recorded board ([`Bridge::use_recorded_board`]),
    /// not with board info from the link.
    pub fn board_from_record(&self) -> bool {
        self.board_from_record
    }

    /// Current phase.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// The board, once known.
    pub fn board(&self) -> Option<&Board> {
        self.board.as_ref()
    }

    /// Link counters.
    pub fn counters(&self) -> &LinkCounters {
        self.codec.counters()
    }

    /// CAN frames received and sent since the last call (CAN links only), for raw
    /// captures.
    pub fn take_can_log(&mut self) -> Vec<crate::protocol::codec::CanLogEntry> {
        self.codec
            .can()
            .map(|c| c.take_can_log())
            .unwrap_or_default()
    }

    /// Samples delivered so far.
    pub fn samples(&self) -> u64 {
        self.samples
    }

    /// Why the run failed on the board's side, once it did: a start or stop refused (after
    /// the busy retries) or never answered.
    pub fn failure(&self) -> Option<&str> {
        self.failure.as_deref()
    }

    /// Samples received before any board info (held for it, or dropped past the hold).
    pub fn samples_waiting(&self) -> u64 {
        self.early.len() as u64 + self.samples_dropped_early
    }

    /// Samples discarded because board info never came in time.
    pub fn samples_dropped_early(&self) -> u64 {
        self.samples_dropped_early
    }

    /// Samples whose receive time came from the link (SocketCAN kernel timestamps) rather
    /// than from the host's read.
    pub fn samples_link_timed(&self) -> u64 {
        self.samples_link_timed
    }

    /// Samples refused because their channel count differs from the board's.
    pub fn channel_mismatch(&self) -> u64 {
        self.channel_mismatch
    }

    /// Samples with a count outside the ADC's range, so far.
    pub fn counts_out_of_range(&self) -> u64 {
        self.counts_out_of_range
    }

    /// Samples compensated for temperature, and samples left uncompensated for want of a
    /// temperature although board.toml gives a model, so far.
    pub fn temperature_counts(&self) -> (u64, u64) {
        self.temperature_counts
    }

    /// Samples whose tick counter went backwards (glitches), over every board epoch.
    pub fn tick_glitches(&self) -> u64 {
        self.ticks.glitches() + self.tick_glitches_before
    }

    /// Board resets detected (the sequence numbers started again).
    pub fn board_resets(&self) -> u64 {
        self.board_resets
    }

    /// The host clock map.
    pub fn clock(&self) -> &HostClock {
        &self.clock
    }

    /// Queues a result frame for the board.
    pub fn send_result(&mut self, r: crate::protocol::ResultMsg) {
        self.codec.encode(&Message::Result(r), &mut self.out);
    }

    /// Bytes to send; the caller writes and clears them.
    pub fn output(&mut self) -> &mut Vec<u8> {
        &mut self.out
    }

    /// When [`Bridge::tick`] next needs calling (monotonic s), if at all.
    pub fn next_timer_s(&self) -> Option<f64> {
        matches!(self.phase, Phase::Info | Phase::Start | Phase::Stop).then_some(self.retry_at_s)
    }

    /// Sends a command asked for from outside the run loop (start, set-rate) while the board
    /// streams, and returns its sequence number: its acknowledgement comes back through
    /// [`Bridge::take_user_acks`] (an `ok` to set-rate asks for the new board info). Not
    /// retried; `Err` says why it cannot be sent now.
    pub fn user_command(&mut self, c: Command, now_s: f64) -> Result<u32, &'static str> {
        match self.phase {
            Phase::Start | Phase::Stream => {}
            Phase::Info => return Err("the board has not sent its board info yet"),
            Phase::Stop | Phase::Done => return Err("the run is ending"),
        }
        let seq = self.codec.encode(&Message::Command(c), &mut self.out);
        self.user_cmds.push(seq);
        self.sent(seq, now_s);
        Ok(seq)
    }

    /// Forgets a command of [`Bridge::user_command`] that went unanswered.
    pub fn forget_user_command(&mut self, seq: u32) {
        self.user_cmds.retain(|&s| s != seq);
    }

    /// The acknowledgements of [`Bridge::user_command`]s received since the last call.
    pub fn take_user_acks(&mut self) -> Vec<crate::protocol::Ack> {
        std::mem::take(&mut self.user_acks)
    }

    /// Round trip of the last command the board acknowledged (from sending it to its
    /// ack, host time), s: the handshake's, a stop's, or a request's from outside.
    pub fn command_rtt_s(&self) -> Option<f64> {
        self.last_rtt_s
    }

    /// Keeps the send time of command `seq` for its round trip (the last few only).
    fn sent(&mut self, seq: u32, now_s: f64) {
        if self.sent_at.len() >= 16 {
            self.sent_at.remove(0);
        }
        self.sent_at.push((seq, now_s));
    }

    fn command(&mut self, c: Command, now_s: f64) {
        let seq = self.codec.encode(&Message::Command(c), &mut self.out);
        self.sent(seq, now_s);
        self.pending_cmd.push(seq);
        let period = if matches!(c, Command::Stop) {
            STOP_RETRY_S
        } else {
            RETRY_S
        };
        self.retry_at_s = now_s + period;
    }

    /// Begins: asks for board info. `now_s` is a monotonic time in seconds.
    pub fn begin(&mut self, now_s: f64) {
        self.codec.link_output(&mut self.out);
        self.phase = Phase::Info;
        self.attempts = 1;
        self.command(Command::RequestInfo, now_s);
    }

    /// The link was opened again after a loss: forget unanswered commands and handshake
    /// again (board info, then start), keeping the counters, the calibration and the time
    /// mapping (samples go on being accepted meanwhile).
    pub fn reconnect(&mut self, now_s: f64) {
        if matches!(self.phase, Phase::Stop | Phase::Done) {
            return;
        }
        self.pending_cmd.clear();
        self.out.clear();
        self.begin(now_s);
    }

    /// Requests the end: sends stop and drains until it is acknowledged.
    pub fn finish(&mut self, now_s: f64) {
        if matches!(self.phase, Phase::Stop | Phase::Done) {
            return;
        }
        if self.phase == Phase::Info {
            self.phase = Phase::Done;
            return;
        }
        self.phase = Phase::Stop;
        self.pending_cmd.clear();
        self.attempts = 1;
        self.command(Command::Stop, now_s);
    }

    /// Retries due at `now_s`; returns a notice when a command went unanswered.
    pub fn tick(&mut self, now_s: f64) -> Option<Notice> {
        if now_s < self.retry_at_s {
            return None;
        }
        let (cmd, max, what) = match self.phase {
            Phase::Info => (Command::RequestInfo, INFO_ATTEMPTS, "request-info"),
            Phase::Start => (self.start_command(), CMD_ATTEMPTS, "start"),
            Phase::Stop => (Command::Stop, STOP_ATTEMPTS, "stop"),
            _ => return None,
        };
        if self.attempts >= max {
            let was = self.phase;
            self.phase = match was {
                // Streaming may work even if the ack was lost (samples came): go on, but say
                // so; with no sample either, the start failed.
                Phase::Start if self.samples > 0 || !self.early.is_empty() => Phase::Stream,
                _ => Phase::Done,
            };
            if was != Phase::Info && self.phase == Phase::Done {
                self.failure = Some(match was {
                    Phase::Stop => format!(
                        "the board answered none of {max} stop commands: it may still be streaming"
                    ),
                    _ => format!(
                        "the board answered none of {max} start commands and sent no sample"
                    ),
                });
            }
            return Some(Notice::NoAnswer(what));
        }
        self.attempts += 1;
        self.command(cmd, now_s);
        None
    }

    fn start_command(&self) -> Command {
        match self.set_rate_hz {
            Some(hz) if self.board.as_ref().is_some_and(|b| b.sample_rate_hz != hz) => {
                Command::SetRate { hz }
            }
            _ => Command::Start,
        }
    }

    fn set_board(&mut self, info: &crate::protocol::BoardInfo) -> Result<(), BoardFileError> {
        let mut board = Board::from_info(info);
        if let Some(f) = &self.board_file {
            board.apply(f)?;
        }
        self.install(board);
        Ok(())
    }

    /// Calibrates from `board` on.
    fn install(&mut self, board: Board) {
        self.cal = Some(Calibration::new(&board));
        if self.board.as_ref().map(|b| b.tick_rate_hz) != Some(board.tick_rate_hz) {
            self.tick_glitches_before += self.ticks.glitches();
            self.ticks = TickUnwrapper::new(board.tick_rate_hz);
        }
        self.board = Some(board);
    }

    /// Bytes received at host time `rx_ns` (UNIX ns) and monotonic time `now_s`. Calibrated
    /// samples and notices go to `emit`, in order. Fails only on a board file that does not
    /// fit the board.
    pub fn receive(
        &mut self,
        bytes: &[u8],
        rx_ns: i64,
        now_s: f64,
        emit: &mut dyn FnMut(Delivery<'_>),
    ) -> Result<(), BoardFileError> {
        self.codec.push(bytes);
        while let Some(ev) = self.codec.poll_ref() {
            // Hot path: a sample once the calibration is known, copied out of the
            // decoder's slot (no allocation).
            if let EventRef::Frame(Frame {
                seq,
                message: Message::Sample(s),
            }) = ev
                && self.cal.is_some()
            {
                let (seq, s) = (*seq, *s);
                let rx = match self.codec.can().and_then(|c| c.event_rx_ns()) {
                    Some(t) => {
                        self.samples_link_timed += 1;
                        t
                    }
                    None => rx_ns,
                };
                if self.codec.counters().seq_resets > self.resets_seen {
                    self.board_reset(now_s, emit);
                }
                self.deliver(seq, &s, rx, emit);
                continue;
            }
            let f = match ev.to_event() {
                Event::Frame(f) => f,
                Event::Error(e) => {
                    emit(Delivery::Notice(&Notice::Decode(e)));
                    continue;
                }
            };
            let seq_restart = self.codec.counters().seq_resets > self.resets_seen;
            if seq_restart {
                self.board_reset(now_s, emit);
            }
            if !matches!(f.message, Message::Sample(_)) {
                self.lost_pending += self.codec.seq_status().lost_before();
            }
            self.on_frame(f, seq_restart, rx_ns, now_s, emit)?;
        }
        Ok(())
    }

    /// A frame other than a calibrated sample on the hot path.
    fn on_frame(
        &mut self,
        f: Frame,
        seq_restart: bool,
        rx_ns: i64,
        now_s: f64,
        emit: &mut dyn FnMut(Delivery<'_>),
    ) -> Result<(), BoardFileError> {
        match f.message {
            Message::BoardInfo(info) => {
                let known = self.board.clone();
                self.set_board(&info)?;
                // The recorded board confirmed by the link's own is not news.
                if !(self.board_from_record && known == self.board) {
                    emit(Delivery::Notice(&Notice::Board));
                    emit(Delivery::Board(self.board.as_ref().expect("just set")));
                }
                self.board_from_record = false;
                if self.phase == Phase::Info {
                    self.phase = Phase::Start;
                    self.attempts = 1;
                    self.pending_cmd.clear();
                    let c = self.start_command();
                    self.command(c, now_s);
                    for (seq, s, rx) in std::mem::take(&mut self.early) {
                        self.deliver(seq, &s, rx, emit);
                    }
                }
            }
            Message::Sample(s) => {
                if self.cal.is_none()
                    && let Some(b) = self.recorded_board.take()
                {
                    self.install(b);
                    self.board_from_record = true;
                    emit(Delivery::Notice(&Notice::Board));
                    emit(Delivery::Board(self.board.as_ref().expect("just set")));
                }
                if self.cal.is_some() {
                    self.deliver(f.seq, &s, rx_ns, emit);
                } else if self.early.len() < MAX_EARLY_SAMPLES {
                    self.early.push((f.seq, s, rx_ns));
                } else {
                    self.samples_dropped_early += 1;
                }
            }
            Message::Ack(a) => self.on_ack(&a, now_s, emit),
            Message::Status(s) => {
                // A board that says it powered up was reset, whether or not its sequence
                // numbers showed it yet (on CAN only samples carry them): the restart they
                // show next is this one.
                if s.code == crate::protocol::STATUS_POWER_UP && !seq_restart {
                    self.board_reset(now_s, emit);
                    self.resets_seen += 1;
                }
                emit(Delivery::Notice(&Notice::Status(s)));
            }
            Message::Result(_) | Message::Command(_) => {}
        }
        Ok(())
    }

    /// An acknowledgement: the handshake moves on when it answers what the phase waits for.
    fn on_ack(&mut self, a: &crate::protocol::Ack, now_s: f64, emit: &mut dyn FnMut(Delivery<'_>)) {
        if let Some(&(_, t)) = self.sent_at.iter().find(|(s, _)| *s == a.command_seq) {
            self.last_rtt_s = Some(now_s - t);
        }
        if let Some(i) = self.user_cmds.iter().position(|&s| s == a.command_seq) {
            self.user_cmds.swap_remove(i);
            if a.status == AckStatus::Ok && a.answers() == Some(CommandKind::SetRate) {
                // Board info changes with the rate: asked for (not retried: the samples'
                // own board times go on either way).
                self.codec
                    .encode(&Message::Command(Command::RequestInfo), &mut self.out);
            }
            self.user_acks.push(*a);
            return;
        }
        if !self.pending_cmd.contains(&a.command_seq) {
            return;
        }
        if a.status != AckStatus::Ok {
            emit(Delivery::Notice(&Notice::Nack(a.command, a.status)));
            let what = match (self.phase, a.answers()) {
                (Phase::Start, Some(CommandKind::Start)) => "start",
                (Phase::Start, Some(CommandKind::SetRate)) => "set-rate",
                (Phase::Stop, Some(CommandKind::Stop)) => "stop",
                _ => return,
            };
            self.pending_cmd.clear();
            if a.status == AckStatus::Busy && self.busy < BUSY_RETRIES {
                // Asked again by `tick` after the backoff, as a fresh command.
                self.retry_at_s = now_s + BUSY_BACKOFF_S * f64::from(1u32 << self.busy);
                self.busy += 1;
                self.attempts = 0;
                return;
            }
            let status = a.status.name();
            self.failure = Some(format!(
                "the board refused {what}: {status}{}",
                if self.busy > 0 {
                    format!(
                        " ({} tries over {:.1} s)",
                        self.busy + 1,
                        BUSY_BACKOFF_S * f64::from((1u32 << self.busy) - 1)
                    )
                } else {
                    String::new()
                }
            ));
            self.phase = Phase::Done;
            return;
        }
        self.busy = 0;
        match (self.phase, a.answers()) {
            (Phase::Start, Some(CommandKind::SetRate)) => {
                // Rate set; now start.
                self.set_rate_hz = None;
                self.pending_cmd.clear();
                self.command(Command::Start, now_s);
                // Board info changes with the rate.
                self.command(Command::RequestInfo, now_s);
            }
            (Phase::Start, Some(CommandKind::Start)) => {
                self.phase = Phase::Stream;
                self.pending_cmd.clear();
            }
            (Phase::Stop, Some(CommandKind::Stop)) => {
                self.phase = Phase::Done;
                self.pending_cmd.clear();
            }
            _ => {}
        }
    }

    /// The board started again: the tick counter is re-anchored at the next sample (board
    /// time goes on from the last sample plus the host time since), the host-clock map
    /// starts over, and board info and start are asked for again.
    fn board_reset(&mut self, now_s: f64, emit: &mut dyn FnMut(Delivery<'_>)) {
        self.resets_seen = self.codec.counters().seq_resets;
        self.board_resets += 1;
        self.reanchor = true;
        self.clock.restart();
        emit(Delivery::Notice(&Notice::BoardReset));
        if matches!(self.phase, Phase::Start | Phase::Stream) {
            self.pending_cmd.clear();
            self.begin(now_s);
        }
    }

    fn deliver(&mut self, seq: u32, s: &Sample, rx_ns: i64, emit: &mut dyn FnMut(Delivery<'_>)) {
        let cal = self.cal.as_ref().expect("calibration known");
        if s.counts.len() != cal.len() {
            // The board changed its channel count without new board info: counted.
            self.channel_mismatch += 1;
            return;
        }
        let status = self.codec.seq_status();
        let late = status == crate::protocol::seq::SeqStatus::Late;
        let board_time_ns = if late {
            self.ticks.earlier_ns(s.tick)
        } else {
            if std::mem::take(&mut self.reanchor)
                && let Some((b, r)) = self.last_times_ns
            {
                self.ticks
                    .restart_at_ns(b + u64::try_from(rx_ns - r).unwrap_or(0));
            }
            let t = self.ticks.board_time_ns(s.tick);
            if !self.ticks.last_glitched() {
                self.clock.observe(t, rx_ns);
            }
            self.last_times_ns = Some((t, rx_ns));
            t
        };
        // The rate buffer is lent to the output and taken back: no allocation per sample.
        let mut rates_dps = std::mem::take(&mut self.rates_buf);
        rates_dps.resize(cal.len(), 0.0);
        let out_of_range = cal.rates_dps(s.counts.as_slice(), &mut rates_dps);
        let temperature_c = s.temperature_centi_c.map(|t| f64::from(t) / 100.0);
        if cal.has_thermal() {
            match temperature_c {
                Some(t) => {
                    cal.compensate(t, &mut rates_dps);
                    self.temperature_counts.0 += 1;
                }
                None => self.temperature_counts.1 += 1,
            }
        }
        self.samples += 1;
        if out_of_range != 0 {
            self.counts_out_of_range += 1;
            let gyro = out_of_range.trailing_zeros() as usize;
            emit(Delivery::Notice(&Notice::OutOfRange {
                seq,
                gyro,
                count: s.counts.as_slice()[gyro],
                range: cal.counts_range(),
            }));
        }
        let out = CalibratedSample {
            seq,
            board_time_ns,
            host_time_ns: self.clock.next_host_ns(board_time_ns).unwrap_or(rx_ns),
            rx_time_ns: rx_ns,
            rates_dps,
            counts: s.counts,
            temperature_c,
            estimate: None,
            lost_before: status.lost_before() + std::mem::take(&mut self.lost_pending),
            late,
            tick_glitch: !late && self.ticks.last_glitched(),
            out_of_range,
        };
        emit(Delivery::Sample(&out));
        self.rates_buf = out.rates_dps;
    }
}

#[cfg(test)]
mod tests {
    //! The sans-IO bridge on plain inputs: bytes and times in, frames and deliveries out,
    //! no pty, no clock.
    use super::*;
    use crate::protocol::{
        Ack, BoardInfo, ChannelInfo, Decoder, Encoder, Level, Polarity, Sample, Status,
    };

    /// The board's end of the link: encodes what it says, decodes what the bridge sent.
    struct Board {
        enc: Encoder,
        dec: Decoder,
        tick: u32,
    }

    /// What one call of the bridge delivered.
    #[derive(Default)]
    struct Got {
        boards: usize,
        samples: Vec<(u32, u64, u32)>,
        notices: Vec<String>,
    }

    impl Board {
        fn new() -> Board {
            Board {
                enc: Encoder::new(),
                dec: Decoder::new(),
                tick: 0,
            }
        }
        fn info() -> Message {
            Message::BoardInfo(BoardInfo {
                serial: crate::protocol::bounded("T-1"),
                firmware: [1, 0, 0],
                sample_rate_hz: 1000,
                tick_rate_hz: 1_000_000,
                adc_bits: 16,
                polarity: Polarity::Bipolar,
                has_temperature: false,
                vref_v: 2.5,
                channels: [ChannelInfo {
                    scale_factor_mv_per_dps: 5.0,
                    null_v: 0.0,
                }; 3]
                    .into_iter()
                    .collect(),
            })
        }
        /// The commands the bridge sent since the last call: (sequence, command).
        fn commands(&mut self, b: &mut Bridge) -> Vec<(u32, Command)> {
            self.dec.push(b.output());
            b.output().clear();
            let mut v = Vec::new();
            while let Some(ev) = self.dec.poll() {
                if let Event::Frame(Frame {
                    seq,
                    message: Message::Command(c),
                }) = ev
                {
                    v.push((seq, c));
                }
            }
            v
        }
        fn say(&mut self, m: &Message) -> Vec<u8> {
            let mut out = Vec::new();
            self.enc.encode(m, &mut out);
            out
        }
        fn sample(&mut self) -> Vec<u8> {
            self.tick = self.tick.wrapping_add(1000);
            let s = Sample {
                tick: self.tick,
                counts: Counts::from_slice(&[100, -100, 0]).unwrap(),
                temperature_centi_c: None,
            };
            self.say(&Message::Sample(s))
        }
        fn ack(&mut self, (seq, c): (u32, Command), status: AckStatus) -> Vec<u8> {
            self.say(&Message::Ack(Ack {
                command_seq: seq,
                command: c.code(),
                status,
            }))
        }
    }

    fn feed(b: &mut Bridge, bytes: &[u8], now_s: f64) -> Got {
        let mut got = Got::default();
        b.receive(bytes, (now_s * 1e9) as i64, now_s, &mut |d| match d {
            Delivery::Board(_) => got.boards += 1,
            Delivery::Sample(s) => got.samples.push((s.seq, s.board_time_ns, s.lost_before)),
            Delivery::Notice(n) => got.notices.push(format!("{n:?}")),
        })
        .unwrap();
        got
    }

    /// Bridge and board through the handshake to streaming.
    fn streaming() -> (Bridge, Board) {
        let mut b = Bridge::new(None, None);
        let mut board = Board::new();
        b.begin(0.0);
        let sent = board.commands(&mut b);
        assert_eq!(sent.len(), 1);
        assert_eq!(sent[0].1, Command::RequestInfo);
        let info = board.say(&Board::info());
        let got = feed(&mut b, &info, 0.01);
        assert_eq!(got.boards, 1);
        assert_eq!(b.phase(), Phase::Start);
        let start = board.commands(&mut b);
        assert_eq!(start.len(), 1);
        assert_eq!(start[0].1, Command::Start);
        let ack = board.ack(start[0], AckStatus::Ok);
        feed(&mut b, &ack, 0.02);
        assert_eq!(b.phase(), Phase::Stream);
        (b, board)
    }

    #[test]
    fn the_handshake_asks_for_info_then_starts_and_samples_flow() {
        let (mut b, mut board) = streaming();
        let mut bytes = Vec::new();
        for _ in 0..10 {
            bytes.extend(board.sample());
        }
        let got = feed(&mut b, &bytes, 0.03);
        assert_eq!(got.samples.len(), 10);
        // Board time from the tick counter: 1 ms apart, from the first sample.
        assert_eq!(got.samples[0].1, 0);
        assert_eq!(got.samples[9].1, 9_000_000);
        assert_eq!(b.samples(), 10);
    }

    #[test]
    fn samples_before_board_info_are_kept_and_delivered_once_it_comes() {
        let mut b = Bridge::new(None, None);
        let mut board = Board::new();
        b.begin(0.0);
        board.commands(&mut b);
        let early: Vec<u8> = (0..5).flat_map(|_| board.sample()).collect();
        assert!(feed(&mut b, &early, 0.01).samples.is_empty());
        let got = feed(&mut b, &board.say(&Board::info()), 0.02);
        assert_eq!(got.samples.len(), 5);
    }

    #[test]
    fn unanswered_commands_are_retried_on_the_timer_then_given_up() {
        let mut b = Bridge::new(None, None);
        let mut board = Board::new();
        b.begin(0.0);
        assert_eq!(board.commands(&mut b).len(), 1);
        // Not yet due: nothing is sent.
        assert!(b.tick(RETRY_S / 2.0).is_none());
        assert!(board.commands(&mut b).is_empty());
        let mut t = 0.0;
        let mut sent = 1;
        loop {
            t += RETRY_S;
            if let Some(n) = b.tick(t) {
                assert!(matches!(n, Notice::NoAnswer("request-info")), "{n:?}");
                break;
            }
            sent += board.commands(&mut b).len();
        }
        assert_eq!(sent as u32, INFO_ATTEMPTS);
        assert_eq!(b.phase(), Phase::Done);
        assert!(b.board().is_none());
    }

    #[test]
    fn a_refused_start_is_told_and_an_ack_for_another_command_moves_nothing() {
        let mut b = Bridge::new(None, None);
        let mut board = Board::new();
        b.begin(0.0);
        board.commands(&mut b);
        feed(&mut b, &board.say(&Board::info()), 0.01);
        let start = board.commands(&mut b)[0];
        // An ack for a command never sent (another sequence number) is ignored.
        let stray = board.ack((start.0 + 7, Command::Start), AckStatus::Ok);
        feed(&mut b, &stray, 0.02);
        assert_eq!(b.phase(), Phase::Start);
        // An ack of the right sequence number but another command moves nothing either.
        let other = board.ack((start.0, Command::Stop), AckStatus::Ok);
        feed(&mut b, &other, 0.03);
        assert_eq!(b.phase(), Phase::Start);
        let got = feed(&mut b, &board.ack(start, AckStatus::Busy), 0.04);
        assert!(
            got.notices.iter().any(|n| n.contains("Nack(1, Busy)")),
            "{:?}",
            got.notices
        );
    }

    /// Issue 15, item 1: a busy start is asked again with backoff, then fails; a start the
    /// board cannot do fails at once; a start never answered, with no sample, fails; so
    /// does a stop never answered. Each failure names the refusal.
    #[test]
    fn a_refused_or_unanswered_start_or_stop_fails_the_run_naming_it() {
        let begun = || {
            let mut b = Bridge::new(None, None);
            let mut board = Board::new();
            b.begin(0.0);
            board.commands(&mut b);
            feed(&mut b, &board.say(&Board::info()), 0.01);
            (b, board)
        };
        // Busy four times, then busy again: five tries, then the run fails.
        let (mut b, mut board) = begun();
        let mut t = 0.02;
        let mut tries = 0;
        while b.phase() == Phase::Start {
            for c in board.commands(&mut b) {
                tries += 1;
                feed(&mut b, &board.ack(c, AckStatus::Busy), t);
            }
            t += 0.05;
            let _ = b.tick(t);
            assert!(t < 10.0, "never gave up");
        }
        assert_eq!((b.phase(), tries), (Phase::Done, 1 + BUSY_RETRIES));
        let f = b.failure().unwrap();
        assert!(
            f.contains("refused start: busy (5 tries over 3.0 s)"),
            "{f}"
        );
        assert!(t > 3.0, "backed off: {t} s");
        // Busy once, then it starts: streaming, no failure.
        let (mut b, mut board) = begun();
        let c = board.commands(&mut b)[0];
        feed(&mut b, &board.ack(c, AckStatus::Busy), 0.02);
        let _ = b.tick(0.3);
        let c = board.commands(&mut b)[0];
        feed(&mut b, &board.ack(c, AckStatus::Ok), 0.31);
        assert_eq!((b.phase(), b.failure()), (Phase::Stream, None));
        // A bad argument: at once.
        let (mut b, mut board) = begun();
        let c = board.commands(&mut b)[0];
        feed(&mut b, &board.ack(c, AckStatus::BadArgument), 0.02);
        assert_eq!(b.phase(), Phase::Done);
        assert!(b.failure().unwrap().contains("refused start: bad argument"));
        // Never answered, and no sample: fails after its tries.
        let (mut b, _) = begun();
        let mut t = 0.0;
        while b.phase() == Phase::Start {
            t += RETRY_S;
            let _ = b.tick(t);
        }
        assert_eq!(b.phase(), Phase::Done);
        assert!(
            b.failure().unwrap().contains("none of 5 start commands"),
            "{:?}",
            b.failure()
        );
        // A stop never answered.
        let (mut b, _) = streaming();
        b.finish(1.0);
        let mut t = 1.0;
        while b.phase() == Phase::Stop {
            t += STOP_RETRY_S;
            let _ = b.tick(t);
        }
        assert!(
            b.failure().unwrap().contains("none of 3 stop commands"),
            "{:?}",
            b.failure()
        );
    }

    #[test]
    fn a_set_rate_is_sent_before_start_and_board_info_asked_again() {
        let mut b = Bridge::new(None, Some(500));
        let mut board = Board::new();
        b.begin(0.0);
        board.commands(&mut b);
        feed(&mut b, &board.say(&Board::info()), 0.01);
        let set = board.commands(&mut b);
        assert_eq!(set[0].1, Command::SetRate { hz: 500 });
        feed(&mut b, &board.ack(set[0], AckStatus::Ok), 0.02);
        let next: Vec<Command> = board.commands(&mut b).into_iter().map(|c| c.1).collect();
        assert_eq!(next, vec![Command::Start, Command::RequestInfo]);
    }

    #[test]
    fn a_power_up_status_is_a_reset_the_handshake_runs_again_and_time_goes_on() {
        let (mut b, mut board) = streaming();
        let bytes: Vec<u8> = (0..3).flat_map(|_| board.sample()).collect();
        feed(&mut b, &bytes, 0.03);
        let status = board.say(&Message::Status(Status {
            level: Level::Info,
            code: crate::protocol::STATUS_POWER_UP,
            text: crate::protocol::bounded("power up"),
        }));
        let got = feed(&mut b, &status, 0.04);
        assert!(
            got.notices.iter().any(|n| n == "BoardReset"),
            "{:?}",
            got.notices
        );
        assert_eq!(b.board_resets(), 1);
        assert_eq!(b.phase(), Phase::Info);
        assert_eq!(board.commands(&mut b)[0].1, Command::RequestInfo);
        // The board starts again from tick 0: board time goes on, never back.
        board.tick = 0;
        let got = feed(&mut b, &board.sample(), 0.05);
        assert!(got.samples[0].1 > 2_000_000, "{:?}", got.samples);
    }

    #[test]
    fn a_stop_drains_samples_until_its_ack_and_retries_then_gives_up() {
        let (mut b, mut board) = streaming();
        b.finish(1.0);
        assert_eq!(b.phase(), Phase::Stop);
        let stop = board.commands(&mut b);
        assert_eq!(stop[0].1, Command::Stop);
        // Samples still in flight are delivered while the stop is pending.
        let got = feed(&mut b, &board.sample(), 1.01);
        assert_eq!(got.samples.len(), 1);
        feed(&mut b, &board.ack(stop[0], AckStatus::Ok), 1.02);
        assert_eq!(b.phase(), Phase::Done);

        // A board that never answers the stop: retried, then the bridge is done anyway.
        let (mut b, mut board) = streaming();
        b.finish(1.0);
        let mut t = 1.0;
        let mut stops = board.commands(&mut b).len();
        while b.phase() == Phase::Stop {
            t += STOP_RETRY_S;
            let _ = b.tick(t);
            stops += board.commands(&mut b).len();
        }
        assert_eq!(stops as u32, STOP_ATTEMPTS);
        assert!(t - 1.0 < 1.0, "given up on the stop {} s after it", t - 1.0);
        assert_eq!(b.phase(), Phase::Done);
    }

    /// Issue 14, item 4: a tick one step back holds the sample's time and is flagged; the
    /// host-time map is not moved 71 minutes ahead.
    #[test]
    fn a_tick_one_step_back_is_a_flagged_glitch_not_a_wrap() {
        let (mut b, mut board) = streaming();
        let mut bytes = board.sample();
        bytes.extend(board.sample());
        board.tick -= 1001;
        bytes.extend(board.sample());
        board.tick += 1001;
        bytes.extend(board.sample());
        let mut flags = Vec::new();
        let mut host = Vec::new();
        b.receive(&bytes, 30_000_000, 0.03, &mut |d| {
            if let Delivery::Sample(s) = d {
                flags.push((s.board_time_ns, s.tick_glitch));
                host.push(s.host_time_ns);
            }
        })
        .unwrap();
        assert_eq!(
            flags,
            [
                (0, false),
                (1_000_000, false),
                (1_000_000, true),
                (3_000_000, false)
            ]
        );
        assert_eq!(b.tick_glitches(), 1);
        assert!(
            host.iter().all(|&h| (h - 30_000_000).abs() < 10_000_000),
            "{host:?}"
        );
    }

    #[test]
    fn a_gap_in_sequence_numbers_is_flagged_on_the_next_sample() {
        let (mut b, mut board) = streaming();
        let mut bytes = board.sample();
        board.enc.skip();
        board.enc.skip();
        bytes.extend(board.sample());
        let got = feed(&mut b, &bytes, 0.03);
        assert_eq!(got.samples.len(), 2);
        assert_eq!(got.samples[1].2, 2, "{:?}", got.samples);
        assert_eq!(b.counters().frames_lost, 2);
    }
}
