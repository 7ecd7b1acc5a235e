//! The CAN mapping of protocol version 1 (SPEC.md section 7), without I/O.
//!
//! [`CanEncoder`] turns [`Message`]s into classic CAN frames; [`CanDecoder`] takes frames one
//! at a time and gives back the same [`Event`]s the UART decoder gives, reassembling samples
//! (one sync frame and `ceil(N / 2)` data frames) and board info (multiplexed 6-byte chunks of
//! the UART payload). Every frame carries a CRC-8/SAE-J1850 over its identifier and data.

use super::decoder::{DecodeError, DecodeErrorKind, Event, Frame, LinkCounters};
use super::message::{
    BOARD_INFO_FIXED, Counts, Message, MsgType, ResultMsg, Sample, read_payload, write_payload,
};
use super::{MAX_GYROS, crc8};

/// Default base identifier: the set occupies base + 0x00 ..= base + 0x4F.
pub const DEFAULT_BASE_ID: u16 = 0x100;

/// Identifier offsets from the base (SPEC.md section 7).
pub mod offset {
    /// Command, host -> board.
    pub const COMMAND: u16 = 0x00;
    /// Ack, board -> host.
    pub const ACK: u16 = 0x01;
    /// Sync (sequence, tick, N), board -> host.
    pub const SYNC: u16 = 0x02;
    /// Temperature of a sample, board -> host.
    pub const TEMPERATURE: u16 = 0x03;
    /// Board info chunk (multiplexed), board -> host.
    pub const BOARD_INFO: u16 = 0x04;
    /// Status, board -> host.
    pub const STATUS: u16 = 0x05;
    /// Data of channels 2g and 2g + 1 at DATA + g, board -> host.
    pub const DATA: u16 = 0x10;
    /// Fused rate, host -> board.
    pub const RESULT: u16 = 0x20;
    /// Its sigma, host -> board.
    pub const RESULT_SIGMA: u16 = 0x21;
    /// Drift of gyro i at DRIFT + i, host -> board.
    pub const DRIFT: u16 = 0x30;
    /// One past the last offset.
    pub const END: u16 = 0x50;
}

/// Largest 11-bit identifier.
pub const MAX_STANDARD_ID: u32 = 0x7FF;

/// One classic CAN frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CanFrame {
    /// Identifier (11 bits, or 29 with `extended`).
    pub id: u32,
    /// 29-bit identifier.
    pub extended: bool,
    /// Remote transmission request (no data).
    pub remote: bool,
    /// Data length, 0 ..= 8 bytes.
    pub len: u8,
    /// Data; bytes past `len` are zero.
    pub data: [u8; 8],
}

impl CanFrame {
    /// A standard data frame; `None` when `data` is longer than 8 bytes or `id` over 11 bits.
    pub fn new(id: u32, data: &[u8]) -> Option<CanFrame> {
        if data.len() > 8 || id > MAX_STANDARD_ID {
            return None;
        }
        let mut d = [0u8; 8];
        d[..data.len()].copy_from_slice(data);
        Some(CanFrame {
            id,
            extended: false,
            remote: false,
            len: data.len() as u8,
            data: d,
        })
    }

    /// The data bytes.
    pub fn data(&self) -> &[u8] {
        &self.data[..self.len as usize]
    }
}

/// Byte 7 of a gyrobridge frame: CRC-8/SAE-J1850 over the identifier (low, high) and bytes
/// 0 .. 6.
pub fn e2e_crc(id: u16, d: &[u8; 8]) -> u8 {
    let mut buf = [0u8; 9];
    buf[..2].copy_from_slice(&id.to_le_bytes());
    buf[2..].copy_from_slice(&d[..7]);
    crc8(&buf)
}

fn seal(id: u16, mut d: [u8; 8]) -> CanFrame {
    d[7] = e2e_crc(id, &d);
    CanFrame {
        id: u32::from(id),
        extended: false,
        remote: false,
        len: 8,
        data: d,
    }
}

/// Scales deg/s to a saturating integer of 1e-6 deg/s.
fn micro(v_dps: f32, min: i64, max: i64) -> i64 {
    let x = f64::from(v_dps) * 1e6;
    if x.is_nan() {
        return 0;
    }
    // Rounded half away from zero (f64::round, which core lacks); `as` saturates.
    let t = x as i64;
    let frac = x - t as f64;
    let r = if frac >= 0.5 {
        t.saturating_add(1)
    } else if frac <= -0.5 {
        t.saturating_sub(1)
    } else {
        t
    };
    r.clamp(min, max)
}

/// Encoder for either end: samples get consecutive sequence numbers (from 0), commands
/// consecutive counters (from 0).
pub struct CanEncoder {
    base: u16,
    next_sample_seq: u32,
    next_command: u8,
    scratch: heapless::Vec<u8, { BOARD_INFO_FIXED + 8 * MAX_GYROS }>,
}

impl CanEncoder {
    /// An encoder on base identifier `base`.
    pub fn new(base: u16) -> CanEncoder {
        CanEncoder {
            base,
            next_sample_seq: 0,
            next_command: 0,
            scratch: heapless::Vec::new(),
        }
    }

    /// The base identifier.
    pub fn base(&self) -> u16 {
        self.base
    }

    /// Numbers a message that never reaches the wire (the simulator's dropped frames): a
    /// sample consumes its sequence number, so the receiver sees the gap.
    pub fn skip(&mut self, msg: &Message) -> u32 {
        match msg {
            Message::Sample(_) => {
                let seq = self.next_sample_seq;
                self.next_sample_seq = seq.wrapping_add(1);
                seq
            }
            _ => 0,
        }
    }

    /// CAN frames one sample of `n` channels takes (sync, data, temperature).
    pub fn sample_frames(n: usize, temperature: bool) -> usize {
        1 + n.div_ceil(2) + usize::from(temperature)
    }

    /// Appends the frames of `msg` to `out`; returns the sequence number the message
    /// carries: the sample's sequence number, the command's counter, or 0.
    pub fn encode(&mut self, msg: &Message, out: &mut impl Extend<CanFrame>) -> u32 {
        let b = self.base;
        match msg {
            Message::Sample(s) => {
                let seq = self.next_sample_seq;
                self.next_sample_seq = seq.wrapping_add(1);
                let n = s.counts.len();
                let c = s.counts.as_slice();
                let signed = c.iter().any(|v| *v < 0);
                let temp = s.temperature_centi_c.is_some();
                let mut d = [0u8; 8];
                d[..2].copy_from_slice(&(seq as u16).to_le_bytes());
                d[2..6].copy_from_slice(&s.tick.to_le_bytes());
                d[6] = (n.saturating_sub(1) as u8 & 0x3F)
                    | if signed { 0x40 } else { 0 }
                    | if temp { 0x80 } else { 0 };
                out.extend([seal(b + offset::SYNC, d)]);
                for g in 0..n.div_ceil(2) {
                    let mut d = [0u8; 8];
                    d[0] = seq as u8;
                    d[1..4].copy_from_slice(&c[2 * g].to_le_bytes()[..3]);
                    if 2 * g + 1 < n {
                        d[4..7].copy_from_slice(&c[2 * g + 1].to_le_bytes()[..3]);
                    }
                    out.extend([seal(b + offset::DATA + g as u16, d)]);
                }
                if let Some(t) = s.temperature_centi_c {
                    let mut d = [0u8; 8];
                    d[0] = seq as u8;
                    d[1..3].copy_from_slice(&t.to_le_bytes());
                    out.extend([seal(b + offset::TEMPERATURE, d)]);
                }
                seq
            }
            Message::BoardInfo(_) => {
                self.scratch.clear();
                write_payload(msg, &mut self.scratch);
                for (k, chunk) in self.scratch.chunks(6).enumerate() {
                    let mut d = [0u8; 8];
                    d[0] = k as u8;
                    d[1..1 + chunk.len()].copy_from_slice(chunk);
                    out.extend([seal(b + offset::BOARD_INFO, d)]);
                }
                0
            }
            Message::Command(c) => {
                let counter = self.next_command;
                self.next_command = counter.wrapping_add(1);
                self.scratch.clear();
                write_payload(msg, &mut self.scratch);
                let mut d = [0u8; 8];
                d[0] = c.code();
                d[1] = counter;
                d[2..6].copy_from_slice(&self.scratch[4..8]);
                out.extend([seal(b + offset::COMMAND, d)]);
                u32::from(counter)
            }
            Message::Ack(a) => {
                self.scratch.clear();
                write_payload(msg, &mut self.scratch);
                let mut d = [0u8; 8];
                d[0] = a.command_seq as u8;
                d[1] = a.command;
                d[2] = self.scratch[5];
                out.extend([seal(b + offset::ACK, d)]);
                0
            }
            Message::Status(_) => {
                self.scratch.clear();
                write_payload(msg, &mut self.scratch);
                let mut d = [0u8; 8];
                d[0] = self.scratch[0];
                d[1..3].copy_from_slice(&self.scratch[2..4]);
                out.extend([seal(b + offset::STATUS, d)]);
                0
            }
            Message::Result(r) => {
                encode_result(b, r, out);
                r.sample_seq
            }
        }
    }
}

fn encode_result(b: u16, r: &ResultMsg, out: &mut impl Extend<CanFrame>) {
    let seq = r.sample_seq;
    for (off, v) in [
        (
            offset::RESULT,
            micro(r.fused_rate_dps, i64::from(i32::MIN), i64::from(i32::MAX)) as i32 as u32,
        ),
        (
            offset::RESULT_SIGMA,
            micro(r.fused_sigma_dps, 0, i64::from(u32::MAX)) as u32,
        ),
    ] {
        let mut d = [0u8; 8];
        d[0] = seq as u8;
        d[1..3].copy_from_slice(&(seq as u16).to_le_bytes());
        d[3..7].copy_from_slice(&v.to_le_bytes());
        out.extend([seal(b + off, d)]);
    }
    for (i, g) in r.gyros.iter().enumerate().take(MAX_GYROS) {
        let drift = micro(g.drift_dps, -(1 << 23), (1 << 23) - 1) as i32;
        let sigma = micro(g.drift_sigma_dps, 0, (1 << 24) - 1) as u32;
        let mut d = [0u8; 8];
        d[0] = seq as u8;
        d[1..4].copy_from_slice(&drift.to_le_bytes()[..3]);
        d[4..7].copy_from_slice(&sigma.to_le_bytes()[..3]);
        out.extend([seal(b + offset::DRIFT + i as u16, d)]);
    }
}

/// What a host-side result looks like once decoded from CAN frames (the board side).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CanResultPart {
    /// Low 16 bits of the answered sample's sequence number.
    pub seq16: u16,
    /// Which part.
    pub part: ResultPart,
}

/// One frame of a result.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ResultPart {
    /// Fused rate, deg/s.
    Rate(f64),
    /// Its sigma, deg/s.
    Sigma(f64),
    /// Gyro `i`'s drift and sigma, deg/s.
    Drift(usize, f64, f64),
}

/// A sample being reassembled.
#[derive(Clone, Copy)]
struct Assembly {
    seq16: u16,
    n: usize,
    signed: bool,
    temperature: bool,
    tick: u32,
    counts: [i32; MAX_GYROS],
    have_groups: u32,
    temperature_centi_c: Option<i16>,
    frames: u64,
}

impl Assembly {
    fn complete(&self) -> bool {
        let groups = self.n.div_ceil(2);
        self.have_groups.count_ones() as usize == groups
            && (!self.temperature || self.temperature_centi_c.is_some())
    }
}

/// Bytes of a board_info payload in its CAN chunks (6 per frame), at most.
const INFO_MAX: usize = (BOARD_INFO_FIXED + 8 * MAX_GYROS).div_ceil(6) * 6;

/// The host side (and, for commands and results, the board side) of the CAN mapping.
pub struct CanDecoder {
    base: u16,
    cur: Option<Assembly>,
    info: [u8; INFO_MAX],
    info_have: u64,
    /// The samples' (unwrapped) sequence numbers.
    seq: super::seq::SeqTracker,
    frames_in: u64,
    counters: LinkCounters,
}

impl CanDecoder {
    /// A decoder listening on base identifier `base`.
    pub fn new(base: u16) -> CanDecoder {
        CanDecoder {
            base,
            cur: None,
            info: [0; INFO_MAX],
            info_have: 0,
            seq: super::seq::SeqTracker::default(),
            frames_in: 0,
            counters: LinkCounters::default(),
        }
    }

    /// The base identifier.
    pub fn base(&self) -> u16 {
        self.base
    }

    /// Counters so far: `frames` counts delivered messages, `bytes` CAN frames seen.
    pub fn counters(&self) -> &LinkCounters {
        &self.counters
    }

    fn offset_of(&self, f: &CanFrame) -> Option<u16> {
        if f.extended || f.remote || f.len != 8 {
            return None;
        }
        let off = f.id.checked_sub(u32::from(self.base))?;
        (off < u32::from(offset::END)).then_some(off as u16)
    }

    /// Takes one frame; returns what it completed, if anything. Frames of other nodes (an
    /// identifier outside the set, remote or extended frames, DLC other than 8) are counted
    /// as `foreign_frames` and otherwise ignored.
    pub fn push(&mut self, f: &CanFrame) -> Option<Event> {
        let index = self.frames_in;
        self.frames_in += 1;
        self.counters.bytes += 1;
        let Some(off) = self.offset_of(f) else {
            self.counters.foreign_frames += 1;
            return None;
        };
        let id = self.base + off;
        let d = f.data;
        let crc = e2e_crc(id, &d);
        if crc != d[7] {
            self.counters.crc_errors += 1;
            return Some(Event::Error(DecodeError {
                offset: index,
                len: 1,
                kind: DecodeErrorKind::Crc {
                    received: u16::from(d[7]),
                    computed: u16::from(crc),
                },
            }));
        }
        match off {
            offset::SYNC => {
                self.drop_incomplete();
                let seq16 = u16::from_le_bytes([d[0], d[1]]);
                let a = Assembly {
                    seq16,
                    n: usize::from(d[6] & 0x3F) + 1,
                    signed: d[6] & 0x40 != 0,
                    temperature: d[6] & 0x80 != 0,
                    tick: u32::from_le_bytes([d[2], d[3], d[4], d[5]]),
                    counts: [0; MAX_GYROS],
                    have_groups: 0,
                    temperature_centi_c: None,
                    frames: 1,
                };
                self.cur = Some(a);
                None
            }
            o if (offset::DATA..offset::DATA + 16).contains(&o) => {
                let g = usize::from(o - offset::DATA);
                let Some(a) = self.cur.as_mut().filter(|a| a.seq16 as u8 == d[0]) else {
                    self.counters.frames_orphaned += 1;
                    return None;
                };
                if 2 * g >= a.n || a.have_groups & (1 << g) != 0 {
                    self.counters.frames_orphaned += 1;
                    return None;
                }
                let get = |b: &[u8]| {
                    let v = i32::from(b[0]) | i32::from(b[1]) << 8 | i32::from(b[2]) << 16;
                    if a.signed { (v << 8) >> 8 } else { v }
                };
                a.counts[2 * g] = get(&d[1..4]);
                if 2 * g + 1 < a.n {
                    a.counts[2 * g + 1] = get(&d[4..7]);
                }
                a.have_groups |= 1 << g;
                a.frames += 1;
                self.finish_sample()
            }
            offset::TEMPERATURE => {
                let Some(a) = self
                    .cur
                    .as_mut()
                    .filter(|a| a.seq16 as u8 == d[0] && a.temperature)
                else {
                    self.counters.frames_orphaned += 1;
                    return None;
                };
                a.temperature_centi_c = Some(i16::from_le_bytes([d[1], d[2]]));
                a.frames += 1;
                self.finish_sample()
            }
            offset::BOARD_INFO => self.board_info_chunk(&d, index),
            offset::ACK => {
                let p = [d[0], 0, 0, 0, d[1], d[2], 0, 0];
                self.message(MsgType::Ack, &p, u32::from(d[0]), index)
            }
            offset::STATUS => {
                let p = [d[0], 0, d[1], d[2]];
                self.message(MsgType::Status, &p, 0, index)
            }
            offset::COMMAND => {
                let p = [d[0], 0, 0, 0, d[2], d[3], d[4], d[5]];
                self.message(MsgType::Command, &p, u32::from(d[1]), index)
            }
            _ => {
                // Results are decoded by the board side with `result_part`.
                None
            }
        }
    }

    /// Decodes a result frame (the board side of the link), or `None` for any other frame
    /// or a bad CRC.
    pub fn result_part(&self, f: &CanFrame) -> Option<CanResultPart> {
        let off = self.offset_of(f)?;
        let d = f.data;
        if e2e_crc(self.base + off, &d) != d[7] {
            return None;
        }
        let seq16 = u16::from_le_bytes([d[1], d[2]]);
        let part = match off {
            offset::RESULT => {
                ResultPart::Rate(f64::from(i32::from_le_bytes([d[3], d[4], d[5], d[6]])) * 1e-6)
            }
            offset::RESULT_SIGMA => {
                ResultPart::Sigma(f64::from(u32::from_le_bytes([d[3], d[4], d[5], d[6]])) * 1e-6)
            }
            o if (offset::DRIFT..offset::DRIFT + MAX_GYROS as u16).contains(&o) => {
                let drift =
                    (i32::from(d[1]) | i32::from(d[2]) << 8 | i32::from(d[3]) << 16) << 8 >> 8;
                let sigma = i32::from(d[4]) | i32::from(d[5]) << 8 | i32::from(d[6]) << 16;
                return Some(CanResultPart {
                    seq16: u16::from(d[0]),
                    part: ResultPart::Drift(
                        usize::from(o - offset::DRIFT),
                        f64::from(drift) * 1e-6,
                        f64::from(sigma) * 1e-6,
                    ),
                });
            }
            _ => return None,
        };
        Some(CanResultPart { seq16, part })
    }

    fn message(&mut self, t: MsgType, p: &[u8], seq: u32, index: u64) -> Option<Event> {
        match read_payload(t, p) {
            Ok(message) => {
                self.counters.frames += 1;
                Some(Event::Frame(Frame { seq, message }))
            }
            Err(error) => {
                self.counters.payload_errors += 1;
                Some(Event::Error(DecodeError {
                    offset: index,
                    len: 1,
                    kind: DecodeErrorKind::Payload {
                        msg_type: t,
                        seq,
                        error,
                    },
                }))
            }
        }
    }

    fn board_info_chunk(&mut self, d: &[u8; 8], index: u64) -> Option<Event> {
        let k = usize::from(d[0]);
        let max_chunks = (BOARD_INFO_FIXED + 8 * MAX_GYROS).div_ceil(6);
        if k >= max_chunks {
            self.counters.frames_orphaned += 1;
            return None;
        }
        if k == 0 {
            self.info = [0; INFO_MAX];
            self.info_have = 0;
        }
        self.info[6 * k..6 * k + 6].copy_from_slice(&d[1..7]);
        self.info_have |= 1 << k;
        if self.info_have & 0b1111 != 0b1111 {
            return None;
        }
        let n = usize::from(self.info[19]);
        let len = BOARD_INFO_FIXED + 8 * n;
        let chunks = len.div_ceil(6);
        if chunks > max_chunks || self.info_have != (1u64 << chunks) - 1 {
            return None;
        }
        self.info_have = 0;
        let payload = self.info;
        self.message(MsgType::BoardInfo, &payload[..len], 0, index)
    }

    fn drop_incomplete(&mut self) {
        if let Some(a) = self.cur.take() {
            self.counters.samples_incomplete += 1;
            self.counters.frames_orphaned += a.frames;
        }
    }

    fn finish_sample(&mut self) -> Option<Event> {
        let a = self.cur.as_ref()?;
        if !a.complete() {
            return None;
        }
        let a = self.cur.take().expect("checked above");
        let seq = self.track(a.seq16)?;
        self.counters.frames += 1;
        Some(Event::Frame(Frame {
            seq,
            message: Message::Sample(Sample {
                tick: a.tick,
                counts: Counts::from_slice(&a.counts[..a.n]).expect("n <= 32"),
                temperature_centi_c: a.temperature_centi_c,
            }),
        }))
    }

    /// Unwraps the 16-bit sequence number and counts gaps, duplicates, late frames and
    /// restarts ([`super::seq::SeqTracker`]); `None` for a duplicate.
    fn track(&mut self, seq16: u16) -> Option<u32> {
        let full = match self.seq.last() {
            None => u32::from(seq16),
            Some(last) => {
                let d = seq16.wrapping_sub(last as u16);
                let back = 0x1_0000 - u32::from(d);
                if d < 0x8000 {
                    last.wrapping_add(u32::from(d))
                } else if back < super::seq::WINDOW {
                    last.wrapping_sub(back)
                } else {
                    // Far behind: the board started again; its counter starts here.
                    u32::from(seq16)
                }
            }
        };
        self.seq.track(full, &mut self.counters).then_some(full)
    }

    /// What the last sample's sequence number said (in order, after a gap, late, restart).
    pub fn seq_status(&self) -> super::seq::SeqStatus {
        self.seq.status()
    }
}

/// Bits one classic CAN frame occupies on the bus, bit stuffing counted exactly: start of
/// frame to the end of the CRC field stuffed (a complementary bit after five equal ones), then
/// the CRC delimiter, the ACK slot and delimiter, 7 end-of-frame bits and the 3-bit
/// interframe space. An 8-byte frame with an 11-bit identifier: 111 bits unstuffed, at most
/// 135 ([`MAX_FRAME_BITS_8`]).
pub fn frame_bits(f: &CanFrame) -> u32 {
    // At most 118 bits before stuffing (an extended 8-byte frame).
    let mut bits: heapless::Vec<bool, 128> = heapless::Vec::new();
    let put = |v: u32, n: u32, bits: &mut heapless::Vec<bool, 128>| {
        for k in (0..n).rev() {
            let _ = bits.push(v >> k & 1 == 1);
        }
    };
    put(0, 1, &mut bits); // SOF
    if f.extended {
        put(f.id >> 18, 11, &mut bits);
        put(1, 1, &mut bits); // SRR
        put(1, 1, &mut bits); // IDE
        put(f.id & 0x3FFFF, 18, &mut bits);
        put(u32::from(f.remote), 1, &mut bits); // RTR
        put(0, 2, &mut bits); // r1, r0
    } else {
        put(f.id & 0x7FF, 11, &mut bits);
        put(u32::from(f.remote), 1, &mut bits); // RTR
        put(0, 2, &mut bits); // IDE, r0
    }
    let len = f.len.min(8);
    put(u32::from(len), 4, &mut bits);
    if !f.remote {
        for &b in &f.data[..usize::from(len)] {
            put(u32::from(b), 8, &mut bits);
        }
    }
    // CRC-15/CAN: polynomial 0x4599 over every bit so far.
    let mut crc: u16 = 0;
    for &b in &bits {
        let next = (crc >> 14 & 1 == 1) ^ b;
        crc = (crc << 1) & 0x7FFF;
        if next {
            crc ^= 0x4599;
        }
    }
    put(u32::from(crc), 15, &mut bits);
    let mut stuffed = 0u32;
    let (mut last, mut run) = (None, 0u32);
    for &b in &bits {
        if Some(b) == last {
            run += 1;
        } else {
            last = Some(b);
            run = 1;
        }
        if run == 5 {
            // The stuff bit is the complement, and starts the next run.
            stuffed += 1;
            last = Some(!b);
            run = 1;
        }
    }
    bits.len() as u32 + stuffed + 1 + 2 + 7 + 3
}

/// Unstuffed bits of an 8-byte frame with an 11-bit identifier, interframe space included.
pub const MIN_FRAME_BITS_8: u32 = 111;
/// The most bits an 8-byte frame with an 11-bit identifier can take (worst-case stuffing).
pub const MAX_FRAME_BITS_8: u32 = 135;

/// Frames per sample a board of `n` gyros sends: a sync, `ceil(n / 2)` data frames and a
/// temperature frame when it reports temperature.
pub fn board_frames_per_sample(n: usize, temperature: bool) -> u32 {
    1 + n.div_ceil(2) as u32 + u32::from(temperature)
}

/// The bus load, bits per second as (unstuffed, worst-case stuffing), of a board of `n`
/// gyros at `rate_hz` and of the host's results at `results_hz` (2 + `n` frames each: a
/// result, its sigma and a drift per gyro). Every frame is 8 data bytes.
pub fn bus_load_bps(n: usize, temperature: bool, rate_hz: f64, results_hz: f64) -> (f64, f64) {
    let frames =
        f64::from(board_frames_per_sample(n, temperature)) * rate_hz + (2 + n) as f64 * results_hz;
    (
        frames * f64::from(MIN_FRAME_BITS_8),
        frames * f64::from(MAX_FRAME_BITS_8),
    )
}

#[cfg(test)]
mod tests {

    #[test]
    fn frame_bits_count_the_stuffing_exactly() {
        let frame = |id: u32, data: [u8; 8]| CanFrame {
            id,
            extended: false,
            remote: false,
            len: 8,
            data,
        };
        // Alternating bits need no stuffing; SOF..CRC of an 8-byte base frame is 98 bits.
        let b = frame_bits(&frame(0x555, [0x55; 8]));
        assert!(
            (MIN_FRAME_BITS_8..=MIN_FRAME_BITS_8 + 4).contains(&b),
            "{b}"
        );
        // All zeros: a stuff bit after every 5 equal bits of the long zero runs.
        let z = frame_bits(&frame(0, [0; 8]));
        assert!(z > 125 && z <= MAX_FRAME_BITS_8, "{z}");
        // Every frame lies within the bounds SPEC section 7 uses.
        for id in [0x100, 0x102, 0x110, 0x7FF] {
            for d in [[0xFF; 8], [0x0F; 8], [1, 2, 3, 4, 5, 6, 7, 8]] {
                let n = frame_bits(&frame(id, d));
                assert!(
                    (MIN_FRAME_BITS_8..=MAX_FRAME_BITS_8).contains(&n),
                    "{id:#x} {d:?}: {n}"
                );
            }
        }
        // The table's first row: N = 3 with temperature at 1 kHz, results at 1 kHz.
        let (lo, hi) = bus_load_bps(3, true, 1000.0, 1000.0);
        assert_eq!((lo, hi), (999_000.0, 1_215_000.0));
    }
    use super::*;
    use crate::{
        Ack, AckStatus, BoardInfo, ChannelInfo, Command, GyroEstimate, Level, Polarity, Status,
    };

    fn sample(n: usize, tick: u32, temp: Option<i16>) -> Sample {
        let counts: Vec<i32> = (0..n as i32).map(|i| 8_000_000 + 1234 * i).collect();
        Sample {
            tick,
            counts: Counts::from_slice(&counts).unwrap(),
            temperature_centi_c: temp,
        }
    }

    fn decode_all(dec: &mut CanDecoder, frames: &[CanFrame]) -> Vec<Event> {
        frames.iter().filter_map(|f| dec.push(f)).collect()
    }

    #[test]
    fn crc8_check_value() {
        assert_eq!(crc8(b"123456789"), 0x4B);
    }

    #[test]
    fn samples_round_trip_for_every_n() {
        for n in 1..=MAX_GYROS {
            let mut enc = CanEncoder::new(DEFAULT_BASE_ID);
            let mut dec = CanDecoder::new(DEFAULT_BASE_ID);
            let s = sample(n, 77 + n as u32, (n % 2 == 0).then_some(-1234));
            let mut frames = Vec::new();
            enc.encode(&Message::Sample(s), &mut frames);
            assert_eq!(frames.len(), 1 + n.div_ceil(2) + usize::from(n % 2 == 0));
            let ev = decode_all(&mut dec, &frames);
            assert_eq!(
                ev,
                [Event::Frame(Frame {
                    seq: 0,
                    message: Message::Sample(s)
                })]
            );
        }
    }

    #[test]
    fn signed_counts_round_trip() {
        let mut s = sample(3, 5, None);
        s.counts = Counts::from_slice(&[-8_388_608, -1, 8_388_607]).unwrap();
        let mut enc = CanEncoder::new(0x200);
        let mut dec = CanDecoder::new(0x200);
        let mut frames = Vec::new();
        enc.encode(&Message::Sample(s), &mut frames);
        let ev = decode_all(&mut dec, &frames);
        assert_eq!(
            ev,
            [Event::Frame(Frame {
                seq: 0,
                message: Message::Sample(s)
            })]
        );
    }

    #[test]
    fn board_info_command_ack_status_round_trip() {
        let info = BoardInfo {
            serial: crate::bounded("CAN-SIM-1"),
            firmware: [1, 2, 3],
            sample_rate_hz: 1000,
            tick_rate_hz: 1_000_000,
            adc_bits: 24,
            polarity: Polarity::Unipolar,
            has_temperature: false,
            vref_v: 5.0,
            channels: [ChannelInfo {
                scale_factor_mv_per_dps: 4.3759,
                null_v: 2.5,
            }; 5]
                .into_iter()
                .collect(),
        };
        let mut enc = CanEncoder::new(DEFAULT_BASE_ID);
        let mut dec = CanDecoder::new(DEFAULT_BASE_ID);
        let mut frames = Vec::new();
        enc.encode(&Message::BoardInfo(info.clone()), &mut frames);
        assert_eq!(frames.len(), (36usize + 40).div_ceil(6));
        let c = enc.encode(&Message::Command(Command::SetRate { hz: 500 }), &mut frames);
        assert_eq!(c, 0);
        let ack = Ack {
            command_seq: 7,
            command: 3,
            status: AckStatus::BadArgument,
        };
        enc.encode(&Message::Ack(ack), &mut frames);
        let st = Status {
            level: Level::Warning,
            code: 513,
            text: crate::heapless::String::new(),
        };
        enc.encode(&Message::Status(st.clone()), &mut frames);
        let ev = decode_all(&mut dec, &frames);
        assert_eq!(
            ev,
            [
                Event::Frame(Frame {
                    seq: 0,
                    message: Message::BoardInfo(info)
                }),
                Event::Frame(Frame {
                    seq: 0,
                    message: Message::Command(Command::SetRate { hz: 500 })
                }),
                Event::Frame(Frame {
                    seq: 7,
                    message: Message::Ack(ack)
                }),
                Event::Frame(Frame {
                    seq: 0,
                    message: Message::Status(st)
                }),
            ]
        );
    }

    #[test]
    fn results_reach_the_board_side() {
        let r = ResultMsg {
            sample_seq: 0x1_2345,
            fused_rate_dps: -12.5,
            fused_sigma_dps: 0.001,
            gyros: [GyroEstimate {
                drift_dps: 0.0125,
                drift_sigma_dps: 0.0001,
            }; 3]
                .into_iter()
                .collect(),
        };
        let mut enc = CanEncoder::new(DEFAULT_BASE_ID);
        let dec = CanDecoder::new(DEFAULT_BASE_ID);
        let mut frames = Vec::new();
        assert_eq!(enc.encode(&Message::Result(r), &mut frames), 0x1_2345);
        let parts: Vec<CanResultPart> = frames.iter().filter_map(|f| dec.result_part(f)).collect();
        assert_eq!(parts.len(), 5);
        assert_eq!(parts[0].seq16, 0x2345);
        assert!(matches!(parts[0].part, ResultPart::Rate(v) if (v + 12.5).abs() < 1e-6));
        assert!(matches!(parts[1].part, ResultPart::Sigma(v) if (v - 0.001).abs() < 1e-6));
        assert_eq!(parts[2].seq16, 0x45);
        assert!(
            matches!(parts[4].part, ResultPart::Drift(2, d, s) if (d - 0.0125).abs() < 1e-6 && (s - 1e-4).abs() < 1e-6)
        );
    }

    #[test]
    fn a_lost_data_frame_drops_one_sample_and_counts_it() {
        let mut enc = CanEncoder::new(DEFAULT_BASE_ID);
        let mut dec = CanDecoder::new(DEFAULT_BASE_ID);
        let mut frames = Vec::new();
        for k in 0..4 {
            enc.encode(&Message::Sample(sample(3, k, None)), &mut frames);
        }
        frames.remove(4); // sample 1's first data frame
        let ev = decode_all(&mut dec, &frames);
        let seqs: Vec<u32> = ev
            .iter()
            .map(|e| match e {
                Event::Frame(f) => f.seq,
                Event::Error(e) => panic!("{e:?}"),
            })
            .collect();
        assert_eq!(seqs, [0, 2, 3]);
        let c = dec.counters();
        assert_eq!(c.samples_incomplete, 1);
        assert_eq!(c.frames_orphaned, 2);
        assert_eq!((c.seq_gaps, c.frames_lost), (1, 1));
    }

    #[test]
    fn a_corrupted_frame_is_a_crc_error_never_a_sample() {
        let mut enc = CanEncoder::new(DEFAULT_BASE_ID);
        let mut dec = CanDecoder::new(DEFAULT_BASE_ID);
        let mut frames = Vec::new();
        enc.encode(&Message::Sample(sample(3, 9, None)), &mut frames);
        frames[1].data[2] ^= 0x10;
        let ev = decode_all(&mut dec, &frames);
        assert!(matches!(
            ev[..],
            [Event::Error(DecodeError {
                offset: 1,
                kind: DecodeErrorKind::Crc { .. },
                ..
            })]
        ));
        // Misrouted: the same bytes on another identifier fail too.
        let mut f = frames[0];
        f.id += 1;
        assert!(matches!(dec.push(&f), Some(Event::Error(_))));
        assert_eq!(dec.counters().crc_errors, 2);
    }

    #[test]
    fn foreign_frames_are_counted_and_ignored() {
        let mut dec = CanDecoder::new(DEFAULT_BASE_ID);
        assert_eq!(dec.push(&CanFrame::new(0x7DF, &[2, 1, 0]).unwrap()), None);
        assert_eq!(dec.push(&CanFrame::new(0x102, &[0; 4]).unwrap()), None);
        assert_eq!(dec.counters().foreign_frames, 2);
    }

    #[test]
    fn sequence_numbers_unwrap_past_16_bits() {
        let mut enc = CanEncoder::new(DEFAULT_BASE_ID);
        enc.next_sample_seq = 0xFFFE;
        let mut dec = CanDecoder::new(DEFAULT_BASE_ID);
        let mut frames = Vec::new();
        for k in 0..4 {
            enc.encode(&Message::Sample(sample(2, k, None)), &mut frames);
        }
        let seqs: Vec<u32> = decode_all(&mut dec, &frames)
            .iter()
            .map(|e| match e {
                Event::Frame(f) => f.seq,
                Event::Error(e) => panic!("{e:?}"),
            })
            .collect();
        assert_eq!(seqs, [0xFFFE, 0xFFFF, 0x1_0000, 0x1_0001]);
        assert_eq!(dec.counters().seq_gaps, 0);
    }
}
