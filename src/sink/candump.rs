//! Raw CAN captures in candump's log format (`candump -L`), which canplayer, python-can's
//! LogReader and cantools read: `(1436509052.249713) vcan0 123#DEADBEEF`, seconds since the
//! UNIX epoch with six fraction digits, uppercase hex, 3 id digits for standard frames and 8
//! for extended ones, `R` for a remote frame.

use crate::protocol::can::CanFrame;
use std::io::Write;

/// Appends one candump `-L` line for `f` at UNIX time `t_ns` on interface `iface`.
pub fn line(t_ns: i64, iface: &str, f: &CanFrame, out: &mut String) {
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
    out.push('\n');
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

    /// Writes `f`, received or sent at UNIX time `t_ns`.
    pub fn write(&mut self, t_ns: i64, f: &CanFrame) -> std::io::Result<()> {
        self.line.clear();
        line(t_ns, &self.iface, f, &mut self.line);
        self.frames += 1;
        self.out.write_all(self.line.as_bytes())
    }
}

impl<W: Write> crate::pipeline::Output for Candump<W> {
    fn event(&mut self, ev: &crate::pipeline::Event<'_>) -> std::io::Result<()> {
        match ev {
            crate::pipeline::Event::CanFrame { t_ns, frame, .. } => self.write(*t_ns, frame),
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
        line(1_436_509_052_249_713_000, "vcan0", &f, &mut s);
        let mut e = CanFrame::new(0, &[]).unwrap();
        e.id = 0x1ABC_DEF0;
        e.extended = true;
        e.remote = true;
        line(5_000_001_000, "slcan0", &e, &mut s);
        assert_eq!(
            s,
            "(1436509052.249713) vcan0 123#DEADBEEF\n(5.000001) slcan0 1ABCDEF0#R\n"
        );
    }
}
