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
    /// A gyro was isolated as failing, or taken back.
    Isolation(crate::estimate::IsolationEvent),
}

/// Retry period for commands, s.
pub const RETRY_S: f64 = 0.3;
/// Attempts before giving up on board info.
pub const INFO_ATTEMPTS: u32 = 10;
/// Attempts for start and stop.
pub const CMD_ATTEMPTS: u32 = 5;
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
    set_rate_hz: Option<u32>,
    /// The codec's `seq_resets` already handled.
    resets_seen: u64,
    /// Board resets handled.
    board_resets: u64,
    /// The next sample's tick starts the counter again (after a reset).
    reanchor: bool,
    /// Board time and receive time of the last sample delivered in order, ns.
    last_times_ns: Option<(u64, i64)>,
    /// Frames found missing before other frames since the last sample (a gap seen at the
    /// handshake after a reconnection): flagged on the next sample.
    lost_pending: u32,
}

impl Bridge {
    /// A bridge that will override the board's description with `board_file`, and ask for
    /// `set_rate_hz` before starting when given.
    pub fn new(board_file: Option<BoardFile>, set_rate_hz: Option<u32>) -> Bridge {
        Bridge::with_codec(Box::new(UartCodec::new()), board_file, set_rate_hz)
    }

    /// The same over another link framing (SLCAN: [`crate::protocol::codec::SlcanHost`]).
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
            channel_mismatch: 0,
            set_rate_hz,
            resets_seen: 0,
            board_resets: 0,
            reanchor: false,
            last_times_ns: None,
            lost_pending: 0,
        }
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

    /// CAN frames received (`false`) and sent (`true`) since the last call (CAN links
    /// only), for raw captures.
    pub fn take_can_log(&mut self) -> Vec<(bool, crate::protocol::can::CanFrame)> {
        self.codec.take_can_log()
    }

    /// Samples delivered so far.
    pub fn samples(&self) -> u64 {
        self.samples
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

    fn command(&mut self, c: Command, now_s: f64) {
        let seq = self.codec.encode(&Message::Command(c), &mut self.out);
        self.pending_cmd.push(seq);
        self.retry_at_s = now_s + RETRY_S;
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
            Phase::Stop => (Command::Stop, CMD_ATTEMPTS, "stop"),
            _ => return None,
        };
        if self.attempts >= max {
            let was = self.phase;
            self.phase = match was {
                // Streaming may work even if the ack was lost: go on, but say so.
                Phase::Start => Phase::Stream,
                _ => Phase::Done,
            };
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
        self.cal = Some(Calibration::new(&board));
        if self.board.as_ref().map(|b| b.tick_rate_hz) != Some(board.tick_rate_hz) {
            self.ticks = TickUnwrapper::new(board.tick_rate_hz);
        }
        self.board = Some(board);
        Ok(())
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
                let rx = match self.codec.event_rx_ns() {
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
                self.set_board(&info)?;
                emit(Delivery::Notice(&Notice::Board));
                emit(Delivery::Board(self.board.as_ref().expect("just set")));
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
        if !self.pending_cmd.contains(&a.command_seq) {
            return;
        }
        if a.status != AckStatus::Ok {
            emit(Delivery::Notice(&Notice::Nack(a.command, a.status)));
        }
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
        self.clock = HostClock::new();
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
            self.clock.observe(t, rx_ns);
            self.last_times_ns = Some((t, rx_ns));
            t
        };
        // The rate buffer is lent to the output and taken back: no allocation per sample.
        let mut rates_dps = std::mem::take(&mut self.rates_buf);
        rates_dps.resize(cal.len(), 0.0);
        cal.rates_dps(s.counts.as_slice(), &mut rates_dps);
        self.samples += 1;
        let out = CalibratedSample {
            seq,
            board_time_ns,
            host_time_ns: self.clock.host_ns(board_time_ns).unwrap_or(rx_ns),
            rx_time_ns: rx_ns,
            rates_dps,
            counts: s.counts,
            temperature_c: s.temperature_centi_c.map(|t| f64::from(t) / 100.0),
            estimate: None,
            lost_before: status.lost_before() + std::mem::take(&mut self.lost_pending),
            late,
        };
        emit(Delivery::Sample(&out));
        self.rates_buf = out.rates_dps;
    }
}
