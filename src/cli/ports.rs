//! `gyrobridge ports`: serial ports the system knows.

/// Lists serial ports, one per line: path and type.
pub fn main() -> anyhow::Result<()> {
    let ports = tokio_serial::available_ports()?;
    if ports.is_empty() {
        super::outln!("no serial ports found");
    }
    for p in ports {
        let kind = match p.port_type {
            tokio_serial::SerialPortType::UsbPort(u) => format!(
                "usb {:04x}:{:04x} {} {}",
                u.vid,
                u.pid,
                u.manufacturer.unwrap_or_default(),
                u.product.unwrap_or_default()
            ),
            tokio_serial::SerialPortType::PciPort => "pci".into(),
            tokio_serial::SerialPortType::BluetoothPort => "bluetooth".into(),
            tokio_serial::SerialPortType::Unknown => "unknown".into(),
        };
        super::outln!("{}\t{}", p.port_name, kind.trim());
    }
    Ok(())
}
