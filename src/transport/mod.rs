//! The only code that does device I/O: serial ports (tokio-serial) and pseudo-ttys.

pub mod pty;
pub mod socketcan;
pub mod uart;
