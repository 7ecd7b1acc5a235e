//! Serial ports through tokio-serial.

use std::path::PathBuf;
use tokio_serial::SerialPortBuilderExt;

/// Default line speed, bit/s.
pub const DEFAULT_BAUD: u32 = 921_600;

/// A serial port path with its line speed: `PATH[@BAUD]`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UartSpec {
    /// Device path.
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

/// Opens the port 8N1, no flow control, exclusive.
pub fn open(spec: &UartSpec) -> std::io::Result<tokio_serial::SerialStream> {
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
}
