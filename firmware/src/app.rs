//! The firmware's logic, hardware-free: protocol v1 (SPEC.md) over any [`Board`]. It numbers
//! every frame it sends, answers every command with an ack, streams samples at the configured
//! rate, counts the host's result frames and reports its counters in a status frame.

use core::fmt::Write;

use gyrobridge_protocol::{
    Ack, AckStatus, BoardInfo, ChannelInfo, Command, Counts, DecodeErrorKind, Encoder,
    FrameDecoder, Level, MAX_ENCODED, MAX_GYROS, Message, PayloadError, Polarity, Sample, Status,
    bounded,
};

use crate::board::Board;

/// Status code of the counters report (a board-defined code, SPEC.md 0x06).
pub const STATUS_COUNTERS: u16 = 0x0100;

/// Sampling instants the firmware may fall behind before it drops samples (numbered, so the
/// host counts them lost).
pub const MAX_BEHIND: u64 = 64;

/// What the firmware counted since power-up.
#[derive(Debug, Clone, Copy, Default)]
pub struct Counters {
    /// Sample frames sent.
    pub samples: u32,
    /// Result frames received whole (CRC good, payload valid).
    pub results: u32,
    /// Results whose gyro count was not this board's.
    pub results_bad_n: u32,
    /// Commands received (known or not).
    pub commands: u32,
    /// Samples numbered but never sent: the main loop fell more than [`MAX_BEHIND`] sampling
    /// instants behind (as an ADC FIFO overflows), so the host counts them lost.
    pub dropped: u32,
    /// Frames from the host the decoder dropped (CRC, framing, oversize).
    pub rx_errors: u32,
}

/// The firmware: the board, the protocol's encoder and decoder, and the streaming state.
pub struct Firmware<B: Board> {
    board: B,
    serial: &'static str,
    channels: heapless::Vec<ChannelInfo, MAX_GYROS>,
    rate_hz: u32,
    streaming: bool,
    /// Tick of sample 0 of the current rate, and samples scheduled since.
    clock_start: u64,
    scheduled: u64,
    enc: Encoder,
    dec: FrameDecoder,
    counters: Counters,
    out: heapless::Vec<u8, { MAX_ENCODED + 1 }>,
}

impl<B: Board> Firmware<B> {
    /// Firmware for `board` with the factory calibration `channels` (one per gyro), sampling
    /// at `rate_hz` once started.
    pub fn new(board: B, serial: &'static str, channels: &[ChannelInfo], rate_hz: u32) -> Self {
        let mut fw = Firmware {
            board,
            serial,
            channels: heapless::Vec::from_slice(channels).expect("at most MAX_GYROS channels"),
            rate_hz,
            streaming: false,
            clock_start: 0,
            scheduled: 0,
            enc: Encoder::new(),
            dec: FrameDecoder::new(),
            counters: Counters::default(),
            out: heapless::Vec::new(),
        };
        // A host that is already listening restarts its time mapping and handshake.
        fw.status(
            gyrobridge_protocol::STATUS_POWER_UP,
            format_args!("power-up"),
        );
        fw
    }

    /// The main loop.
    pub fn run(mut self) -> ! {
        loop {
            self.poll();
            self.board.idle();
        }
    }

    /// One pass of the main loop: every byte the UART holds, then the samples due.
    pub fn poll(&mut self) {
        while let Some(b) = self.board.uart_read() {
            self.byte(b);
        }
        if !self.streaming {
            return;
        }
        let now = self.board.now_ticks();
        let mut behind = 0;
        while self.due() <= now {
            behind += 1;
            let tick = self.due();
            self.scheduled += 1;
            if self.next_due_behind(now) > MAX_BEHIND {
                self.enc.skip();
                self.counters.dropped += 1;
            } else {
                self.sample(tick);
            }
            if behind >= MAX_BEHIND {
                break; // the UART gets its turn
            }
        }
    }

    /// The tick of the next sampling instant.
    fn due(&self) -> u64 {
        self.clock_start + self.scheduled * u64::from(B::TICK_RATE_HZ) / u64::from(self.rate_hz)
    }

    /// Sampling instants between the next one and `now`.
    fn next_due_behind(&self, now: u64) -> u64 {
        let due = self.due();
        if now < due {
            return 0;
        }
        (now - due) * u64::from(self.rate_hz) / u64::from(B::TICK_RATE_HZ)
    }

    /// The sample clock (re)started: sample 0 one period from now.
    fn restart_clock(&mut self) {
        let now = self.board.now_ticks();
        self.clock_start = now + u64::from(B::TICK_RATE_HZ) / u64::from(self.rate_hz);
        self.scheduled = 0;
    }

    fn byte(&mut self, b: u8) {
        let msg = match self.dec.feed(b) {
            None => return,
            Some(Ok(frame)) => Ok((frame.seq, frame.message.clone())),
            Some(Err(e)) => Err(e),
        };
        match msg {
            Ok((seq, Message::Command(c))) => self.command(seq, c),
            Ok((_, Message::Result(r))) => {
                self.counters.results = self.counters.results.wrapping_add(1);
                if r.gyros.len() != self.channels.len() {
                    self.counters.results_bad_n += 1;
                }
            }
            Ok(_) => {} // board-to-host types from a host: nothing to do
            Err(e) => match e.kind {
                DecodeErrorKind::Payload {
                    seq,
                    error: PayloadError::UnknownCommand { code },
                    ..
                } => {
                    self.counters.commands += 1;
                    self.ack(seq, code, AckStatus::UnknownCommand);
                }
                _ => self.counters.rx_errors += 1,
            },
        }
    }

    fn command(&mut self, seq: u32, c: Command) {
        self.counters.commands += 1;
        match c {
            Command::RequestInfo => {
                self.ack(seq, c.code(), AckStatus::Ok);
                self.board_info();
            }
            Command::Start => {
                self.ack(seq, c.code(), AckStatus::Ok);
                if !self.streaming {
                    self.restart_clock();
                }
                self.streaming = true;
                self.report();
            }
            Command::Stop => {
                self.streaming = false;
                self.ack(seq, c.code(), AckStatus::Ok);
            }
            Command::SetRate { hz } => {
                if hz == 0 || hz > B::MAX_SAMPLE_RATE_HZ {
                    self.ack(seq, c.code(), AckStatus::BadArgument);
                    return;
                }
                self.rate_hz = hz;
                if self.streaming {
                    self.restart_clock();
                }
                self.ack(seq, c.code(), AckStatus::Ok);
            }
        }
    }

    fn sample(&mut self, tick: u64) {
        let mut counts = [0i32; MAX_GYROS];
        let n = self.channels.len();
        self.board.read_adc(tick, &mut counts[..n]);
        let s = Sample {
            tick: tick as u32, // the wire's counter wraps at 2^32

            counts: Counts::from_slice(&counts[..n]).expect("n <= MAX_GYROS"),
            temperature_centi_c: self.board.temperature_centi_c(),
        };
        self.send(&Message::Sample(s));
        self.counters.samples = self.counters.samples.wrapping_add(1);
    }

    fn board_info(&mut self) {
        let info = BoardInfo {
            serial: bounded(self.serial),
            firmware: [0, 2, 0],
            sample_rate_hz: self.rate_hz,
            tick_rate_hz: B::TICK_RATE_HZ,
            adc_bits: B::ADC_BITS,
            polarity: Polarity::Unipolar,
            has_temperature: self.board.temperature_centi_c().is_some(),
            vref_v: B::VREF_V,
            channels: self.channels.clone(),
        };
        self.send(&Message::BoardInfo(info));
    }

    /// The counters as a status frame (code [`STATUS_COUNTERS`]), sent after each start's ack.
    fn report(&mut self) {
        let c = self.counters;
        let d = *self.dec.counters();
        self.status(
            STATUS_COUNTERS,
            format_args!(
                "results={} bad_n={} rx_err={} crc={} samples={} dropped={}",
                c.results, c.results_bad_n, c.rx_errors, d.crc_errors, c.samples, c.dropped
            ),
        );
    }

    fn status(&mut self, code: u16, text: core::fmt::Arguments) {
        let mut t = heapless::String::new();
        let _ = t.write_fmt(text); // cut at 64 bytes
        self.send(&Message::Status(Status {
            level: Level::Info,
            code,
            text: t,
        }));
    }

    fn ack(&mut self, command_seq: u32, command: u8, status: AckStatus) {
        self.send(&Message::Ack(Ack {
            command_seq,
            command,
            status,
        }));
    }

    fn send(&mut self, msg: &Message) {
        self.out.clear();
        self.enc.encode(msg, &mut self.out);
        self.board.uart_write(&self.out);
    }
}
