//! gyrobridge: a hardware-in-the-loop acquisition bridge for MEMS gyro arrays.
//!
//! ```text
//! board (real or simulated)
//!   | UART bytes (COBS frames)
//!   v
//! transport -> protocol (sans-IO decode, counters)
//!   -> calibrate (counts -> deg/s; ticks -> board time -> host time)
//!   -> estimate (fused rate, drift per gyro) -> results back to the board
//!   -> pipeline::Event stream -> Outputs (JSON lines, CSV, UDP JSON, MCAP, candump)
//! sim: the same protocol encoder driven by a noise model, served on a pty
//! ```
//!
//! Dependency rules: ARCHITECTURE.md's table, checked by `tools/check_imports.py`;
//! `protocol` is a crate of its own (Cargo keeps it from importing the bridge). Time is an input:
//! the sans-IO cores ([`protocol::Decoder`], [`sim::SimBoard`], [`pipeline::Bridge`]) never
//! read a clock.
//!
//! ```
//! use gyrobridge::protocol::{Command, Decoder, Encoder, Event, Message};
//! let mut bytes = Vec::new();
//! Encoder::new().encode(&Message::Command(Command::Start), &mut bytes);
//! let mut d = Decoder::new();
//! d.push(&bytes[..3]); // any chunking
//! assert!(d.poll().is_none());
//! d.push(&bytes[3..]);
//! let Some(Event::Frame(f)) = d.poll() else { panic!() };
//! assert_eq!(f.message, Message::Command(Command::Start));
//! ```

#![forbid(unsafe_code)]

/// An error type that carries one message naming the place (file, line, field) and what is
/// wrong there: `message_error!(NoiseError, "doc")`.
macro_rules! message_error {
    ($(#[$doc:meta])* $name:ident) => {
        $(#[$doc])*
        #[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
        #[error("{0}")]
        pub struct $name(pub String);

        impl From<String> for $name {
            fn from(s: String) -> $name {
                $name(s)
            }
        }

        impl From<&str> for $name {
            fn from(s: &str) -> $name {
                $name(s.to_string())
            }
        }

        impl std::ops::Deref for $name {
            type Target = str;
            fn deref(&self) -> &str {
                &self.0
            }
        }
    };
}

pub mod board;
pub mod calibrate;
pub mod cli;
pub mod estimate;
pub mod eval;
pub mod input;
pub mod noise;
pub mod pipeline;
/// The link protocol v1: the crate `gyrobridge-protocol` (protocol/ in this workspace), which
/// the board's firmware uses too; re-exported here under its old path.
pub use gyrobridge_protocol as protocol;
pub mod session;
pub mod sim;
pub mod sink;
pub mod stats;
pub mod transport;
