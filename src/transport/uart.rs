//! Serial ports through tokio-serial.

use std::path::{Path, PathBuf};
use tokio_serial::SerialPortBuilderExt;

/// Default line speed, bit/s.
pub const DEFAULT_BAUD: u32 = 921_600;

/// A serial port path with its line speed: `PATH[@BAUD]`, or `usb:SERIAL[@BAUD]`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UartSpec {
    /// Device path; `usb:SERIAL` names the port by its USB adapter's serial number instead
    /// (looked up in the system's port list at every open, so a replugged adapter is found
    /// under its new name).
    pub path: PathBuf,
    /// Line speed, bit/s.
    pub baud: u32,
    /// Framing, flow control and modem lines (8N1, none, as they are by default).
    pub line: LineOptions,
}

/// Parity bit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Parity {
    /// None (8N1).
    #[default]
    None,
    /// Odd.
    Odd,
    /// Even.
    Even,
}

/// Flow control.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Flow {
    /// None.
    #[default]
    None,
    /// XON/XOFF (software).
    Software,
    /// RTS/CTS (hardware).
    Hardware,
}

/// How the line is set up beside its speed: what real boards need (many reset on DTR).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LineOptions {
    /// Parity.
    pub parity: Parity,
    /// Stop bits, 1 or 2.
    pub stop_bits: u8,
    /// Flow control.
    pub flow: Flow,
    /// Set DTR on (true) or off (false) once open; `None`: as the driver leaves it.
    pub dtr: Option<bool>,
    /// Set RTS likewise (not with hardware flow control, which drives it).
    pub rts: Option<bool>,
}

impl Default for LineOptions {
    fn default() -> LineOptions {
        LineOptions {
            parity: Parity::None,
            stop_bits: 1,
            flow: Flow::None,
            dtr: None,
            rts: None,
        }
    }
}

impl std::str::FromStr for UartSpec {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.rsplit_once('@') {
            Some((p, b)) => {
                let baud = b
                    .parse::<u32>()
                    .ok()
                    .filter(|&b| b > 0)
                    .ok_or_else(|| format!("{s:?}: baud {b:?} is not a positive integer"))?;
                Ok(UartSpec {
                    path: p.into(),
                    baud,
                    line: LineOptions::default(),
                })
            }
            None => Ok(UartSpec {
                path: s.into(),
                baud: DEFAULT_BAUD,
                line: LineOptions::default(),
            }),
        }
    }
}

/// The port of `ports` (the system's list, [`tokio_serial::available_ports`]) whose USB
/// adapter (an FTDI, CP210x or CDC-ACM device) has serial number `serial`.
pub fn find_usb_serial(
    ports: &[tokio_serial::SerialPortInfo],
    serial: &str,
) -> std::io::Result<PathBuf> {
    let usb: Vec<(&str, &tokio_serial::UsbPortInfo)> = ports
        .iter()
        .filter_map(|p| match &p.port_type {
            tokio_serial::SerialPortType::UsbPort(u) => Some((p.port_name.as_str(), u)),
            _ => None,
        })
        .collect();
    if let Some((name, _)) = usb
        .iter()
        .find(|(_, u)| u.serial_number.as_deref().map(str::trim) == Some(serial))
    {
        return Ok(PathBuf::from(name));
    }
    let known: Vec<String> = usb
        .iter()
        .map(|(n, u)| {
            format!(
                "{n} {}",
                u.serial_number.as_deref().unwrap_or("(no serial number)")
            )
        })
        .collect();
    Err(std::io::Error::new(
        std::io::ErrorKind::NotFound,
        format!(
            "no serial port with USB serial number {serial:?} (USB ports: {})",
            if known.is_empty() {
                "none".into()
            } else {
                known.join(", ")
            }
        ),
    ))
}

/// One line about a port for `gyrobridge ports`: path, bus, ids, names, the USB serial
/// number that `--uart usb:SERIAL` takes, and a USB-serial adapter's latency timer.
pub fn describe(p: &tokio_serial::SerialPortInfo, latency_ms: Option<u32>) -> String {
    let kind = match &p.port_type {
        tokio_serial::SerialPortType::UsbPort(u) => {
            let mut k = format!("usb {:04x}:{:04x}", u.vid, u.pid);
            for s in [&u.manufacturer, &u.product].into_iter().flatten() {
                k.push(' ');
                k.push_str(s.trim());
            }
            if let Some(sn) = &u.serial_number {
                k.push_str(&format!("  serial {0} (--uart usb:{0})", sn.trim()));
            }
            k
        }
        tokio_serial::SerialPortType::PciPort => "pci".into(),
        tokio_serial::SerialPortType::BluetoothPort => "bluetooth".into(),
        tokio_serial::SerialPortType::Unknown => "unknown".into(),
    };
    match latency_ms {
        Some(ms) => format!("{}\t{kind}  latency timer {ms} ms", p.port_name),
        None => format!("{}\t{kind}", p.port_name),
    }
}

/// Where Linux's USB-serial drivers (FTDI) show each port's latency timer, ms.
pub const SYS_USB_SERIAL: &str = "/sys/bus/usb-serial/devices";

/// The latency timer, ms, of the USB-serial port at `port` (a /dev path or a link to one),
/// from the sysfs tree at `sys` (normally [`SYS_USB_SERIAL`]); `None` for another kind of
/// port. The adapter holds received bytes up to this long before it sends them on: FTDI's
/// default of 16 ms, not the bridge, then sets the round trip of a result.
pub fn latency_timer_ms(sys: &Path, port: &Path) -> Option<u32> {
    let dev = std::fs::canonicalize(port).ok()?;
    let name = dev.file_name()?;
    std::fs::read_to_string(sys.join(name).join("latency_timer"))
        .ok()?
        .trim()
        .parse()
        .ok()
}

/// The warning for a latency timer above 1 ms, with the command that lowers it.
pub fn latency_warning(port: &Path, ms: u32) -> Option<String> {
    let dev = std::fs::canonicalize(port).ok()?;
    let name = dev.file_name()?.to_string_lossy().into_owned();
    (ms > 1).then(|| {
        format!(
            "{}: the USB adapter's latency timer is {ms} ms: received bytes wait up to that long in the adapter, which sets the round trip of results; lower it with: echo 1 | sudo tee {SYS_USB_SERIAL}/{name}/latency_timer",
            port.display()
        )
    })
}

/// The port `spec` names: its path, or for `usb:SERIAL` the port with that USB serial
/// number now.
pub fn resolve(spec: &UartSpec) -> std::io::Result<PathBuf> {
    match spec.path.to_str().and_then(|p| p.strip_prefix("usb:")) {
        Some(serial) => {
            let ports = tokio_serial::available_ports().map_err(std::io::Error::other)?;
            find_usb_serial(&ports, serial)
        }
        None => Ok(spec.path.clone()),
    }
}

/// Opens the port (`spec`'s speed and line options, 8 data bits, exclusive), then sets DTR
/// and RTS as asked. Returns what the user should know: a modem line that a
/// pseudo-terminal does not have is left alone and said so.
pub fn open(spec: &UartSpec) -> std::io::Result<(tokio_serial::SerialStream, Vec<String>)> {
    use tokio_serial::SerialPort as _;
    let path = resolve(spec)?;
    let l = spec.line;
    let name = path.to_string_lossy();
    let mut port = tokio_serial::new(name.as_ref(), spec.baud)
        .data_bits(tokio_serial::DataBits::Eight)
        .parity(match l.parity {
            Parity::None => tokio_serial::Parity::None,
            Parity::Odd => tokio_serial::Parity::Odd,
            Parity::Even => tokio_serial::Parity::Even,
        })
        .stop_bits(match l.stop_bits {
            2 => tokio_serial::StopBits::Two,
            _ => tokio_serial::StopBits::One,
        })
        .flow_control(match l.flow {
            Flow::None => tokio_serial::FlowControl::None,
            Flow::Software => tokio_serial::FlowControl::Software,
            Flow::Hardware => tokio_serial::FlowControl::Hardware,
        })
        .open_native_async()
        .map_err(|e| std::io::Error::other(format!("{}: {e}", path.display())))?;
    let mut notes = Vec::new();
    // A pseudo-terminal (the simulator's) has no modem lines.
    let pty = std::fs::canonicalize(&path).is_ok_and(|p| p.starts_with("/dev/pts"));
    for (what, on) in [("--dtr", l.dtr), ("--rts", l.rts)] {
        let Some(on) = on else { continue };
        if pty {
            notes.push(format!(
                "{what}: {} is a pseudo-terminal, which has no modem lines: left alone",
                path.display()
            ));
            continue;
        }
        match what {
            "--dtr" => port.write_data_terminal_ready(on),
            _ => port.write_request_to_send(on),
        }
        .map_err(|e| std::io::Error::other(format!("{}: {what}: {e}", path.display())))?;
    }
    Ok((port, notes))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_path_and_baud() {
        let s: UartSpec = "/dev/ttyUSB0@115200".parse().unwrap();
        assert_eq!((s.path.to_str().unwrap(), s.baud), ("/dev/ttyUSB0", 115200));
        let s: UartSpec = "/tmp/gyro0".parse().unwrap();
        assert_eq!(s.baud, DEFAULT_BAUD);
        assert!("/dev/x@fast".parse::<UartSpec>().is_err());
    }

    fn usb(name: &str, serial: Option<&str>) -> tokio_serial::SerialPortInfo {
        tokio_serial::SerialPortInfo {
            port_name: name.into(),
            port_type: tokio_serial::SerialPortType::UsbPort(tokio_serial::UsbPortInfo {
                vid: 0x0403,
                pid: 0x6001,
                serial_number: serial.map(String::from),
                manufacturer: Some("FTDI".into()),
                product: Some("FT232R USB UART".into()),
            }),
        }
    }

    /// The system's port list as serialport gives it (no USB device can be plugged in
    /// here): the port is found by its adapter's serial number, and `ports` shows it.
    #[test]
    fn finds_a_port_by_its_usb_serial_number_and_ports_shows_it() {
        let ports = vec![
            tokio_serial::SerialPortInfo {
                port_name: "/dev/ttyS0".into(),
                port_type: tokio_serial::SerialPortType::Unknown,
            },
            usb("/dev/ttyUSB0", Some("FT9XK2LQ")),
            usb("/dev/ttyACM0", Some("0001A7")),
            usb("/dev/ttyUSB1", None),
        ];
        assert_eq!(
            find_usb_serial(&ports, "0001A7").unwrap(),
            Path::new("/dev/ttyACM0")
        );
        assert_eq!(
            find_usb_serial(&ports, "FT9XK2LQ").unwrap(),
            Path::new("/dev/ttyUSB0")
        );
        let e = find_usb_serial(&ports, "NOPE").unwrap_err().to_string();
        assert!(
            e.contains("\"NOPE\"") && e.contains("/dev/ttyUSB0 FT9XK2LQ"),
            "{e}"
        );
        assert_eq!(
            describe(&ports[1], Some(16)),
            "/dev/ttyUSB0\tusb 0403:6001 FTDI FT232R USB UART  serial FT9XK2LQ (--uart usb:FT9XK2LQ)  latency timer 16 ms"
        );
    }

    /// The latency timer as Linux's FTDI driver shows it, and the warning above 1 ms.
    #[test]
    fn reads_the_latency_timer_and_warns_above_one_ms() {
        let d = tempfile::tempdir().unwrap();
        let dev = d.path().join("dev");
        std::fs::create_dir(&dev).unwrap();
        std::fs::write(dev.join("ttyUSB0"), "").unwrap();
        std::os::unix::fs::symlink(dev.join("ttyUSB0"), d.path().join("board")).unwrap();
        let sys = d.path().join("sys");
        std::fs::create_dir_all(sys.join("ttyUSB0")).unwrap();
        std::fs::write(sys.join("ttyUSB0/latency_timer"), "16\n").unwrap();
        let link = d.path().join("board");
        assert_eq!(latency_timer_ms(&sys, &link), Some(16));
        let w = latency_warning(&link, 16).unwrap();
        assert!(
            w.contains("16 ms") && w.contains("ttyUSB0/latency_timer"),
            "{w}"
        );
        assert_eq!(latency_warning(&link, 1), None);
        assert_eq!(latency_timer_ms(&sys, Path::new("/dev/null")), None);
    }
}
