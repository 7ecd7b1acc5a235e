//! One interface over the link framings, so that the bridge and the simulated board run the
//! same logic over a UART, an SLCAN adapter or a SocketCAN interface.
//!
//! - [`UartCodec`]: COBS frames (sections 2-6).
//! - [`CanHost`]: the host side of a CAN link (sections 7-8): an SLCAN adapter (it opens the
//!   channel at a bitrate, then reads the board's CAN frames out of the adapter's text), or a
//!   SocketCAN interface (the kernel's frames, with their receive times, as [`kframe`]
//!   records: no text).
//! - [`SlcanAdapter`] and [`CanBoard`]: the board's side (the simulator): an SLCAN adapter
//!   answering the host's commands with the board behind it, or the board on SocketCAN.
//!
//! [`kframe`]: super::kframe

use super::can::{CanDecoder, CanEncoder, CanFrame, ResultPart};
use super::decoder::{DecodeError, DecodeErrorKind, Event, EventRef, Frame};
use super::kframe::{self, KernelFrame, RecordReader};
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
    /// The CAN bus bitrate the frames go out at, bit/s, where the link has one to pace by
    /// (an SLCAN adapter opened at `Sn`, a simulated bus); `None`: no bus timing (UART, vcan).
    fn bus_bitrate_bps(&self) -> Option<u32> {
        None
    }
    /// Bus bits, stuffing counted ([`super::can::frame_bits`]), of the frames the last
    /// `encode` made (CAN links; 0 otherwise).
    fn last_bus_bits(&self) -> u32 {
        0
    }
    /// Bus bits of the frames received from the other side since the last call (CAN links;
    /// 0 otherwise): they took the same bus.
    fn take_rx_bus_bits(&mut self) -> u64 {
        0
    }
    /// What the sequence number of the last sample (UART: of the last frame) said: in order,
    /// after a gap, late, or a restart of the board.
    fn seq_status(&self) -> super::seq::SeqStatus {
        super::seq::SeqStatus::InOrder
    }
    /// The sender's numbering starts again (a board reset: the next frame is sequence 0).
    fn restart_sequence(&mut self) {}
    /// The CAN side of a CAN framing; `None` on a UART.
    fn can(&mut self) -> Option<&mut dyn CanCodec> {
        None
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

/// The CAN side of a CAN framing: what only a CAN link has.
pub trait CanCodec {
    /// Receive time (UNIX ns) of the event [`Codec::poll_ref`] last returned, when the link
    /// knows it better than the caller (SocketCAN's kernel timestamps: for a sample, the time
    /// its sync frame arrived).
    fn event_rx_ns(&self) -> Option<i64>;
    /// CAN frames seen since the last call, in order (kept only when asked for at
    /// construction). For raw captures.
    fn take_can_log(&mut self) -> Vec<CanLogEntry>;
    /// Appends a CAN controller error frame of `class` (linux/can/error.h bits: bus-off
    /// 0x40, restarted 0x100) to `out` (the simulated board's injected faults); false where
    /// the end cannot send one.
    fn bus_error(&mut self, _class: u32, _out: &mut Vec<u8>) -> bool {
        false
    }
}

/// A CAN frame seen on the link.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CanLogEntry {
    /// Sent by us (`true`) or received.
    pub sent: bool,
    /// The frame.
    pub frame: CanFrame,
    /// Kernel receive time, ns since the UNIX epoch (SocketCAN; `None` elsewhere).
    pub t_ns: Option<i64>,
}

/// The receive half shared by every CAN end: the CAN decoder and the counts around it.
struct CanRx {
    can: CanDecoder,
    slot: Frame,
    counters: LinkCounters,
    /// Bytes received and malformed lines or records: the byte layer's own counts.
    bytes: u64,
    bad_units: u64,
    /// Error frames, bus-offs, restarts.
    bus: (u64, u64, u64),
    log: Vec<CanLogEntry>,
    log_on: bool,
    /// Kernel receive time of the current sample's sync frame, and of the last event.
    sync_ns: Option<i64>,
    event_ns: Option<i64>,
}

impl CanRx {
    fn new(base: u16, log_on: bool) -> CanRx {
        CanRx {
            can: CanDecoder::new(base),
            slot: Frame {
                seq: 0,
                message: Message::Sample(super::Sample::EMPTY),
            },
            counters: LinkCounters::default(),
            bytes: 0,
            bad_units: 0,
            bus: (0, 0, 0),
            log: Vec::new(),
            log_on,
            sync_ns: None,
            event_ns: None,
        }
    }

    /// The CAN decoder's counts, with the byte layer's bytes and malformed units
    /// (`framing_errors`, `resyncs`).
    fn sync_counters(&mut self, bytes: u64) {
        self.bytes += bytes;
        self.counters = *self.can.counters();
        self.counters.bytes = self.bytes;
        self.counters.framing_errors += self.bad_units;
        self.counters.resyncs += self.bad_units;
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

    /// A malformed SLCAN line or kernel frame record at `offset`, `len` bytes.
    fn bad_unit(&mut self, offset: u64, len: usize, kind: DecodeErrorKind) -> DecodeError {
        self.bad_units += 1;
        self.sync_counters(0);
        DecodeError { offset, len, kind }
    }

    /// A received CAN frame (with its kernel receive time, if known, from stream offset
    /// `offset`) through the CAN decoder.
    fn frame(
        &mut self,
        f: &CanFrame,
        time_ns: Option<i64>,
        offset: u64,
    ) -> Option<Result<(), DecodeError>> {
        if self.log_on {
            self.log.push(CanLogEntry {
                sent: false,
                frame: *f,
                t_ns: time_ns,
            });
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
                e.offset = offset;
                Some(Err(e))
            }
        }
    }

    fn seq_status(&self) -> super::seq::SeqStatus {
        // Only samples carry tracked sequence numbers on CAN.
        match self.slot.message {
            Message::Sample(_) => self.can.seq_status(),
            _ => super::seq::SeqStatus::InOrder,
        }
    }
}

/// How a host's CAN frames cross its byte stream.
enum Wire {
    /// SLCAN text: an adapter on a serial line.
    Slcan(SlcanParser),
    /// The kernel's frames, as the SocketCAN transport passes them ([`kframe`] records).
    Kernel(RecordReader),
}

/// The host side of a CAN link: an SLCAN adapter, or a SocketCAN interface.
pub struct CanHost {
    rx: CanRx,
    wire: Wire,
    enc: CanEncoder,
    setup: Option<Vec<u8>>,
    frames: Vec<CanFrame>,
    /// `\a` answers from an SLCAN adapter (a refused command or frame).
    pub refusals: u64,
}

impl CanHost {
    /// A host that opens an SLCAN adapter at `bitrate_index` (`S0` .. `S8`; `None`: no
    /// set-up, to read SLCAN text recorded without it) and talks to the board on base
    /// identifier `base`; `log` keeps every CAN frame for [`CanCodec::take_can_log`].
    pub fn slcan(base: u16, bitrate_index: Option<u8>, log: bool) -> CanHost {
        CanHost {
            rx: CanRx::new(base, log),
            wire: Wire::Slcan(SlcanParser::new()),
            enc: CanEncoder::new(base),
            // Close first (the adapter may be open from an earlier session), set the
            // bitrate, open.
            setup: bitrate_index.map(|i| format!("C\rS{}\rO\r", i.min(8)).into_bytes()),
            frames: Vec::new(),
            refusals: 0,
        }
    }

    /// A host on a SocketCAN interface: the kernel's frames, with their receive times,
    /// straight to the CAN decoder.
    pub fn socketcan(base: u16, log: bool) -> CanHost {
        CanHost {
            wire: Wire::Kernel(RecordReader::new()),
            setup: None,
            ..CanHost::slcan(base, None, log)
        }
    }

    /// The next unit off the wire (`None`: more bytes needed) and what it made (`None`:
    /// no event).
    fn unit(&mut self) -> Option<Option<Result<(), DecodeError>>> {
        let ev = match &mut self.wire {
            Wire::Kernel(r) => match r.poll()? {
                Ok((KernelFrame::Data(f), t)) => self.rx.frame(&f, t, r.last_offset),
                Ok((KernelFrame::Error { class, .. }, _)) => {
                    Some(Err(self.rx.bus_error(class, r.last_offset)))
                }
                Err(e) => Some(Err(self.rx.bad_unit(
                    e.offset,
                    kframe::RECORD_LEN,
                    DecodeErrorKind::Record { reason: e.reason },
                ))),
            },
            Wire::Slcan(p) => match p.poll()? {
                Err(e) => Some(Err(self.rx.bad_unit(
                    e.offset,
                    e.line.len(),
                    DecodeErrorKind::Line { reason: e.reason },
                ))),
                Ok(Line::Frame { frame, time_ns, .. }) => {
                    self.rx.frame(&frame, time_ns, p.last_offset)
                }
                Ok(Line::Bell) => {
                    self.refusals += 1;
                    None
                }
                Ok(Line::ErrorFrame { class, .. }) => {
                    Some(Err(self.rx.bus_error(class, p.last_offset)))
                }
                // `\r` and `z` acknowledge our set-up and frames.
                Ok(_) => None,
            },
        };
        Some(ev)
    }
}

impl Codec for CanHost {
    fn push(&mut self, bytes: &[u8]) {
        match &mut self.wire {
            Wire::Slcan(p) => p.push(bytes),
            Wire::Kernel(r) => r.push(bytes),
        }
        self.rx.sync_counters(bytes.len() as u64);
    }

    fn poll_ref(&mut self) -> Option<EventRef<'_>> {
        // Units that make no event (an acknowledgement, a frame of a sample still being
        // assembled) are passed over.
        loop {
            if let Some(r) = self.unit()? {
                return Some(match r {
                    Ok(()) => EventRef::Frame(&self.rx.slot),
                    Err(e) => EventRef::Error(e),
                });
            }
        }
    }

    fn encode(&mut self, msg: &Message, out: &mut Vec<u8>) -> u32 {
        self.frames.clear();
        let seq = self.enc.encode(msg, &mut self.frames);
        for f in &self.frames {
            match self.wire {
                Wire::Slcan(_) => slcan::write_frame(f, None, out),
                Wire::Kernel(_) => kframe::write(&KernelFrame::Data(*f), None, out),
            }
            if self.rx.log_on {
                self.rx.log.push(CanLogEntry {
                    sent: true,
                    frame: *f,
                    t_ns: None,
                });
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
        self.rx.seq_status()
    }

    fn link_output(&mut self, out: &mut Vec<u8>) {
        if let Some(s) = self.setup.take() {
            out.extend_from_slice(&s);
        }
    }

    fn sample_wire_bytes(&self, n: usize, temperature: bool) -> usize {
        let unit = match self.wire {
            Wire::Slcan(_) => SLCAN_LINE_8,
            Wire::Kernel(_) => kframe::RECORD_LEN,
        };
        CanEncoder::sample_frames(n, temperature) * unit
    }

    fn can(&mut self) -> Option<&mut dyn CanCodec> {
        Some(self)
    }
}

impl CanCodec for CanHost {
    fn take_can_log(&mut self) -> Vec<CanLogEntry> {
        std::mem::take(&mut self.rx.log)
    }

    fn event_rx_ns(&self) -> Option<i64> {
        self.rx.event_ns
    }
}

/// The result frame `f` as the board sees it: the rate frame stands for the whole result
/// (its other frames follow it).
fn result_of(rx: &CanRx, f: &CanFrame) -> Option<ResultMsg> {
    let part = rx.can.result_part(f)?;
    match part.part {
        ResultPart::Rate(r) => Some(ResultMsg {
            sample_seq: u32::from(part.seq16),
            fused_rate_dps: r as f32,
            fused_sigma_dps: 0.0,
            gyros: heapless::Vec::new(),
        }),
        _ => None,
    }
}

/// The board's side of a CAN link (for the simulator): its frames to send, and the host's
/// frames (commands, results) from the bus.
struct CanBoardSide {
    rx: CanRx,
    enc: CanEncoder,
    frames: Vec<CanFrame>,
    /// Bus bits of the host's frames received since last taken.
    rx_bus_bits: u64,
}

impl CanBoardSide {
    fn new(base: u16) -> CanBoardSide {
        CanBoardSide {
            rx: CanRx::new(base, false),
            enc: CanEncoder::new(base),
            frames: Vec::new(),
            rx_bus_bits: 0,
        }
    }

    /// A frame from the host at stream offset `offset`: a result, or through the decoder.
    fn frame(&mut self, f: &CanFrame, offset: u64) -> Option<Result<(), DecodeError>> {
        self.rx_bus_bits += u64::from(super::can::frame_bits(f));
        if let Some(r) = result_of(&self.rx, f) {
            self.rx.slot = Frame {
                seq: r.sample_seq,
                message: Message::Result(r),
            };
            return Some(Ok(()));
        }
        self.rx.frame(f, None, offset)
    }

    fn event(&self, r: Result<(), DecodeError>) -> EventRef<'_> {
        match r {
            Ok(()) => EventRef::Frame(&self.rx.slot),
            Err(e) => EventRef::Error(e),
        }
    }

    /// The CAN frames of `msg`, numbered.
    fn encode(&mut self, msg: &Message) -> u32 {
        self.frames.clear();
        self.enc.encode(msg, &mut self.frames)
    }

    fn restart_sequence(&mut self) {
        self.enc = CanEncoder::new(self.enc.base());
    }
}

/// The board on a SocketCAN interface (for the simulator): kernel frame records both ways.
pub struct CanBoard {
    side: CanBoardSide,
    reader: RecordReader,
    /// The bus bitrate to pace the frames at, bit/s (vcan has no timing of its own).
    pub bitrate_bps: Option<u32>,
}

impl CanBoard {
    /// The board on base identifier `base`.
    pub fn socketcan(base: u16) -> CanBoard {
        CanBoard {
            side: CanBoardSide::new(base),
            reader: RecordReader::new(),
            bitrate_bps: None,
        }
    }
}

impl Codec for CanBoard {
    fn push(&mut self, bytes: &[u8]) {
        self.reader.push(bytes);
        self.side.rx.sync_counters(bytes.len() as u64);
    }

    fn poll_ref(&mut self) -> Option<EventRef<'_>> {
        loop {
            let r = match self.reader.poll()? {
                Ok((KernelFrame::Data(f), _)) => self.side.frame(&f, self.reader.last_offset),
                // The bus's own error frames (and the board's, looped back) are not the
                // host's.
                Ok((KernelFrame::Error { .. }, _)) => None,
                Err(e) => Some(Err(self.side.rx.bad_unit(
                    e.offset,
                    kframe::RECORD_LEN,
                    DecodeErrorKind::Record { reason: e.reason },
                ))),
            };
            if let Some(r) = r {
                return Some(self.side.event(r));
            }
        }
    }

    fn encode(&mut self, msg: &Message, out: &mut Vec<u8>) -> u32 {
        let seq = self.side.encode(msg);
        for f in &self.side.frames {
            kframe::write(&KernelFrame::Data(*f), None, out);
        }
        seq
    }

    fn restart_sequence(&mut self) {
        self.side.restart_sequence();
    }

    fn skip(&mut self, msg: &Message) -> u32 {
        self.side.enc.skip(msg)
    }

    fn counters(&self) -> &LinkCounters {
        &self.side.rx.counters
    }

    fn sample_wire_bytes(&self, n: usize, temperature: bool) -> usize {
        CanEncoder::sample_frames(n, temperature) * kframe::RECORD_LEN
    }

    fn bus_bitrate_bps(&self) -> Option<u32> {
        self.bitrate_bps
    }

    fn last_bus_bits(&self) -> u32 {
        self.side.frames.iter().map(super::can::frame_bits).sum()
    }

    fn take_rx_bus_bits(&mut self) -> u64 {
        std::mem::take(&mut self.side.rx_bus_bits)
    }

    fn can(&mut self) -> Option<&mut dyn CanCodec> {
        Some(self)
    }
}

impl CanCodec for CanBoard {
    fn event_rx_ns(&self) -> Option<i64> {
        None
    }
    fn take_can_log(&mut self) -> Vec<CanLogEntry> {
        Vec::new()
    }
    fn bus_error(&mut self, class: u32, out: &mut Vec<u8>) -> bool {
        let e = KernelFrame::Error {
            class,
            data: [0; 8],
        };
        kframe::write(&e, None, out);
        true
    }
}

/// The adapter side of SLCAN with a board behind it (for the simulator).
pub struct SlcanAdapter {
    side: CanBoardSide,
    parser: SlcanParser,
    open: bool,
    timestamps: bool,
    t0: std::time::Instant,
    replies: Vec<u8>,
    /// Bitrate index the host chose (`S0` .. `S8`), if any.
    pub bitrate_index: Option<u8>,
}

impl SlcanAdapter {
    /// A closed adapter; the board behind it uses base identifier `base`.
    pub fn new(base: u16) -> SlcanAdapter {
        SlcanAdapter {
            side: CanBoardSide::new(base),
            parser: SlcanParser::new(),
            open: false,
            timestamps: false,
            t0: std::time::Instant::now(),
            replies: Vec::new(),
            bitrate_index: None,
        }
    }

    /// One line from the host: the adapter's reply, and the frame's event if it makes one.
    fn line(&mut self, line: Line) -> Option<Result<(), DecodeError>> {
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
                return self.side.frame(&frame, self.parser.last_offset);
            }
            Line::Ok | Line::Bell | Line::TxAck => {}
            // Opening twice, changing the bitrate while open, or sending while closed.
            _ => self.replies.push(0x07),
        }
        None
    }
}

impl Codec for SlcanAdapter {
    fn push(&mut self, bytes: &[u8]) {
        self.parser.push(bytes);
        self.side.rx.sync_counters(bytes.len() as u64);
    }

    fn poll_ref(&mut self) -> Option<EventRef<'_>> {
        loop {
            let r = match self.parser.poll()? {
                Ok(l) => self.line(l),
                Err(e) => {
                    self.replies.push(0x07);
                    Some(Err(self.side.rx.bad_unit(
                        e.offset,
                        e.line.len(),
                        DecodeErrorKind::Line { reason: e.reason },
                    )))
                }
            };
            if let Some(r) = r {
                return Some(self.side.event(r));
            }
        }
    }

    fn encode(&mut self, msg: &Message, out: &mut Vec<u8>) -> u32 {
        let seq = self.side.encode(msg);
        if self.open {
            let ts = self
                .timestamps
                .then(|| (self.t0.elapsed().as_millis() % 60_000) as u16);
            for f in &self.side.frames {
                slcan::write_frame(f, ts, out);
            }
        }
        seq
    }

    fn restart_sequence(&mut self) {
        self.side.restart_sequence();
    }

    fn skip(&mut self, msg: &Message) -> u32 {
        self.side.enc.skip(msg)
    }

    fn counters(&self) -> &LinkCounters {
        &self.side.rx.counters
    }

    fn link_output(&mut self, out: &mut Vec<u8>) {
        out.append(&mut self.replies);
    }

    fn sample_wire_bytes(&self, n: usize, temperature: bool) -> usize {
        CanEncoder::sample_frames(n, temperature)
            * (SLCAN_LINE_8 + 4 * usize::from(self.timestamps))
    }

    fn bus_bitrate_bps(&self) -> Option<u32> {
        self.bitrate_index
            .and_then(|i| super::slcan::BITRATES.get(usize::from(i)).copied())
    }

    fn last_bus_bits(&self) -> u32 {
        self.side.frames.iter().map(super::can::frame_bits).sum()
    }

    fn take_rx_bus_bits(&mut self) -> u64 {
        std::mem::take(&mut self.side.rx_bus_bits)
    }

    fn can(&mut self) -> Option<&mut dyn CanCodec> {
        Some(self)
    }
}

impl CanCodec for SlcanAdapter {
    fn event_rx_ns(&self) -> Option<i64> {
        None
    }
    fn take_can_log(&mut self) -> Vec<CanLogEntry> {
        Vec::new()
    }
    /// An `E` line: the simulator's way of putting a controller error on an SLCAN link
    /// (SLCAN adapters themselves report errors only through the `F` status flags).
    fn bus_error(&mut self, class: u32, out: &mut Vec<u8>) -> bool {
        if self.open {
            slcan::write_error_frame(class, &[0; 8], out);
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Command, Counts, Sample};

    #[test]
    fn host_and_adapter_talk_through_slcan_text() {
        let mut host = CanHost::slcan(0x100, Some(8), true);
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
        assert_eq!(log.iter().filter(|e| e.sent).count(), 1);
        assert_eq!(log.iter().filter(|e| !e.sent).count(), 3);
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
