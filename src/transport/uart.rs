//! Serial ports through tokio-serial.

use std::path::{Path, PathBuf};
use tokio_serial::SerialPortBuilderExt;

/// Default line speed, bit/s.
pub const DEFAULT_BAUD: u32 = 921_600;

/// A serial port path with its line speed: `PATH[@BAUD]`, or `usb:SERIAL[@BAUD]`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UartSpec {
    /// Device path; `usb:SERIAL` names the port by its USB adapter's serial number instead
    /// (looked up in sysfs at every open, so a replugged adapter is found under its new name).
    pub path: PathBuf,
    /// Line speed, bit/s.
    pub baud: u32,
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
                })
            }
            None => Ok(UartSpec {
                path: s.into(),
                baud: DEFAULT_BAUD,
            }),
        }
    }
}

/// Where Linux lists its serial ports.
pub const SYS_TTY: &str = "/sys/class/tty";

/// The device of the serial port whose USB device (an FTDI, CP210x or CDC-ACM adapter) has
/// serial number `serial`, from the sysfs tree at `sys_tty` (normally [`SYS_TTY`]): each
/// port's `device` link leads into the USB device's folder, which holds `serial`.
pub fn find_usb_serial(sys_tty: &Path, serial: &str) -> std::io::Result<PathBuf> {
    let entries = std::fs::read_dir(sys_tty)
        .map_err(|e| std::io::Error::new(e.kind(), format!("{}: {e}", sys_tty.display())))?;
    let mut names: Vec<_> = entries.filter_map(|e| e.ok()).collect();
    names.sort_by_key(|e| e.file_name());
    for e in names {
        let Ok(dev) = std::fs::canonicalize(e.path().join("device")) else {
            continue;
        };
        let found = dev
            .ancestors()
            .take(6)
            .any(|a| std::fs::read_to_string(a.join("serial")).is_ok_and(|s| s.trim() == serial));
        if found {
            return Ok(Path::new("/dev").join(e.file_name()));
        }
    }
    Err(std::io::Error::new(
        std::io::ErrorKind::NotFound,
        format!(
            "no serial port with USB serial number {serial:?} (looked through {})",
            sys_tty.display()
        ),
    ))
}

/// Opens the port 8N1, no flow control, exclusive.
pub fn open(spec: &UartSpec) -> std::io::Result<tokio_serial::SerialStream> {
    let resolved;
    let spec = match spec.path.to_str().and_then(|p| p.strip_prefix("usb:")) {
        Some(serial) => {
            resolved = UartSpec {
                path: find_usb_serial(Path::new(SYS_TTY), serial)?,
                baud: spec.baud,
            };
            &resolved
        }
        None => spec,
    };
    let path = spec.path.to_string_lossy();
    tokio_serial::new(path.as_ref(), spec.baud)
        .data_bits(tokio_serial::DataBits::Eight)
        .parity(tokio_serial::Parity::None)
        .stop_bits(tokio_serial::StopBits::One)
        .flow_control(tokio_serial::FlowControl::None)
        .open_native_async()
        .map_err(|e| std::io::Error::other(format!("{}: {e}", spec.path.display())))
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

    /// A sysfs tree as Linux lays it out for two USB serial adapters (no USB device can be
    /// plugged in here, so the tree is built by hand, links and all).
    #[test]
    fn finds_a_port_by_its_usb_serial_number() {
        let d = tempfile::tempdir().unwrap();
        let usb = |bus: &str, serial: &str, tty: &str| {
            let dev = d.path().join("devices/pci0000:00").join(bus);
            let intf = dev.join(format!("{bus}:1.0")).join(tty);
            std::fs::create_dir_all(&intf).unwrap();
            std::fs::write(dev.join("serial"), format!("{serial}\n")).unwrap();
            let class = d.path().join("class/tty").join(tty);
            std::fs::create_dir_all(&class).unwrap();
            std::os::unix::fs::symlink(&intf, class.join("device")).unwrap();
        };
        usb("1-1", "FT9XK2LQ", "ttyUSB0");
        usb("1-2", "0001A7", "ttyACM0");
        std::fs::create_dir_all(d.path().join("class/tty/ttyS0")).unwrap();
        let tty = d.path().join("class/tty");
        assert_eq!(
            find_usb_serial(&tty, "0001A7").unwrap(),
            Path::new("/dev/ttyACM0")
        );
        assert_eq!(
            find_usb_serial(&tty, "FT9XK2LQ").unwrap(),
            Path::new("/dev/ttyUSB0")
        );
        let e = find_usb_serial(&tty, "NOPE").unwrap_err();
        assert!(e.to_string().contains("\"NOPE\""), "{e}");
    }
}
