//! `gyrobridge ports`: serial ports the system knows.

use crate::transport::uart;

/// Lists serial ports, one per line: path, type, and for a USB adapter its ids, names,
/// serial number (for `--uart usb:SERIAL`) and latency timer.
pub fn main() -> anyhow::Result<()> {
    let ports = tokio_serial::available_ports()?;
    if ports.is_empty() {
        super::outln!("no serial ports found");
    }
    for p in ports {
        let latency = uart::latency_timer_ms(
            std::path::Path::new(uart::SYS_USB_SERIAL),
            p.port_name.as_ref(),
        );
        super::outln!("{}", uart::describe(&p, latency));
    }
    Ok(())
}
