//! One interface over the link framings, so that the bridge and the simulated board run the
//! same logic over a UART, an SLCAN adapter or (through SLCAN text) SocketCAN.
//!
//! - [`UartCodec`]: COBS frames (sections 2-6).
//! - [`SlcanHost`]: the host side of an SLCAN adapter: it opens the channel at a bitrate,
//!   then reads the board's CAN frames out of the adapter's text (sections 7-8).
//! - [`SlcanAdapter`]: the adapter side with the board behind it (the simulator): it answers
//!   the host's SLCAN commands and carries the board's frames as text while the channel is
//!   open.

use super::can::{CanDecoder, CanEncoder, CanFrame, ResultPart};
use super::decoder::{DecodeError, DecodeErrorKind, Event, EventRef, Frame};
use super::slcan::{self, Line, SlcanParser};
use super::{Decoder, Encoder, LinkCounters, Message, ResultMsg};

/// A link framing, either end.
pub trait Codec: Send {
    /// Bytes received from the link.
    fn push(&mut self, bytes: &[u8]);
    /// The next event, or `None` when more bytes are needed.
    fn poll_ref(&mut self) -> Option<EventRef<'_>>;
    /// Appends the wire bytes of `msg` to `out`; returns the sequence number it carries.
    fn encode(&mut self, msg: &Message, out: &mut Vec<u8>) -> u32;
    /// Numbers `msg` without sending it (a frame dropped before the wire); returns its
    /// sequence number.
    fn skip(&mut self, msg: &Message) -> u32;
    /// What was counted on the receive side.
    fn counters(&self) -> &LinkCounters;
    /// Bytes the link layer itself needs sent (SLCAN set-up, or the adapter's replies).
    fn link_output(&mut self, _out: &mut Vec<u8>) {}
    /// Wire bytes of one sample of `n` channels.
    fn sample_wire_bytes(&self, n: usize, temperature: bool) -> usize;
    /// Receive time (UNIX ns) of the event [`poll_ref`](Codec::poll_ref) last returned, when
    /// the link knows it better than the caller (SocketCAN's kernel timestamps: for a sample,
    /// the time its sync frame arrived).
    fn event_rx_ns(&self) -> Option<i64> {
        None
    }
    /// What the sequence number of the last sample (UART: of the last frame) said: in order,
    /// after a gap, late, or a restart of the board.
    fn seq_status(&self) -> super::seq::SeqStatus {
        super::seq::SeqStatus::InOrder
    }
    /// The sender's numbering starts again (a board reset: the next frame is sequence 0).
    fn restart_sequence(&mut self) {}
    /// Appends a CAN controller error frame of `class` (linux/can/error.h bits: bus-off
    /// 0x40, restarted 0x100) to `out`; false where the link has no such thing (a UART).
    fn bus_error(&mut self, _class: u32, _out: &mut Vec<u8>) -> bool {
        false
    }
    /// CAN frames seen since the last call, received (`false`) or sent (`true`), in order;
    /// empty on a UART. For raw captures.
    fn take_can_log(&mut self) -> Vec<(bool, CanFrame)> {
        Vec::new()
    }
}

/// The UART framing: COBS, CRC-16, sequence numbers per frame.
#[derive(Default)]
pub struct UartCodec {
    dec: Decoder,
    enc: Encoder,
}

impl UartCodec {
    /// A fresh codec (sequence 0, stream offset 0).
    pub fn new() -> UartCodec {
        UartCodec::default()
    }
}

impl Codec for UartCodec {
    fn push(&mut self, bytes: &[u8]) {
        self.dec.push(bytes);
    }
    fn poll_ref(&mut self) -> Option<EventRef<'_>> {
        self.dec.poll_ref()
    }
    fn encode(&mut self, msg: &Message, out: &mut Vec<u8>) -> u32 {
        self.enc.encode(msg, out)
    }
    fn restart_sequence(&mut self) {
        self.enc = Encoder::new();
    }
    fn skip(&mut self, _msg: &Message) -> u32 {
        self.enc.skip()
    }
    fn counters(&self) -> &LinkCounters {
        self.dec.counters()
    }
    fn seq_status(&self) -> super::seq::SeqStatus {
        self.dec.seq_status()
    }
    fn sample_wire_bytes(&self, n: usize, temperature: bool) -> usize {
        // Header 6, payload 6 + 3 N (+ 2), CRC 2, COBS 1 (N <= 32), delimiter 1.
        16 + 3 * n + if temperature { 2 } else { 0 }
    }
}

/// Bytes of one standard SLCAN data line with 8 data bytes: `t` + 3 + 1 + 16 + `\r`.
const SLCAN_LINE_8: usize = 22;

/// The receive half shared by both SLCAN ends.
struct SlcanRx {
    parser: SlcanParser,
    can: CanDecoder,
    slot: Frame,
    counters: LinkCounters,
    /// Bytes received and malformed lines: the SLCAN layer's own counts.
    bytes: u64,
    bad_lines: u64,
    /// Error frames, bus-offs, restarts.
    bus: (u64, u64, u64),
    log: Vec<(bool, CanFrame)>,
    log_on: bool,
    /// Kernel receive time of the current sample's sync frame, and of the last event.
    sync_ns: Option<i64>,
    event_ns: Option<i64>,
}

impl SlcanRx {
    fn new(base: u16) -> SlcanRx {
        SlcanRx {
            parser: SlcanParser::new(),
            can: CanDecoder::new(base),
            slot: Frame {
                seq: 0,
                message: Message::Sample(super::Sample::EMPTY),
            },
            counters: LinkCounters::default(),
            bytes: 0,
            bad_lines: 0,
            bus: (0, 0, 0),
            log: Vec::new(),
            log_on: false,
            sync_ns: None,
            event_ns: None,
        }
    }

    /// The CAN decoder's counts, with the SLCAN layer's bytes and malformed lines
    /// (`framing_errors`, `resyncs`).
    fn sync_counters(&mut self, bytes: u64) {
        self.bytes += bytes;
        self.counters = *self.can.counters();
        self.counters.bytes = self.bytes;
        self.counters.framing_errors += self.bad_lines;
        self.counters.resyncs += self.bad_lines;
        (
            self.counters.bus_errors,
            self.counters.bus_off,
            self.counters.bus_restarts,
        ) = self.bus;
    }

    fn bus_error(&mut self, class: u32, offset: u64) -> DecodeError {
        self.bus.0 += 1;
        self.bus.1 += u64::from(class & slcan::CAN_ERR_BUSOFF != 0);
        self.bus.2 += u64::from(class & slcan::CAN_ERR_RESTARTED != 0);
        self.sync_counters(0);
        DecodeError {
            offset,
            len: 0,
            kind: DecodeErrorKind::Bus { class },
        }
    }

    fn line_error(&mut self, e: slcan::SlcanError) -> DecodeError {
        self.bad_lines += 1;
        self.sync_counters(0);
        DecodeError {
            offset: e.offset,
            len: e.line.len(),
            kind: DecodeErrorKind::Line { reason: e.reason },
        }
    }

    /// A received CAN frame (with its kernel receive time, if known) through the CAN decoder.
    fn frame(&mut self, f: &CanFrame, time_ns: Option<i64>) -> Option<Result<(), DecodeError>> {
        if self.log_on {
            self.log.push((false, *f));
        }
        if f.id == u32::from(self.can.base()) + u32::from(super::can::offset::SYNC) {
            self.sync_ns = time_ns;
        }
        self.event_ns = time_ns;
        let ev = self.can.push(f);
        self.sync_counters(0);
        match ev? {
            Event::Frame(fr) => {
                if matches!(fr.message, Message::Sample(_)) {
                    self.event_ns = self.sync_ns.or(time_ns);
                }
                self.slot = fr;
                Some(Ok(()))
            }
            Event::Error(mut e) => {
                e.offset = self.parser.last_offset;
                Some(Err(e))
            }
        }
    }
}

/// The host side of an SLCAN adapter.
pub struct SlcanHost {
    rx: SlcanRx,
    enc: CanEncoder,
    setup: Option<Vec<u8>>,
    frames: Vec<CanFrame>,
    /// `\a` answers from the adapter (a refused command or frame).
    pub refusals: u64,
}

impl SlcanHost {
    /// A host that opens the adapter at `bitrate_index` (`S0` .. `S8`; `None`: no set-up, for
    /// the SocketCAN transport's text) and talks to the board on base identifier `base`;
    /// `log` keeps every CAN frame for [`Codec::take_can_log`].
    pub fn new(base: u16, bitrate_index: Option<u8>, log: bool) -> SlcanHost {
        let mut rx = SlcanRx::new(base);
        rx.log_on = log;
        SlcanHost {
            rx,
            enc: CanEncoder::new(base),
            // Close first (the adapter may be open from an earlier session), set the
            // bitrate, open.
            setup: bitrate_index.map(|i| format!("C\rS{}\rO\r", i.min(8)).into_bytes()),
            frames: Vec::new(),
            refusals: 0,
        }
    }
}

impl Codec for SlcanHost {
    fn push(&mut self, bytes: &[u8]) {
        self.rx.parser.push(bytes);
        self.rx.sync_counters(bytes.len() as u64);
    }

    fn poll_ref(&mut self) -> Option<EventRef<'_>> {
        loop {
            match self.rx.parser.poll()? {
                Err(e) => return Some(EventRef::Error(self.rx.line_error(e))),
                Ok(Line::Frame { frame, time_ns, .. }) => match self.rx.frame(&frame, time_ns) {
                    None => continue,
                    Some(Ok(())) => return Some(EventRef::Frame(&self.rx.slot)),
                    Some(Err(e)) => return Some(EventRef::Error(e)),
                },
                Ok(Line::Bell) => self.refusals += 1,
                Ok(Line::ErrorFrame { class, .. }) => {
                    let offset = self.rx.parser.last_offset;
                    return Some(EventRef::Error(self.rx.bus_error(class, offset)));
                }
                // `\r` and `z` acknowledge our set-up and frames.
                Ok(_) => {}
            }
        }
    }

    fn encode(&mut self, msg: &Message, out: &mut Vec<u8>) -> u32 {
        self.frames.clear();
        let seq = self.enc.encode(msg, &mut self.frames);
        for f in &self.frames {
            slcan::write_frame(f, None, out);
            if self.rx.log_on {
                self.rx.log.push((true, *f));
            }
        }
        seq
    }

    fn skip(&mut self, msg: &Message) -> u32 {
        self.enc.skip(msg)
    }

    fn counters(&self) -> &LinkCounters {
        &self.rx.counters
    }
    fn seq_status(&self) -> super::seq::SeqStatus {
        // Only samples carry tracked sequence numbers on CAN.
        match self.rx.slot.message {
            Message::Sample(_) => self.rx.can.seq_status(),
            _ => super::seq::SeqStatus::InOrder,
        }
    }

    fn link_output(&mut self, out: &mut Vec<u8>) {
        if let Some(s) = self.setup.take() {
            out.extend_from_slice(&s);
        }
    }

    fn sample_wire_bytes(&self, n: usize, temperature: bool) -> usize {
        CanEncoder::sample_frames(n, temperature) * SLCAN_LINE_8
    }

    fn take_can_log(&mut self) -> Vec<(bool, CanFrame)> {
        std::mem::take(&mut self.rx.log)
    }

    fn event_rx_ns(&self) -> Option<i64> {
        self.rx.event_ns
    }
}

/// The adapter side of SLCAN with a board behind it (for the simulator).
pub struct SlcanAdapter {
    rx: SlcanRx,
    enc: CanEncoder,
    open: bool,
    timestamps: bool,
    t0: std::time::Instant,
    replies: Vec<u8>,
    frames: Vec<CanFrame>,
    /// Bitrate index the host chose (`S0` .. `S8`), if any.
    pub bitrate_index: Option<u8>,
}

impl SlcanAdapter {
    /// An adapter already open (no host set-up expected): the board side of the SocketCAN
    /// transport's text.
    pub fn open(base: u16) -> SlcanAdapter {
        let mut a = SlcanAdapter::new(base);
        a.open = true;
        a
    }

    /// A closed adapter; the board behind it uses base identifier `base`.
    pub fn new(base: u16) -> SlcanAdapter {
        SlcanAdapter {
            rx: SlcanRx::new(base),
            enc: CanEncoder::new(base),
            open: false,
            timestamps: false,
            t0: std::time::Instant::now(),
            replies: Vec::new(),
            frames: Vec::new(),
            bitrate_index: None,
        }
    }

    fn result(&mut self, f: &CanFrame) -> Option<ResultMsg> {
        let part = self.rx.can.result_part(f)?;
        // The rate frame stands for the whole result (its other frames follow it).
        match part.part {
            ResultPart::Rate(r) => Some(ResultMsg {
                sample_seq: u32::from(part.seq16),
                fused_rate_dps: r as f32,
                fused_sigma_dps: 0.0,
                gyros: Vec::new(),
            }),
            _ => None,
        }
    }
}

impl Codec for SlcanAdapter {
    fn push(&mut self, bytes: &[u8]) {
        self.rx.parser.push(bytes);
        self.rx.sync_counters(bytes.len() as u64);
    }

    fn poll_ref(&mut self) -> Option<EventRef<'_>> {
        loop {
            let line = match self.rx.parser.poll()? {
                Ok(l) => l,
                Err(e) => {
                    self.replies.push(0x07);
                    return Some(EventRef::Error(self.rx.line_error(e)));
                }
            };
            match line {
                Line::Open if !self.open => {
                    self.open = true;
                    self.replies.push(b'\r');
                }
                Line::Close => {
                    self.open = false;
                    self.replies.push(b'\r');
                }
                Line::Bitrate(i) if !self.open => {
                    self.bitrate_index = Some(i);
                    self.replies.push(b'\r');
                }
                Line::Timestamps(on) if !self.open => {
                    self.timestamps = on;
                    self.replies.push(b'\r');
                }
                Line::Version => self.replies.extend_from_slice(b"V1013\r"),
                Line::SerialNumber => self.replies.extend_from_slice(b"NGB01\r"),
                Line::StatusFlags => self.replies.extend_from_slice(b"F00\r"),
                Line::Frame { frame, .. } if self.open => {
                    self.replies
                        .extend_from_slice(if frame.extended { b"Z\r" } else { b"z\r" });
                    if let Some(r) = self.result(&frame) {
                        self.rx.slot = Frame {
                            seq: r.sample_seq,
                            message: Message::Result(r),
                        };
                        return Some(EventRef::Frame(&self.rx.slot));
                    }
                    match self.rx.frame(&frame, None) {
                        None => {}
                        Some(Ok(())) => return Some(EventRef::Frame(&self.rx.slot)),
                        Some(Err(e)) => return Some(EventRef::Error(e)),
                    }
                }
                Line::Ok | Line::Bell | Line::TxAck => {}
                // Opening twice, changing the bitrate while open, or sending while closed.
                _ => self.replies.push(0x07),
            }
        }
    }

    fn encode(&mut self, msg: &Message, out: &mut Vec<u8>) -> u32 {
        self.frames.clear();
        let seq = self.enc.encode(msg, &mut self.frames);
        if self.open {
            let ts = self
                .timestamps
                .then(|| (self.t0.elapsed().as_millis() % 60_000) as u16);
            for f in &self.frames {
                slcan::write_frame(f, ts, out);
            }
        }
        seq
    }

    fn restart_sequence(&mut self) {
        self.enc = CanEncoder::new(self.enc.base());
    }

    fn bus_error(&mut self, class: u32, out: &mut Vec<u8>) -> bool {
        if self.open {
            slcan::write_error_frame(class, &[0; 8], out);
        }
        true
    }

    fn skip(&mut self, msg: &Message) -> u32 {
        self.enc.skip(msg)
    }

    fn counters(&self) -> &LinkCounters {
        &self.rx.counters
    }

    fn link_output(&mut self, out: &mut Vec<u8>) {
        out.append(&mut self.replies);
    }

    fn sample_wire_bytes(&self, n: usize, temperature: bool) -> usize {
        CanEncoder::sample_frames(n, temperature)
            * (SLCAN_LINE_8 + 4 * usize::from(self.timestamps))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::{Command, Counts, Sample};

    #[test]
    fn host_and_adapter_talk_through_slcan_text() {
        let mut host = SlcanHost::new(0x100, Some(8), true);
        let mut adapter = SlcanAdapter::new(0x100);
        let mut wire = Vec::new();
        host.link_output(&mut wire);
        host.encode(&Message::Command(Command::Start), &mut wire);
        adapter.push(&wire);
        let mut got = Vec::new();
        while let Some(ev) = adapter.poll_ref() {
            got.push(ev.to_event());
        }
        assert_eq!(adapter.bitrate_index, Some(8));
        assert!(matches!(
            &got[..],
            [Event::Frame(Frame {
                message: Message::Command(Command::Start),
                ..
            })]
        ));
        let mut back = Vec::new();
        adapter.link_output(&mut back);
        assert_eq!(back, b"\r\r\rz\r");
        let s = Sample {
            tick: 42,
            counts: Counts::from_slice(&[1, 2, 3]).unwrap(),
            temperature_centi_c: None,
        };
        adapter.encode(&Message::Sample(s), &mut back);
        host.push(&back);
        let mut got = Vec::new();
        while let Some(ev) = host.poll_ref() {
            got.push(ev.to_event());
        }
        assert_eq!(
            got,
            [Event::Frame(Frame {
                seq: 0,
                message: Message::Sample(s)
            })]
        );
        assert_eq!(host.counters().frames, 1);
        // Sent: the command; received: sync and two data frames.
        let log = host.take_can_log();
        assert_eq!(log.iter().filter(|(tx, _)| *tx).count(), 1);
        assert_eq!(log.iter().filter(|(tx, _)| !*tx).count(), 3);
    }

    #[test]
    fn a_closed_adapter_refuses_frames_and_sends_nothing() {
        let mut adapter = SlcanAdapter::new(0x100);
        adapter.push(b"t10080000000000000000\r");
        assert!(adapter.poll_ref().is_none());
        let mut back = Vec::new();
        adapter.link_output(&mut back);
        assert_eq!(back, b"\x07");
        let s = Sample {
            tick: 1,
            counts: Counts::from_slice(&[1]).unwrap(),
            temperature_centi_c: None,
        };
        adapter.encode(&Message::Sample(s), &mut back);
        assert_eq!(back, b"\x07");
    }
}
