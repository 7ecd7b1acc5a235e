//! SLCAN (Lawicel ASCII) over a serial line, without I/O (SPEC.md section 8): both the host
//! side (frames and acknowledgements from an adapter) and the adapter side (commands and frames
//! to transmit from a host) parse with [`parse_line`] (no_std), or from a byte stream with
//! `SlcanParser` (feature `std`).

use super::can::CanFrame;

/// Longest line accepted, bytes without the `\r` (a `T` frame with 8 bytes and a timestamp is
/// 30).
pub const MAX_LINE: usize = 64;

/// One line (or BEL) of SLCAN text.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Line {
    /// A frame (`t`, `T`, `r`, `R`), with the adapter's 16-bit millisecond timestamp when it
    /// sends one.
    Frame {
        /// The frame.
        frame: CanFrame,
        /// Timestamp, ms (wraps at 60 000 on most adapters).
        timestamp_ms: Option<u16>,
        /// Kernel receive time, UNIX ns: `@` + 16 hex digits after the frame, which
        /// gyrobridge 0.1's SocketCAN transport appended; read to replay its sessions
        /// (SPEC.md section 8).
        time_ns: Option<i64>,
    },
    /// An empty line: the `\r` that acknowledges a command.
    Ok,
    /// `\a` (BEL): the adapter refused a command.
    Bell,
    /// `z` or `Z`: a frame was queued for transmission.
    TxAck,
    /// `O`: open the channel.
    Open,
    /// `C`: close the channel.
    Close,
    /// `S0` .. `S8`: the bitrate index.
    Bitrate(u8),
    /// `Z0` / `Z1`: timestamps off / on.
    Timestamps(bool),
    /// `V` or `v`: version request.
    Version,
    /// `N`: serial number request.
    SerialNumber,
    /// `F`: status flags request.
    StatusFlags,
    /// `E` + 8 hex digits of the error class + 16 of data: a controller error frame, as the
    /// simulated adapter reports an injected bus fault (and gyrobridge 0.1's SocketCAN
    /// transport passed them on); not sent by real adapters.
    ErrorFrame {
        /// Error class bits (linux/can/error.h `CAN_ERR_*`, without `CAN_ERR_FLAG`).
        class: u32,
        /// The error frame's data bytes.
        data: [u8; 8],
    },
}

/// Error class bit of a bus-off (linux/can/error.h `CAN_ERR_BUSOFF`).
pub const CAN_ERR_BUSOFF: u32 = 0x40;
/// Error class bit of a controller restart (`CAN_ERR_RESTARTED`).
pub const CAN_ERR_RESTARTED: u32 = 0x100;

/// Bitrates of `S0` .. `S8`, bit/s.
pub const BITRATES: [u32; 9] = [
    10_000, 20_000, 50_000, 100_000, 125_000, 250_000, 500_000, 800_000, 1_000_000,
];

/// The `S` index of a bitrate, if it has one.
pub fn bitrate_index(bit_s: u32) -> Option<u8> {
    BITRATES.iter().position(|b| *b == bit_s).map(|i| i as u8)
}

/// A line that is not SLCAN: where it started in the stream and what it was.
#[cfg(feature = "std")]
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SlcanError {
    /// Stream offset of the line's first byte.
    pub offset: u64,
    /// The line (lossy UTF-8, at most [`MAX_LINE`] bytes).
    pub line: String,
    /// What is wrong.
    pub reason: &'static str,
}

#[cfg(feature = "std")]
impl std::fmt::Display for SlcanError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "SLCAN line at byte {}: {} ({:?})",
            self.offset, self.reason, self.line
        )
    }
}

/// Sans-IO line parser (feature `std`): [`push`](SlcanParser::push) bytes,
/// [`poll`](SlcanParser::poll) lines.
#[cfg(feature = "std")]
#[derive(Default)]
pub struct SlcanParser {
    buf: Vec<u8>,
    start: usize,
    base: u64,
    /// Lines refused so far.
    pub errors: u64,
    /// Lines parsed so far.
    pub lines: u64,
    /// Stream offset of the last line returned.
    pub last_offset: u64,
}

fn hex(b: u8) -> Option<u32> {
    match b {
        b'0'..=b'9' => Some(u32::from(b - b'0')),
        b'A'..=b'F' => Some(u32::from(b - b'A' + 10)),
        b'a'..=b'f' => Some(u32::from(b - b'a' + 10)),
        _ => None,
    }
}

fn hex_n(s: &[u8]) -> Option<u32> {
    s.iter().try_fold(0u32, |acc, &b| Some(acc << 4 | hex(b)?))
}

/// Parses one line (without its `\r`).
pub fn parse_line(l: &[u8]) -> Result<Line, &'static str> {
    if let Some(at) = memchr::memchr(b'@', l) {
        let t = &l[at + 1..];
        if t.len() != 16 {
            return Err("receive time is not 16 hex digits");
        }
        let hi = hex_n(&t[..8]).ok_or("receive time is not hex")?;
        let lo = hex_n(&t[8..]).ok_or("receive time is not hex")?;
        let ns = (u64::from(hi) << 32 | u64::from(lo)) as i64;
        return match parse_line(&l[..at])? {
            Line::Frame {
                frame,
                timestamp_ms,
                ..
            } => Ok(Line::Frame {
                frame,
                timestamp_ms,
                time_ns: Some(ns),
            }),
            _ => Err("a receive time after something that is not a frame"),
        };
    }
    let Some(&first) = l.first() else {
        return Ok(Line::Ok);
    };
    let rest = &l[1..];
    match first {
        b't' | b'T' | b'r' | b'R' => {
            let extended = first.is_ascii_uppercase();
            let remote = first == b'r' || first == b'R';
            let id_len = if extended { 8 } else { 3 };
            if rest.len() < id_len + 1 {
                return Err("frame line too short");
            }
            let id = hex_n(&rest[..id_len]).ok_or("identifier is not hex")?;
            if (!extended && id > 0x7FF) || id > 0x1FFF_FFFF {
                return Err("identifier out of range");
            }
            let len = hex(rest[id_len]).ok_or("DLC is not a hex digit")? as usize;
            if len > 8 {
                return Err("DLC over 8");
            }
            let data_hex = if remote { 0 } else { 2 * len };
            let after = &rest[id_len + 1..];
            if after.len() != data_hex && after.len() != data_hex + 4 {
                return Err("data length does not match the DLC");
            }
            let mut data = [0u8; 8];
            if !remote {
                for (i, d) in data.iter_mut().enumerate().take(len) {
                    *d = hex_n(&after[2 * i..2 * i + 2]).ok_or("data is not hex")? as u8;
                }
            }
            let timestamp_ms = if after.len() == data_hex + 4 {
                Some(hex_n(&after[data_hex..]).ok_or("timestamp is not hex")? as u16)
            } else {
                None
            };
            Ok(Line::Frame {
                frame: CanFrame {
                    id,
                    extended,
                    remote,
                    len: len as u8,
                    data,
                },
                timestamp_ms,
                time_ns: None,
            })
        }
        b'z' if rest.is_empty() => Ok(Line::TxAck),
        b'Z' if rest.is_empty() => Ok(Line::TxAck),
        b'Z' if rest == b"0" || rest == b"1" => Ok(Line::Timestamps(rest == b"1")),
        b'O' if rest.is_empty() => Ok(Line::Open),
        b'C' if rest.is_empty() => Ok(Line::Close),
        b'S' if rest.len() == 1 && (b'0'..=b'8').contains(&rest[0]) => {
            Ok(Line::Bitrate(rest[0] - b'0'))
        }
        b'E' if rest.len() == 24 => {
            let class = hex_n(&rest[..8]).ok_or("error class is not hex")?;
            let mut data = [0u8; 8];
            for (i, d) in data.iter_mut().enumerate() {
                *d = hex_n(&rest[8 + 2 * i..10 + 2 * i]).ok_or("error data is not hex")? as u8;
            }
            Ok(Line::ErrorFrame { class, data })
        }
        b'V' | b'v' => Ok(Line::Version),
        b'N' => Ok(Line::SerialNumber),
        b'F' if rest.is_empty() => Ok(Line::StatusFlags),
        _ => Err("not an SLCAN command or frame"),
    }
}

#[cfg(feature = "std")]
impl SlcanParser {
    /// A parser at stream offset 0.
    pub fn new() -> SlcanParser {
        SlcanParser::default()
    }

    /// Appends received bytes.
    pub fn push(&mut self, bytes: &[u8]) {
        if self.start > 0 && self.start >= self.buf.len() / 2 {
            self.buf.drain(..self.start);
            self.base += self.start as u64;
            self.start = 0;
        }
        self.buf.extend_from_slice(bytes);
    }

    /// The next line, or `None` when more bytes are needed. `\n` is ignored (some adapters
    /// and terminals add it); `\a` is a line of its own.
    pub fn poll(&mut self) -> Option<Result<Line, SlcanError>> {
        let hay = &self.buf[self.start..];
        let Some(end) = memchr::memchr2(b'\r', 0x07, hay) else {
            if hay.len() > MAX_LINE {
                // A runaway line: refuse it and skip to the next terminator.
                let offset = self.base + self.start as u64;
                let line = String::from_utf8_lossy(&hay[..MAX_LINE]).into_owned();
                self.start = self.buf.len();
                self.errors += 1;
                return Some(Err(SlcanError {
                    offset,
                    line,
                    reason: "line longer than 64 bytes",
                }));
            }
            return None;
        };
        let offset = self.base + self.start as u64;
        self.last_offset = offset;
        let bell = hay[end] == 0x07;
        // The line without `\n`s, on the stack (one byte more than the limit tells an
        // overlong line).
        let mut line = [0u8; MAX_LINE + 1];
        let mut len = 0;
        for &b in &hay[..end] {
            if b != b'\n' && len < line.len() {
                line[len] = b;
                len += 1;
            }
        }
        let raw = &line[..len];
        self.start += end + 1;
        if bell {
            if raw.is_empty() {
                self.lines += 1;
                return Some(Ok(Line::Bell));
            }
            // Text before a BEL: refuse the text, keep the BEL for the next poll.
            self.start -= 1;
            self.buf[self.start] = 0x07;
            self.errors += 1;
            return Some(Err(SlcanError {
                offset,
                line: String::from_utf8_lossy(raw).into_owned(),
                reason: "text before a BEL",
            }));
        }
        if raw.len() > MAX_LINE {
            self.errors += 1;
            return Some(Err(SlcanError {
                offset,
                line: String::from_utf8_lossy(&raw[..MAX_LINE]).into_owned(),
                reason: "line longer than 64 bytes",
            }));
        }
        Some(match parse_line(raw) {
            Ok(l) => {
                self.lines += 1;
                Ok(l)
            }
            Err(reason) => {
                self.errors += 1;
                Err(SlcanError {
                    offset,
                    line: String::from_utf8_lossy(raw).into_owned(),
                    reason,
                })
            }
        })
    }
}

const HEX: &[u8; 16] = b"0123456789ABCDEF";

/// Appends a SocketCAN error frame as an `E` line (see [`Line::ErrorFrame`]).
pub fn write_error_frame(class: u32, data: &[u8; 8], out: &mut impl crate::ByteBuf) {
    out.push(b'E');
    for i in (0..8).rev() {
        out.push(HEX[((class >> (4 * i)) & 0xF) as usize]);
    }
    for &b in data {
        out.push(HEX[usize::from(b >> 4)]);
        out.push(HEX[usize::from(b & 0xF)]);
    }
    out.push(b'\r');
}

/// Appends `f` as an SLCAN line (`t`/`T`/`r`/`R`, uppercase hex, `\r`), with a timestamp
/// when given.
pub fn write_frame(f: &CanFrame, timestamp_ms: Option<u16>, out: &mut impl crate::ByteBuf) {
    write_frame_at(f, timestamp_ms, None, out);
}

/// As [`write_frame`], with the kernel receive time (UNIX ns) as `@` + 16 hex digits: the
/// text of gyrobridge 0.1's SocketCAN transport (for tests of its recordings).
pub fn write_frame_at(
    f: &CanFrame,
    timestamp_ms: Option<u16>,
    time_ns: Option<i64>,
    out: &mut impl crate::ByteBuf,
) {
    let kind = match (f.extended, f.remote) {
        (false, false) => b't',
        (true, false) => b'T',
        (false, true) => b'r',
        (true, true) => b'R',
    };
    out.push(kind);
    let digits = if f.extended { 8 } else { 3 };
    for i in (0..digits).rev() {
        out.push(HEX[((f.id >> (4 * i)) & 0xF) as usize]);
    }
    out.push(HEX[usize::from(f.len.min(8))]);
    if !f.remote {
        for &b in f.data() {
            out.push(HEX[usize::from(b >> 4)]);
            out.push(HEX[usize::from(b & 0xF)]);
        }
    }
    if let Some(t) = timestamp_ms {
        for i in (0..4).rev() {
            out.push(HEX[usize::from((t >> (4 * i)) & 0xF)]);
        }
    }
    if let Some(ns) = time_ns {
        out.push(b'@');
        let v = ns as u64;
        for i in (0..16).rev() {
            out.push(HEX[((v >> (4 * i)) & 0xF) as usize]);
        }
    }
    out.push(b'\r');
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn lines(text: &[u8]) -> Vec<Result<Line, SlcanError>> {
        let mut p = SlcanParser::new();
        p.push(text);
        std::iter::from_fn(|| p.poll()).collect()
    }

    #[test]
    fn the_lawicel_dialect() {
        let got = lines(b"S6\rO\rt1238DEADBEEF00112233\rT1ABCDEF02A55A\rr7FF0\rZ1\rz\r\x07\rC\r");
        let f = |id, ext, rtr, d: &[u8]| {
            let mut c = CanFrame::new(0, d).unwrap();
            c.id = id;
            c.extended = ext;
            c.remote = rtr;
            c
        };
        assert_eq!(
            got,
            vec![
                Ok(Line::Bitrate(6)),
                Ok(Line::Open),
                Ok(Line::Frame {
                    frame: f(
                        0x123,
                        false,
                        false,
                        &[0xDE, 0xAD, 0xBE, 0xEF, 0, 0x11, 0x22, 0x33]
                    ),
                    timestamp_ms: None,
                    time_ns: None
                }),
                Ok(Line::Frame {
                    frame: f(0x1ABC_DEF0, true, false, &[0xA5, 0x5A]),
                    timestamp_ms: None,
                    time_ns: None
                }),
                Ok(Line::Frame {
                    frame: f(0x7FF, false, true, &[]),
                    timestamp_ms: None,
                    time_ns: None
                }),
                Ok(Line::Timestamps(true)),
                Ok(Line::TxAck),
                Ok(Line::Bell),
                Ok(Line::Ok),
                Ok(Line::Close),
            ]
        );
    }

    #[test]
    fn receive_times_ride_after_the_frame() {
        let f = CanFrame::new(0x102, &[1, 2, 3]).unwrap();
        let mut text = Vec::new();
        write_frame_at(&f, None, Some(1_797_278_538_770_333_209), &mut text);
        assert_eq!(
            lines(&text),
            vec![Ok(Line::Frame {
                frame: f,
                timestamp_ms: None,
                time_ns: Some(1_797_278_538_770_333_209)
            })]
        );
    }

    #[test]
    fn error_frames_round_trip() {
        let mut text = Vec::new();
        write_error_frame(
            CAN_ERR_BUSOFF | CAN_ERR_RESTARTED,
            &[1, 2, 3, 4, 5, 6, 7, 8],
            &mut text,
        );
        assert_eq!(
            lines(&text),
            vec![Ok(Line::ErrorFrame {
                class: 0x140,
                data: [1, 2, 3, 4, 5, 6, 7, 8]
            })]
        );
    }

    #[test]
    fn timestamps_and_bad_lines_name_their_offset() {
        let got = lines(b"t10021122EA60\rt1x0\rhello\rt1000\r");
        assert_eq!(
            got[0],
            Ok(Line::Frame {
                frame: CanFrame::new(0x100, &[0x11, 0x22]).unwrap(),
                timestamp_ms: Some(0xEA60),
                time_ns: None
            })
        );
        assert!(matches!(&got[1], Err(SlcanError { offset: 14, .. })));
        assert!(matches!(&got[2], Err(SlcanError { offset: 19, .. })));
        // The good line after the bad ones is not lost.
        assert_eq!(
            got[3],
            Ok(Line::Frame {
                frame: CanFrame::new(0x100, &[]).unwrap(),
                timestamp_ms: None,
                time_ns: None
            })
        );
    }

    fn arb_frame() -> impl Strategy<Value = CanFrame> {
        (
            any::<bool>(),
            any::<bool>(),
            0u32..0x2000_0000,
            0u8..=8,
            any::<[u8; 8]>(),
        )
            .prop_map(|(extended, remote, id, len, mut data)| {
                if remote {
                    data = [0; 8];
                } else {
                    data[usize::from(len)..].fill(0);
                }
                CanFrame {
                    id: if extended { id } else { id & 0x7FF },
                    extended,
                    remote,
                    len,
                    data: if remote { [0; 8] } else { data },
                }
            })
    }

    proptest! {
        #[test]
        fn frames_round_trip_in_any_chunking(
            frames in proptest::collection::vec((arb_frame(), proptest::option::of(any::<u16>())), 1..30),
            cut in 1usize..40,
        ) {
            let mut text = Vec::new();
            for (f, t) in &frames {
                write_frame(f, *t, &mut text);
            }
            let mut p = SlcanParser::new();
            let mut got = Vec::new();
            for chunk in text.chunks(cut) {
                p.push(chunk);
                while let Some(l) = p.poll() {
                    got.push(l.unwrap());
                }
            }
            let want: Vec<Line> = frames
                .iter()
                .map(|(f, t)| Line::Frame { frame: *f, timestamp_ms: *t, time_ns: None })
                .collect();
            prop_assert_eq!(got, want);
        }

        #[test]
        fn no_panic_on_any_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
            let mut p = SlcanParser::new();
            p.push(&bytes);
            while p.poll().is_some() {}
        }
    }
}
