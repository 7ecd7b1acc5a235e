//! The only code that does device I/O: serial ports (tokio-serial) and pseudo-ttys.

#[cfg(target_os = "linux")]
pub mod pty;
#[cfg(target_os = "linux")]
pub mod socketcan;
pub mod uart;
