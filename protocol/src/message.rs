//! Typed messages of protocol v1 and their payload layouts (all little-endian).
//!
//! Byte tables: `protocol/SPEC.md`, section "Messages".

use super::MAX_GYROS;

/// Message type byte (header byte 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum MsgType {
    /// Board -> host: who the board is and how to read its samples.
    BoardInfo = 0x01,
    /// Board -> host: one instant of all N raw ADC values.
    Sample = 0x02,
    /// Host -> board: fused rate and per-gyro drift estimates for one sample.
    Result = 0x03,
    /// Host -> board: start, stop, set rate, request info.
    Command = 0x04,
    /// Board -> host: acknowledgement (or refusal) of a command.
    Ack = 0x05,
    /// Board -> host: status or error report.
    Status = 0x06,
}

impl MsgType {
    /// The type for a header byte, if known.
    pub fn from_byte(b: u8) -> Option<MsgType> {
        Some(match b {
            0x01 => MsgType::BoardInfo,
            0x02 => MsgType::Sample,
            0x03 => MsgType::Result,
            0x04 => MsgType::Command,
            0x05 => MsgType::Ack,
            0x06 => MsgType::Status,
            _ => return None,
        })
    }

    /// Lower-case name as used in SPEC.md and the test vectors.
    pub fn name(self) -> &'static str {
        match self {
            MsgType::BoardInfo => "board_info",
            MsgType::Sample => "sample",
            MsgType::Result => "result",
            MsgType::Command => "command",
            MsgType::Ack => "ack",
            MsgType::Status => "status",
        }
    }
}

/// How the ADC maps counts to volts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "lowercase"))]
pub enum Polarity {
    /// counts in 0 .. 2^bits; V = counts * V_ref / 2^bits.
    Unipolar,
    /// two's-complement counts in -2^(bits-1) .. 2^(bits-1); V = counts * V_ref / 2^(bits-1).
    Bipolar,
}

/// Raw ADC counts of one instant, one per gyro (at most [`MAX_GYROS`]), without allocation.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct Counts {
    n: u8,
    values: [i32; MAX_GYROS],
}

impl Counts {
    /// Counts from a slice; `None` when longer than [`MAX_GYROS`].
    pub fn from_slice(values: &[i32]) -> Option<Counts> {
        if values.len() > MAX_GYROS {
            return None;
        }
        let mut c = Counts {
            n: values.len() as u8,
            values: [0; MAX_GYROS],
        };
        c.values[..values.len()].copy_from_slice(values);
        Some(c)
    }

    /// The counts, one per gyro (ADC LSBs).
    pub fn as_slice(&self) -> &[i32] {
        &self.values[..self.n as usize]
    }

    /// Number of gyros.
    pub fn len(&self) -> usize {
        self.n as usize
    }

    /// True when there are no channels.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }
}

impl core::fmt::Debug for Counts {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        self.as_slice().fmt(f)
    }
}

/// Factory calibration of one channel as the board reports it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChannelInfo {
    /// Scale factor in mV per deg/s.
    pub scale_factor_mv_per_dps: f32,
    /// Output voltage at zero rate, in volts.
    pub null_v: f32,
}

/// Board description sent by the board (type 0x01).
#[derive(Debug, Clone, PartialEq)]
pub struct BoardInfo {
    /// Serial number / id, ASCII, at most 16 bytes.
    pub serial: heapless::String<SERIAL_LEN>,
    /// Firmware version (major, minor, patch).
    pub firmware: [u8; 3],
    /// Sample rate in Hz.
    pub sample_rate_hz: u32,
    /// Rate of the board's free-running tick counter, in Hz (ticks per second).
    pub tick_rate_hz: u32,
    /// ADC resolution in bits (8 ..= 24).
    pub adc_bits: u8,
    /// ADC polarity.
    pub polarity: Polarity,
    /// True when samples carry a temperature.
    pub has_temperature: bool,
    /// ADC reference voltage in volts.
    pub vref_v: f32,
    /// Factory calibration per channel (the number of gyros is its length).
    pub channels: heapless::Vec<ChannelInfo, MAX_GYROS>,
}

/// One instant of all channels (type 0x02).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Board tick counter at the instant of sampling (wraps at 2^32).
    pub tick: u32,
    /// Raw ADC counts, one per gyro (24-bit on the wire).
    pub counts: Counts,
    /// Board temperature in hundredths of a degree Celsius, if the board measures it.
    pub temperature_centi_c: Option<i16>,
}

impl Sample {
    /// A sample with no channels, tick 0 and no temperature (a slot to parse into).
    pub const EMPTY: Sample = Sample {
        tick: 0,
        counts: Counts {
            n: 0,
            values: [0; MAX_GYROS],
        },
        temperature_centi_c: None,
    };
}

/// Estimate of one gyro in a result frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GyroEstimate {
    /// Estimated drift (bias) of this gyro, in deg/s.
    pub drift_dps: f32,
    /// One-sigma uncertainty of the drift estimate, in deg/s.
    pub drift_sigma_dps: f32,
}

/// Estimator output sent back to the board (type 0x03).
#[derive(Debug, Clone, PartialEq)]
pub struct ResultMsg {
    /// Sequence number of the sample frame this result answers.
    pub sample_seq: u32,
    /// Fused angular rate in deg/s.
    pub fused_rate_dps: f32,
    /// One-sigma uncertainty of the fused rate, in deg/s.
    pub fused_sigma_dps: f32,
    /// Per-gyro drift estimates.
    pub gyros: heapless::Vec<GyroEstimate, MAX_GYROS>,
}

/// Commands from the host (type 0x04).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Command {
    /// Start streaming samples.
    Start,
    /// Stop streaming samples.
    Stop,
    /// Change the sample rate (Hz).
    SetRate {
        /// New sample rate in Hz.
        hz: u32,
    },
    /// Ask for a [`BoardInfo`] frame.
    RequestInfo,
}

impl Command {
    /// Command code on the wire.
    pub fn code(self) -> u8 {
        match self {
            Command::Start => 1,
            Command::Stop => 2,
            Command::SetRate { .. } => 3,
            Command::RequestInfo => 4,
        }
    }
}

/// Which command an [`Ack`] answers, by its code on the wire.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommandKind {
    /// [`Command::Start`] (code 1).
    Start,
    /// [`Command::Stop`] (code 2).
    Stop,
    /// [`Command::SetRate`] (code 3).
    SetRate,
    /// [`Command::RequestInfo`] (code 4).
    RequestInfo,
}

impl CommandKind {
    /// The command of a wire code, if it is one.
    pub fn from_code(c: u8) -> Option<CommandKind> {
        Some(match c {
            1 => CommandKind::Start,
            2 => CommandKind::Stop,
            3 => CommandKind::SetRate,
            4 => CommandKind::RequestInfo,
            _ => return None,
        })
    }
}

impl AckStatus {
    /// For people: `ok`, `unknown command`, `bad argument`, `busy`.
    pub fn name(self) -> &'static str {
        match self {
            AckStatus::Ok => "ok",
            AckStatus::UnknownCommand => "unknown command",
            AckStatus::BadArgument => "bad argument",
            AckStatus::Busy => "busy",
        }
    }
}

impl Level {
    /// For people: `info`, `warning`, `error`.
    pub fn name(self) -> &'static str {
        match self {
            Level::Info => "info",
            Level::Warning => "warning",
            Level::Error => "error",
        }
    }
}

/// Outcome of a command in an [`Ack`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AckStatus {
    /// Done.
    Ok,
    /// Refused: unknown command code.
    UnknownCommand,
    /// Refused: argument out of range.
    BadArgument,
    /// Refused: not possible in the current state.
    Busy,
}

impl AckStatus {
    fn code(self) -> u8 {
        match self {
            AckStatus::Ok => 0,
            AckStatus::UnknownCommand => 1,
            AckStatus::BadArgument => 2,
            AckStatus::Busy => 3,
        }
    }
    fn from_code(c: u8) -> Option<AckStatus> {
        Some(match c {
            0 => AckStatus::Ok,
            1 => AckStatus::UnknownCommand,
            2 => AckStatus::BadArgument,
            3 => AckStatus::Busy,
            _ => return None,
        })
    }
}

/// Acknowledgement of a command frame (type 0x05).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Ack {
    /// Sequence number of the command frame being answered.
    pub command_seq: u32,
    /// Command code being answered (see [`Command::code`]).
    pub command: u8,
    /// Outcome.
    pub status: AckStatus,
}

impl Ack {
    /// The command answered, when its code is one of ours.
    pub fn answers(&self) -> Option<CommandKind> {
        CommandKind::from_code(self.command)
    }
}

/// Severity of a [`Status`] report.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Level {
    /// Informational.
    Info,
    /// Something degraded.
    Warning,
    /// Something failed.
    Error,
}

/// Status or error report from the board (type 0x06).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Status {
    /// Severity.
    pub level: Level,
    /// Board-defined code.
    pub code: u16,
    /// Human-readable text, UTF-8, at most 64 bytes.
    pub text: heapless::String<MAX_STATUS_TEXT>,
}

/// Any message of protocol v1.
#[derive(Debug, Clone, PartialEq)]
pub enum Message {
    /// See [`BoardInfo`].
    BoardInfo(BoardInfo),
    /// See [`Sample`].
    Sample(Sample),
    /// See [`ResultMsg`].
    Result(ResultMsg),
    /// See [`Command`].
    Command(Command),
    /// See [`Ack`].
    Ack(Ack),
    /// See [`Status`].
    Status(Status),
}

impl Message {
    /// The message's type byte.
    pub fn msg_type(&self) -> MsgType {
        match self {
            Message::BoardInfo(_) => MsgType::BoardInfo,
            Message::Sample(_) => MsgType::Sample,
            Message::Result(_) => MsgType::Result,
            Message::Command(_) => MsgType::Command,
            Message::Ack(_) => MsgType::Ack,
            Message::Status(_) => MsgType::Status,
        }
    }
}

/// Serial field length in [`BoardInfo`], bytes.
pub const SERIAL_LEN: usize = 16;
/// Fixed part of a [`BoardInfo`] payload, bytes (then 8 per channel).
pub const BOARD_INFO_FIXED: usize = 36;
/// Fixed part of a [`Sample`] payload, bytes (then 3 per channel, then 2 if temperature).
pub const SAMPLE_FIXED: usize = 6;
/// Fixed part of a [`ResultMsg`] payload, bytes (then 8 per channel).
pub const RESULT_FIXED: usize = 16;
/// Length of a command payload, bytes.
pub const COMMAND_LEN: usize = 8;
/// Length of an ack payload, bytes.
pub const ACK_LEN: usize = 8;
/// Longest status text, bytes.
pub const MAX_STATUS_TEXT: usize = 64;

/// Sample flag bit 0: a temperature follows the counts.
pub const SAMPLE_FLAG_TEMPERATURE: u8 = 0x01;
/// Sample flag bit 1: counts are two's-complement (bipolar ADC).
pub const SAMPLE_FLAG_SIGNED: u8 = 0x02;

/// Why a payload was refused. `field` names the offending field as in SPEC.md.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PayloadError {
    /// The payload length does not fit the type.
    Length {
        /// Length received, bytes.
        len: usize,
        /// What the type requires.
        expected: ErrText,
    },
    /// A field holds a value outside its range.
    Field {
        /// Field name as in SPEC.md.
        field: &'static str,
        /// What is wrong.
        reason: ErrText,
    },
    /// A command whose code this receiver does not know (a board answers it with an ack
    /// of status 1, unknown command).
    UnknownCommand {
        /// The command code received.
        code: u8,
    },
}

fn le_u32(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}
fn le_f32(b: &[u8], at: usize) -> f32 {
    f32::from_bits(le_u32(b, at))
}
/// `s` cut to at most `N` bytes at a character boundary: for the bounded text fields
/// ([`BoardInfo::serial`], [`Status::text`]).
pub fn bounded<const N: usize>(s: &str) -> heapless::String<N> {
    let mut end = s.len().min(N);
    while !s.is_char_boundary(end) {
        end -= 1;
    }
    let mut out = heapless::String::new();
    let _ = out.push_str(&s[..end]); // fits: end <= N
    out
}

/// The text of a [`PayloadError`]: at most 64 bytes (longer is cut).
pub type ErrText = heapless::String<64>;

/// Formats into an [`ErrText`] (no allocation).
macro_rules! txt {
    ($($a:tt)*) => {{
        let mut s = ErrText::new();
        let _ = core::fmt::Write::write_fmt(&mut s, format_args!($($a)*));
        s
    }};
}

fn field(field: &'static str, reason: ErrText) -> PayloadError {
    PayloadError::Field { field, reason }
}
fn length(len: usize, expected: ErrText) -> PayloadError {
    PayloadError::Length { len, expected }
}

/// `text` as a bounded string, or the field error when it is not UTF-8.
fn utf8<const N: usize>(
    name: &'static str,
    bytes: &[u8],
) -> Result<heapless::String<N>, PayloadError> {
    let text = core::str::from_utf8(bytes).map_err(|_| field(name, txt!("not UTF-8")))?;
    let mut out = heapless::String::new();
    out.push_str(text)
        .map_err(|_| field(name, txt!("longer than {N} bytes")))?;
    Ok(out)
}

/// Appends the payload of `msg` to `out`. Panics on values a decoder would refuse (more than
/// [`MAX_GYROS`] channels, a serial over 16 bytes, a status text over 64 bytes).
pub fn write_payload(msg: &Message, out: &mut impl crate::ByteBuf) {
    match msg {
        Message::BoardInfo(b) => {
            assert!(b.serial.len() <= SERIAL_LEN, "serial longer than 16 bytes");
            assert!(b.channels.len() <= MAX_GYROS, "too many channels");
            let mut serial = [0u8; SERIAL_LEN];
            serial[..b.serial.len()].copy_from_slice(b.serial.as_bytes());
            out.extend_from_slice(&serial);
            out.extend_from_slice(&b.firmware);
            out.push(b.channels.len() as u8);
            out.extend_from_slice(&b.sample_rate_hz.to_le_bytes());
            out.extend_from_slice(&b.tick_rate_hz.to_le_bytes());
            out.push(b.adc_bits);
            out.push(match b.polarity {
                Polarity::Unipolar => 0,
                Polarity::Bipolar => 1,
            });
            out.push(u8::from(b.has_temperature));
            out.push(0);
            out.extend_from_slice(&b.vref_v.to_le_bytes());
            for c in &b.channels {
                out.extend_from_slice(&c.scale_factor_mv_per_dps.to_le_bytes());
                out.extend_from_slice(&c.null_v.to_le_bytes());
            }
        }
        Message::Sample(s) => {
            out.extend_from_slice(&s.tick.to_le_bytes());
            out.push(s.counts.len() as u8);
            let signed = s.counts.as_slice().iter().any(|&c| c < 0);
            let mut flags = 0;
            if s.temperature_centi_c.is_some() {
                flags |= SAMPLE_FLAG_TEMPERATURE;
            }
            if signed {
                flags |= SAMPLE_FLAG_SIGNED;
            }
            out.push(flags);
            for &c in s.counts.as_slice() {
                let b = c.to_le_bytes();
                out.extend_from_slice(&b[..3]);
            }
            if let Some(t) = s.temperature_centi_c {
                out.extend_from_slice(&t.to_le_bytes());
            }
        }
        Message::Result(r) => {
            assert!(r.gyros.len() <= MAX_GYROS, "too many channels");
            out.extend_from_slice(&r.sample_seq.to_le_bytes());
            out.extend_from_slice(&r.fused_rate_dps.to_le_bytes());
            out.extend_from_slice(&r.fused_sigma_dps.to_le_bytes());
            out.push(r.gyros.len() as u8);
            out.extend_from_slice(&[0, 0, 0]);
            for g in &r.gyros {
                out.extend_from_slice(&g.drift_dps.to_le_bytes());
                out.extend_from_slice(&g.drift_sigma_dps.to_le_bytes());
            }
        }
        Message::Command(c) => {
            out.push(c.code());
            out.extend_from_slice(&[0, 0, 0]);
            let arg = match c {
                Command::SetRate { hz } => *hz,
                _ => 0,
            };
            out.extend_from_slice(&arg.to_le_bytes());
        }
        Message::Ack(a) => {
            out.extend_from_slice(&a.command_seq.to_le_bytes());
            out.push(a.command);
            out.push(a.status.code());
            out.extend_from_slice(&[0, 0]);
        }
        Message::Status(s) => {
            assert!(s.text.len() <= MAX_STATUS_TEXT, "status text too long");
            out.push(match s.level {
                Level::Info => 0,
                Level::Warning => 1,
                Level::Error => 2,
            });
            out.push(0);
            out.extend_from_slice(&s.code.to_le_bytes());
            out.extend_from_slice(s.text.as_bytes());
        }
    }
}

/// Parses a sample payload into `out` in place (the decoder's hot path: no 140-byte move).
/// On error `out` may hold a partial sample.
pub fn read_sample_into(p: &[u8], out: &mut Sample) -> Result<(), PayloadError> {
    if p.len() < SAMPLE_FIXED {
        return Err(length(p.len(), txt!(">= {SAMPLE_FIXED}")));
    }
    let n = p[4] as usize;
    if n == 0 || n > MAX_GYROS {
        return Err(field("n", txt!("{n} not in 1..={MAX_GYROS}")));
    }
    let flags = p[5];
    if flags & !(SAMPLE_FLAG_TEMPERATURE | SAMPLE_FLAG_SIGNED) != 0 {
        return Err(field("flags", txt!("reserved bits set: {flags:#04x}")));
    }
    let temp = flags & SAMPLE_FLAG_TEMPERATURE != 0;
    let want = SAMPLE_FIXED + 3 * n + if temp { 2 } else { 0 };
    if p.len() != want {
        return Err(length(p.len(), txt!("{want} for n = {n}")));
    }
    let signed = flags & SAMPLE_FLAG_SIGNED != 0;
    let counts = &mut out.counts;
    // Channels past n stay zero, so that equal samples compare equal.
    let old_n = counts.n as usize;
    if old_n > n {
        counts.values[n..old_n].fill(0);
    }
    counts.n = n as u8;
    let raw = &p[SAMPLE_FIXED..SAMPLE_FIXED + 3 * n];
    // Two loops rather than a branch per value; the sign extension shifts the 24 bits to the
    // top of an i32 and back.
    if signed {
        for (v, b) in counts.values.iter_mut().zip(raw.chunks_exact(3)) {
            *v = (i32::from(b[0]) << 8 | i32::from(b[1]) << 16 | i32::from(b[2]) << 24) >> 8;
        }
    } else {
        for (v, b) in counts.values.iter_mut().zip(raw.chunks_exact(3)) {
            *v = i32::from(b[0]) | i32::from(b[1]) << 8 | i32::from(b[2]) << 16;
        }
    }
    out.temperature_centi_c = if temp {
        let at = SAMPLE_FIXED + 3 * n;
        Some(i16::from_le_bytes([p[at], p[at + 1]]))
    } else {
        None
    };
    out.tick = le_u32(p, 0);
    Ok(())
}

/// Parses a payload into `out`, reusing it in place when it already holds a sample and the
/// payload is one. On error `out` may be left changed.
pub fn read_payload_into(
    msg_type: MsgType,
    p: &[u8],
    out: &mut Message,
) -> Result<(), PayloadError> {
    if msg_type == MsgType::Sample
        && let Message::Sample(s) = out
    {
        return read_sample_into(p, s);
    }
    *out = read_payload(msg_type, p)?;
    Ok(())
}

/// Decodes the payload `p` of a frame of type `t`.
#[inline]
pub fn read_payload(t: MsgType, p: &[u8]) -> Result<Message, PayloadError> {
    match t {
        MsgType::BoardInfo => {
            if p.len() < BOARD_INFO_FIXED {
                return Err(length(p.len(), txt!(">= {BOARD_INFO_FIXED}")));
            }
            let n = p[19] as usize;
            if n == 0 || n > MAX_GYROS {
                return Err(field("n_gyros", txt!("{n} not in 1..={MAX_GYROS}")));
            }
            let want = BOARD_INFO_FIXED + 8 * n;
            if p.len() != want {
                return Err(length(p.len(), txt!("{want} for n_gyros = {n}")));
            }
            let serial_end = p[..SERIAL_LEN]
                .iter()
                .position(|&b| b == 0)
                .unwrap_or(SERIAL_LEN);
            let serial = utf8("serial", &p[..serial_end])?;
            let adc_bits = p[28];
            if !(8..=24).contains(&adc_bits) {
                return Err(field("adc_bits", txt!("{adc_bits} not in 8..=24")));
            }
            let polarity = match p[29] {
                0 => Polarity::Unipolar,
                1 => Polarity::Bipolar,
                x => return Err(field("polarity", txt!("{x} is neither 0 nor 1"))),
            };
            let sample_rate_hz = le_u32(p, 20);
            if sample_rate_hz == 0 {
                return Err(field("sample_rate_hz", txt!("zero")));
            }
            let tick_rate_hz = le_u32(p, 24);
            if tick_rate_hz == 0 {
                return Err(field("tick_rate_hz", txt!("zero")));
            }
            let vref_v = le_f32(p, 32);
            if !(vref_v.is_finite() && vref_v > 0.0) {
                return Err(field("vref_v", txt!("{vref_v} is not a positive voltage")));
            }
            let mut channels = heapless::Vec::new();
            for i in 0..n {
                let at = BOARD_INFO_FIXED + 8 * i;
                let sf = le_f32(p, at);
                let null_v = le_f32(p, at + 4);
                if !(sf.is_finite() && sf != 0.0) {
                    return Err(field("scale_factor_mv_per_dps", txt!("channel {i}: {sf}")));
                }
                if !null_v.is_finite() {
                    return Err(field("null_v", txt!("channel {i}: {null_v}")));
                }
                let _ = channels.push(ChannelInfo {
                    scale_factor_mv_per_dps: sf,
                    null_v,
                }); // n <= MAX_GYROS: always room
            }
            Ok(Message::BoardInfo(BoardInfo {
                serial,
                firmware: [p[16], p[17], p[18]],
                sample_rate_hz,
                tick_rate_hz,
                adc_bits,
                polarity,
                has_temperature: p[30] & 1 != 0,
                vref_v,
                channels,
            }))
        }
        MsgType::Sample => {
            let mut sample = Sample::EMPTY;
            read_sample_into(p, &mut sample)?;
            Ok(Message::Sample(sample))
        }
        MsgType::Result => {
            if p.len() < RESULT_FIXED {
                return Err(length(p.len(), txt!(">= {RESULT_FIXED}")));
            }
            let n = p[12] as usize;
            if n > MAX_GYROS {
                return Err(field("n", txt!("{n} > {MAX_GYROS}")));
            }
            let want = RESULT_FIXED + 8 * n;
            if p.len() != want {
                return Err(length(p.len(), txt!("{want} for n = {n}")));
            }
            let gyros = (0..n)
                .map(|i| {
                    let at = RESULT_FIXED + 8 * i;
                    GyroEstimate {
                        drift_dps: le_f32(p, at),
                        drift_sigma_dps: le_f32(p, at + 4),
                    }
                })
                .collect();
            Ok(Message::Result(ResultMsg {
                sample_seq: le_u32(p, 0),
                fused_rate_dps: le_f32(p, 4),
                fused_sigma_dps: le_f32(p, 8),
                gyros,
            }))
        }
        MsgType::Command => {
            if p.len() != COMMAND_LEN {
                return Err(length(p.len(), txt!("{COMMAND_LEN}")));
            }
            let arg = le_u32(p, 4);
            let c = match p[0] {
                1 => Command::Start,
                2 => Command::Stop,
                3 => Command::SetRate { hz: arg },
                4 => Command::RequestInfo,
                code => return Err(PayloadError::UnknownCommand { code }),
            };
            Ok(Message::Command(c))
        }
        MsgType::Ack => {
            if p.len() != ACK_LEN {
                return Err(length(p.len(), txt!("{ACK_LEN}")));
            }
            let status = AckStatus::from_code(p[5])
                .ok_or_else(|| field("status", txt!("unknown code {}", p[5])))?;
            Ok(Message::Ack(Ack {
                command_seq: le_u32(p, 0),
                command: p[4],
                status,
            }))
        }
        MsgType::Status => {
            if p.len() < 4 || p.len() > 4 + MAX_STATUS_TEXT {
                return Err(length(p.len(), txt!("4..={}", 4 + MAX_STATUS_TEXT)));
            }
            let level = match p[0] {
                0 => Level::Info,
                1 => Level::Warning,
                2 => Level::Error,
                x => return Err(field("level", txt!("unknown level {x}"))),
            };
            let text = utf8("text", &p[4..])?;
            Ok(Message::Status(Status {
                level,
                code: u16::from_le_bytes([p[2], p[3]]),
                text,
            }))
        }
    }
}
