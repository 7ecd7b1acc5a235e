//! Sans-IO frame decoder: push bytes in any chunking, poll events out.

use super::message::{Message, MsgType, PayloadError, Sample, read_payload_into};
use super::{CRC_LEN, HEADER_LEN, MAX_DECODED, MAX_ENCODED, VERSION, cobs, crc16};

/// A frame that decoded cleanly.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Sender's sequence counter (header bytes 2..6).
    pub seq: u32,
    /// The message.
    pub message: Message,
}

/// What went wrong with one discarded run of bytes.
#[derive(Debug, Clone, PartialEq)]
pub enum DecodeErrorKind {
    /// COBS structure broken (a code byte points past the delimiter).
    Cobs,
    /// Decoded frame shorter than header + CRC.
    TooShort {
        /// Decoded length, bytes.
        len: usize,
    },
    /// More than [`MAX_ENCODED`] bytes without a delimiter; skipped to the next `0x00`.
    Oversize,
    /// CRC mismatch.
    Crc {
        /// CRC carried by the frame.
        received: u16,
        /// CRC computed over the frame.
        computed: u16,
    },
    /// Another protocol version (its CRC good: skipped, its sequence number counted, as
    /// versions share the header).
    Version {
        /// Version byte received.
        got: u8,
        /// The frame's sequence number.
        seq: u32,
    },
    /// Unknown message type (the frame is otherwise valid and is skipped).
    UnknownType {
        /// Type byte received.
        got: u8,
        /// Its sequence number.
        seq: u32,
    },
    /// Payload refused (length or a field out of range).
    Payload {
        /// Message type.
        msg_type: MsgType,
        /// Its sequence number.
        seq: u32,
        /// Why.
        error: PayloadError,
    },
    /// SLCAN: a line that is not SLCAN text.
    Line {
        /// What is wrong with it.
        reason: &'static str,
    },
    /// SocketCAN: a kernel frame record that holds no frame (see `protocol::kframe`).
    Record {
        /// What is wrong with it.
        reason: &'static str,
    },
    /// SocketCAN: an error frame from the controller (bus errors, bus-off, restarts).
    Bus {
        /// Error class bits (linux/can/error.h `CAN_ERR_*`).
        class: u32,
    },
}

/// A decode error with the stream offset (bytes since the decoder was created) where the
/// offending frame started.
#[derive(Debug, Clone, PartialEq)]
pub struct DecodeError {
    /// Offset of the first byte of the discarded frame in the byte stream.
    pub offset: u64,
    /// Encoded length of the discarded run, bytes.
    pub len: usize,
    /// What was wrong.
    pub kind: DecodeErrorKind,
}

impl core::fmt::Display for DecodeError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "frame at byte offset {} ({} bytes): ",
            self.offset, self.len
        )?;
        match &self.kind {
            DecodeErrorKind::Cobs => write!(f, "broken COBS encoding"),
            DecodeErrorKind::Line { reason } => write!(f, "malformed SLCAN line: {reason}"),
            DecodeErrorKind::Record { reason } => write!(f, "malformed CAN frame record: {reason}"),
            DecodeErrorKind::Bus { class } => write!(
                f,
                "CAN error frame, class {class:#x}{}{}",
                if class & 0x40 != 0 { " (bus-off)" } else { "" },
                if class & 0x100 != 0 {
                    " (controller restarted)"
                } else {
                    ""
                }
            ),
            DecodeErrorKind::TooShort { len } => write!(f, "too short ({len} bytes decoded)"),
            DecodeErrorKind::Oversize => write!(f, "no delimiter within {MAX_ENCODED} bytes"),
            DecodeErrorKind::Crc { received, computed } => write!(
                f,
                "CRC mismatch (received {received:#06x}, computed {computed:#06x})"
            ),
            DecodeErrorKind::Version { got, .. } => write!(f, "unsupported version {got}"),
            DecodeErrorKind::UnknownType { got, seq } => {
                write!(f, "unknown message type {got:#04x} (seq {seq})")
            }
            DecodeErrorKind::Payload {
                msg_type,
                seq,
                error,
            } => match error {
                PayloadError::Length { len, expected } => write!(
                    f,
                    "{} (seq {seq}): payload length {len}, expected {expected}",
                    msg_type.name()
                ),
                PayloadError::Field { field, reason } => write!(
                    f,
                    "{} (seq {seq}): field {field}: {reason}",
                    msg_type.name()
                ),
                PayloadError::UnknownCommand { code } => write!(
                    f,
                    "{} (seq {seq}): field command: unknown code {code}",
                    msg_type.name()
                ),
            },
        }
    }
}

impl core::error::Error for DecodeError {}

/// What a decoder hands back: a frame, or what was wrong with a discarded run.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// A valid frame.
    Frame(Frame),
    /// A discarded run of bytes; the decoder has already resynchronised on the next delimiter.
    Error(DecodeError),
}

/// What `Decoder::poll_ref` hands back: the frame borrowed from the decoder's slot (valid
/// until the next poll), so the hot path moves no message.
#[derive(Debug, PartialEq)]
pub enum EventRef<'a> {
    /// A valid frame.
    Frame(&'a Frame),
    /// A discarded run of bytes; the decoder has already resynchronised on the next delimiter.
    Error(DecodeError),
}

impl EventRef<'_> {
    /// The owned event.
    pub fn to_event(self) -> Event {
        match self {
            EventRef::Frame(f) => Event::Frame(f.clone()),
            EventRef::Error(e) => Event::Error(e),
        }
    }
}

/// Everything the decoder counted. All counts since creation.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, schemars::JsonSchema))]
pub struct LinkCounters {
    /// Bytes pushed.
    pub bytes: u64,
    /// Valid frames delivered (duplicates excluded).
    pub frames: u64,
    /// Frames dropped for a CRC mismatch.
    pub crc_errors: u64,
    /// Frames dropped for broken COBS or too short to hold a header and CRC.
    pub framing_errors: u64,
    /// Runs longer than the maximum frame without a delimiter.
    pub oversize: u64,
    /// Frames with an unsupported version byte.
    pub version_errors: u64,
    /// Valid frames of an unknown type (skipped).
    pub unknown_types: u64,
    /// Frames whose payload length or fields were refused.
    pub payload_errors: u64,
    /// Times the decoder discarded bytes and realigned on the next delimiter (every error).
    pub resyncs: u64,
    /// Bytes discarded by those resyncs.
    pub bytes_discarded: u64,
    /// Times the sequence counter jumped forward by more than one.
    pub seq_gaps: u64,
    /// Frames missing according to the sequence counter (sum of the gaps).
    pub frames_lost: u64,
    /// Frames repeating the previous sequence number (dropped).
    pub duplicates: u64,
    /// Times the sequence counter went far backwards: the sender restarted (a board reset).
    pub seq_resets: u64,
    /// Frames that arrived after a later one (within the last 64 sequence numbers): taken
    /// back from `frames_lost`.
    pub reordered: u64,
    /// First sequence number seen, if any.
    pub seq_first: Option<u32>,
    /// Last sequence number seen, if any.
    pub seq_last: Option<u32>,
    /// CAN: samples dropped because a frame of theirs never came (a sync arrived first).
    pub samples_incomplete: u64,
    /// CAN: frames that belong to no sample being assembled (counter mismatch, a sample
    /// dropped as incomplete, a repeat).
    pub frames_orphaned: u64,
    /// CAN: frames of other nodes (identifier outside the set, remote, extended, DLC not 8).
    pub foreign_frames: u64,
    /// CAN: error frames from the controller (SocketCAN).
    pub bus_errors: u64,
    /// CAN: of those, bus-off events.
    pub bus_off: u64,
    /// CAN: of those, controller restarts (after a bus-off).
    pub bus_restarts: u64,
}

/// The host's sans-IO decoder (feature `std`). Feed it with [`push`](Decoder::push) in any
/// chunking, drain it with [`poll`](Decoder::poll) until it returns `None`.
#[cfg(feature = "std")]
pub struct Decoder {
    buf: Vec<u8>,
    start: usize,
    /// Stream offset of `buf[0]`.
    base: u64,
    /// Inside an oversize run: drop bytes up to the next delimiter.
    skipping: bool,
    scratch: Box<[u8; MAX_DECODED]>,
    /// The last decoded frame, parsed in place.
    frame: Frame,
    counters: LinkCounters,
    seq: super::seq::SeqTracker,
}

#[cfg(feature = "std")]
impl Default for Decoder {
    fn default() -> Self {
        Self::new()
    }
}

#[cfg(feature = "std")]
impl Decoder {
    /// A decoder at stream offset 0.
    pub fn new() -> Decoder {
        Decoder {
            buf: Vec::with_capacity(8192),
            start: 0,
            base: 0,
            skipping: false,
            scratch: Box::new([0; MAX_DECODED]),
            frame: Frame {
                seq: 0,
                message: Message::Sample(Sample::EMPTY),
            },
            counters: LinkCounters::default(),
            seq: super::seq::SeqTracker::default(),
        }
    }

    /// Counters so far.
    pub fn counters(&self) -> &LinkCounters {
        &self.counters
    }

    /// Bytes buffered that do not yet end in a delimiter.
    pub fn pending(&self) -> usize {
        self.buf.len() - self.start
    }

    /// Appends received bytes. Never fails; call [`poll`](Decoder::poll) afterwards.
    pub fn push(&mut self, bytes: &[u8]) {
        self.counters.bytes += bytes.len() as u64;
        if self.start > 0 && self.start >= self.buf.len() / 2 {
            self.buf.drain(..self.start);
            self.base += self.start as u64;
            self.start = 0;
        }
        self.buf.extend_from_slice(bytes);
    }

    /// The next event, or `None` when more bytes are needed.
    pub fn poll(&mut self) -> Option<Event> {
        self.poll_ref().map(EventRef::to_event)
    }

    /// The next event with the frame borrowed from the decoder, or `None` when more bytes are
    /// needed. The same as [`poll`](Decoder::poll) without moving the message out.
    pub fn poll_ref(&mut self) -> Option<EventRef<'_>> {
        loop {
            let hay = &self.buf[self.start..];
            let Some(end) = memchr::memchr(0, hay) else {
                if hay.len() > MAX_ENCODED && !self.skipping {
                    let offset = self.base + self.start as u64;
                    let len = hay.len();
                    self.skipping = true;
                    self.counters.oversize += 1;
                    self.counters.resyncs += 1;
                    self.counters.bytes_discarded += len as u64;
                    self.start = self.buf.len();
                    return Some(EventRef::Error(DecodeError {
                        offset,
                        len,
                        kind: DecodeErrorKind::Oversize,
                    }));
                }
                if self.skipping {
                    self.counters.bytes_discarded += hay.len() as u64;
                    self.start = self.buf.len();
                }
                return None;
            };
            let offset = self.base + self.start as u64;
            let frame_start = self.start;
            self.start += end + 1;
            if self.skipping {
                self.skipping = false;
                self.counters.bytes_discarded += end as u64;
                continue;
            }
            if end == 0 {
                continue; // idle delimiter
            }
            if end > MAX_ENCODED {
                // Too long to be a frame, whether it came in one read or many: the same
                // count as when the run outgrew the limit before its delimiter arrived.
                self.counters.oversize += 1;
                self.counters.resyncs += 1;
                self.counters.bytes_discarded += end as u64;
                return Some(EventRef::Error(DecodeError {
                    offset,
                    len: end,
                    kind: DecodeErrorKind::Oversize,
                }));
            }
            let encoded = &self.buf[frame_start..frame_start + end];
            match decode_into(encoded, &mut self.scratch, &mut self.frame) {
                Ok(()) => {
                    if self.track_seq(self.frame.seq) {
                        self.counters.frames += 1;
                        return Some(EventRef::Frame(&self.frame));
                    }
                }
                Err(kind) => {
                    self.count_error(&kind, end);
                    return Some(EventRef::Error(DecodeError {
                        offset,
                        len: end,
                        kind,
                    }));
                }
            }
        }
    }

    fn count_error(&mut self, kind: &DecodeErrorKind, len: usize) {
        count_error(&mut self.counters, &mut self.seq, kind, len);
    }

    /// Sequence bookkeeping; returns false for a duplicate.
    #[inline(always)]
    fn track_seq(&mut self, seq: u32) -> bool {
        self.seq.track(seq, &mut self.counters)
    }

    /// What the last frame's sequence number said (in order, after a gap, late, restart).
    pub fn seq_status(&self) -> super::seq::SeqStatus {
        self.seq.status()
    }
}

/// Counts a discarded run of `len` bytes (see SPEC.md section 3).
fn count_error(
    c: &mut LinkCounters,
    seq: &mut super::seq::SeqTracker,
    kind: &DecodeErrorKind,
    len: usize,
) {
    match kind {
        DecodeErrorKind::Cobs
        | DecodeErrorKind::TooShort { .. }
        | DecodeErrorKind::Line { .. }
        | DecodeErrorKind::Record { .. } => c.framing_errors += 1,
        DecodeErrorKind::Bus { .. } => c.bus_errors += 1,
        DecodeErrorKind::Oversize => c.oversize += 1,
        DecodeErrorKind::Crc { .. } => c.crc_errors += 1,
        DecodeErrorKind::Version { .. } => c.version_errors += 1,
        DecodeErrorKind::UnknownType { .. } => c.unknown_types += 1,
        DecodeErrorKind::Payload { .. } => c.payload_errors += 1,
    }
    // A frame of another version, unknown type or refused payload passed its CRC: its
    // sequence number is real and counts for gap detection (no phantom loss).
    if let DecodeErrorKind::UnknownType { seq: s, .. }
    | DecodeErrorKind::Payload { seq: s, .. }
    | DecodeErrorKind::Version { seq: s, .. } = kind
    {
        seq.track(*s, c);
    } else {
        c.resyncs += 1;
        c.bytes_discarded += len as u64;
    }
}

/// The board's decoder: bytes one at a time (from a UART interrupt or a polled FIFO) into a
/// buffer of its own fixed size ([`MAX_ENCODED`] bytes), no allocation. It counts and
/// resynchronises exactly as [`Decoder`](crate::Decoder) does (SPEC.md section 3).
pub struct FrameDecoder {
    buf: [u8; MAX_ENCODED],
    len: usize,
    /// Stream offset of the first byte of the run being collected.
    start: u64,
    /// Bytes fed so far.
    fed: u64,
    /// Inside an oversize run: drop bytes up to the next delimiter.
    skipping: bool,
    scratch: [u8; MAX_DECODED],
    frame: Frame,
    counters: LinkCounters,
    seq: super::seq::SeqTracker,
}

impl Default for FrameDecoder {
    fn default() -> Self {
        Self::new()
    }
}

impl FrameDecoder {
    /// A decoder at stream offset 0.
    pub fn new() -> FrameDecoder {
        FrameDecoder {
            buf: [0; MAX_ENCODED],
            len: 0,
            start: 0,
            fed: 0,
            skipping: false,
            scratch: [0; MAX_DECODED],
            frame: Frame {
                seq: 0,
                message: Message::Sample(Sample::EMPTY),
            },
            counters: LinkCounters::default(),
            seq: super::seq::SeqTracker::default(),
        }
    }

    /// Counters so far.
    pub fn counters(&self) -> &LinkCounters {
        &self.counters
    }

    /// Takes one received byte: a frame when it was the delimiter of a good one, the error
    /// when it ended a bad run, else `None`.
    pub fn feed(&mut self, byte: u8) -> Option<Result<&Frame, DecodeError>> {
        self.counters.bytes += 1;
        self.fed += 1;
        if byte != 0 {
            if self.skipping {
                self.counters.bytes_discarded += 1;
                return None;
            }
            if self.len == MAX_ENCODED {
                // No delimiter within a frame's length: drop it all up to the next one.
                let len = self.len + 1;
                self.skipping = true;
                self.len = 0;
                self.counters.oversize += 1;
                self.counters.resyncs += 1;
                self.counters.bytes_discarded += len as u64;
                return Some(Err(DecodeError {
                    offset: self.start,
                    len,
                    kind: DecodeErrorKind::Oversize,
                }));
            }
            self.buf[self.len] = byte;
            self.len += 1;
            return None;
        }
        let offset = self.start;
        let end = self.len;
        self.start = self.fed;
        self.len = 0;
        if self.skipping {
            self.skipping = false;
            return None;
        }
        if end == 0 {
            return None; // idle delimiter
        }
        match decode_into(&self.buf[..end], &mut self.scratch, &mut self.frame) {
            Ok(()) => {
                if self.seq.track(self.frame.seq, &mut self.counters) {
                    self.counters.frames += 1;
                    Some(Ok(&self.frame))
                } else {
                    None
                }
            }
            Err(kind) => {
                count_error(&mut self.counters, &mut self.seq, &kind, end);
                Some(Err(DecodeError {
                    offset,
                    len: end,
                    kind,
                }))
            }
        }
    }
}

/// Decodes one COBS-encoded frame (delimiter removed) into `frame`.
#[inline(always)]
fn decode_into(
    encoded: &[u8],
    scratch: &mut [u8; MAX_DECODED],
    frame: &mut Frame,
) -> Result<(), DecodeErrorKind> {
    let n = cobs::decode(encoded, &mut scratch[..]).map_err(|e| match e {
        cobs::CobsError::TooLong => DecodeErrorKind::Oversize,
        _ => DecodeErrorKind::Cobs,
    })?;
    let f = &scratch[..n];
    if n < HEADER_LEN + CRC_LEN {
        return Err(DecodeErrorKind::TooShort { len: n });
    }
    let body = &f[..n - CRC_LEN];
    let received = u16::from_le_bytes([f[n - 2], f[n - 1]]);
    let computed = crc16(body);
    if received != computed {
        return Err(DecodeErrorKind::Crc { received, computed });
    }
    let seq = u32::from_le_bytes([body[2], body[3], body[4], body[5]]);
    if body[0] != VERSION {
        return Err(DecodeErrorKind::Version { got: body[0], seq });
    }
    let Some(msg_type) = MsgType::from_byte(body[1]) else {
        return Err(DecodeErrorKind::UnknownType { got: body[1], seq });
    };
    read_payload_into(msg_type, &body[HEADER_LEN..], &mut frame.message).map_err(|error| {
        DecodeErrorKind::Payload {
            msg_type,
            seq,
            error,
        }
    })?;
    frame.seq = seq;
    Ok(())
}
