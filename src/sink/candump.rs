//! Raw CAN captures in candump's log format (`candump -L`), which canplayer, python-can's
//! LogReader and cantools read: `(1436509052.249713) vcan0 123#DEADBEEF`, seconds since the
//! UNIX epoch with six fraction digits, uppercase hex, 3 id digits for standard frames and 8
//! for extended ones, `R` for a remote frame.

use crate::protocol::can::CanFrame;
use std::io::Write;

/// Appends one candump `-L` line for `f` at UNIX time `t_ns` on interface `iface`, marked
/// ` T` when the bridge `sent` it, else ` R`.
pub fn line(t_ns: i64, iface: &str, f: &CanFrame, sent: bool, out: &mut String) {
    use std::fmt::Write as _;
    let secs = t_ns.div_euclid(1_000_000_000);
    let micros = t_ns.rem_euclid(1_000_000_000) / 1000;
    let _ = write!(out, "({secs}.{micros:06}) {iface} ");
    if f.extended {
        let _ = write!(out, "{:08X}#", f.id);
    } else {
        let _ = write!(out, "{:03X}#", f.id);
    }
    if f.remote {
        out.push('R');
    } else {
        for b in f.data() {
            let _ = write!(out, "{b:02X}");
        }
    }
    out.push_str(if sent { " T\n" } else { " R\n" });
}

/// One line of a candump `-L` log, read back.
#[derive(Debug, Clone, PartialEq)]
pub struct LogLine<'l> {
    /// Time, ns since the UNIX epoch.
    pub t_ns: i64,
    /// Interface name.
    pub iface: &'l str,
    /// The frame.
    pub frame: CanFrame,
    /// The direction mark: `Some(true)` for ` T` (sent by the logger's host), `Some(false)`
    /// for ` R`, `None` without one (plain `candump -L`).
    pub sent: Option<bool>,
}

/// Reads one candump `-L` line (as [`line()`] writes it, and candump, canplayer and
/// python-can): `(SECS.FRACTION) IFACE ID#DATA [R|T]`; the error says what is wrong.
pub fn parse_line(l: &str) -> Result<LogLine<'_>, String> {
    let mut words = l.split_whitespace();
    let (Some(time), Some(iface), Some(frame)) = (words.next(), words.next(), words.next()) else {
        return Err("want `(SECS.FRACTION) IFACE ID#DATA`".into());
    };
    let sent = match words.next() {
        None => None,
        Some("T") => Some(true),
        Some("R") => Some(false),
        Some(w) => return Err(format!("direction {w:?}: want R or T")),
    };
    let time = time
        .strip_prefix('(')
        .and_then(|t| t.strip_suffix(')'))
        .ok_or("the time is not in parentheses")?;
    let (secs, frac) = time.split_once('.').unwrap_or((time, ""));
    let secs: i64 = secs.parse().map_err(|_| format!("time {time:?}"))?;
    let frac_ns = if frac.is_empty() {
        0
    } else if frac.len() <= 9 && frac.bytes().all(|b| b.is_ascii_digit()) {
        frac.parse::<i64>().map_err(|_| format!("time {time:?}"))?
            * 10i64.pow(9 - frac.len() as u32)
    } else {
        return Err(format!("time {time:?}"));
    };
    let t_ns = secs
        .checked_mul(1_000_000_000)
        .and_then(|s| s.checked_add(frac_ns))
        .ok_or_else(|| format!("time {time:?} out of range"))?;
    let (id, data) = frame.split_once('#').ok_or("no `#` between id and data")?;
    if data.starts_with('#') {
        return Err("a CAN FD frame (`##`): only classic CAN is read".into());
    }
    let raw_id = u32::from_str_radix(id, 16).map_err(|_| format!("id {id:?} is not hex"))?;
    let extended = id.len() == 8;
    let max = if extended {
        0x1FFF_FFFF
    } else {
        crate::protocol::can::MAX_STANDARD_ID
    };
    if !(id.len() == 3 || extended) || raw_id > max {
        return Err(format!(
            "id {id:?}: want 3 hex digits, or 8 for an extended id"
        ));
    }
    let mut f = CanFrame::new(0, &[]).expect("an empty frame");
    if let Some(dlc) = data.strip_prefix('R') {
        f.remote = true;
        f.len = if dlc.is_empty() {
            0
        } else {
            dlc.parse()
                .ok()
                .filter(|n| *n <= 8)
                .ok_or("remote frame length")?
        };
    } else {
        if data.len() % 2 != 0 || data.len() > 16 {
            return Err(format!("data {data:?}: want 0 to 8 bytes as hex pairs"));
        }
        let bytes: Vec<u8> = (0..data.len() / 2)
            .map(|i| u8::from_str_radix(&data[2 * i..2 * i + 2], 16))
            .collect::<Result<_, _>>()
            .map_err(|_| format!("data {data:?} is not hex"))?;
        f = CanFrame::new(0, &bytes).expect("at most 8 bytes");
    }
    f.id = raw_id;
    f.extended = extended;
    Ok(LogLine {
        t_ns,
        iface,
        frame: f,
        sent,
    })
}

/// A capture file.
pub struct Candump<W: Write> {
    out: W,
    iface: String,
    line: String,
    /// Frames written.
    pub frames: u64,
}

impl<W: Write> Candump<W> {
    /// A capture of interface `iface` into `out`.
    pub fn new(out: W, iface: &str) -> Candump<W> {
        Candump {
            out,
            iface: iface.to_string(),
            line: String::with_capacity(64),
            frames: 0,
        }
    }

    /// Writes `f`, received (or `sent`, by the bridge) at UNIX time `t_ns`.
    pub fn write(&mut self, t_ns: i64, f: &CanFrame, sent: bool) -> std::io::Result<()> {
        self.line.clear();
        line(t_ns, &self.iface, f, sent, &mut self.line);
        self.frames += 1;
        self.out.write_all(self.line.as_bytes())
    }
}

impl<W: Write> crate::pipeline::Output for Candump<W> {
    fn event(&mut self, ev: &crate::pipeline::Event<'_>) -> std::io::Result<()> {
        match ev {
            crate::pipeline::Event::CanFrame { t_ns, frame, sent } => {
                self.write(*t_ns, frame, *sent)
            }
            _ => Ok(()),
        }
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_candump_l_format_exactly() {
        let mut s = String::new();
        let f = CanFrame::new(0x123, &[0xDE, 0xAD, 0xBE, 0xEF]).unwrap();
        line(1_436_509_052_249_713_000, "vcan0", &f, false, &mut s);
        let mut e = CanFrame::new(0, &[]).unwrap();
        e.id = 0x1ABC_DEF0;
        e.extended = true;
        e.remote = true;
        line(5_000_001_000, "slcan0", &e, true, &mut s);
        assert_eq!(
            s,
            "(1436509052.249713) vcan0 123#DEADBEEF R\n(5.000001) slcan0 1ABCDEF0#R T\n"
        );
        // And read back, with and without the direction.
        let back: Vec<LogLine> = s.lines().map(|l| parse_line(l).unwrap()).collect();
        assert_eq!(back[0].t_ns, 1_436_509_052_249_713_000);
        assert_eq!((back[0].frame, back[0].sent), (f, Some(false)));
        assert_eq!((back[1].frame, back[1].sent), (e, Some(true)));
        let plain = parse_line("(0.5) can0 7FF#0102").unwrap();
        assert_eq!(
            (plain.t_ns, plain.iface, plain.sent),
            (500_000_000, "can0", None)
        );
        assert_eq!(plain.frame, CanFrame::new(0x7FF, &[1, 2]).unwrap());
        for bad in [
            "",
            "(1.0) can0",
            "1.0 can0 123#00",
            "(1.0) can0 12#00",
            "(1.0) can0 123#0",
            "(1.0) can0 123#00 X",
            "(1.0) can0 123##100",
        ] {
            assert!(parse_line(bad).is_err(), "{bad:?}");
        }
    }
}
