//! gyrobridge: a hardware-in-the-loop acquisition bridge for MEMS gyro arrays.
//!
//! ```text
//! board (real or simulated)
//!   | UART bytes (COBS frames)
//!   v
//! transport -> protocol (sans-IO decode, counters)
//!   -> calibrate (counts -> deg/s; ticks -> board time -> host time)
//!   -> sinks (JSON lines, CSV)
//! sim: the same protocol encoder driven by a noise model, served on a pty
//! ```
//!
//! Dependency rules: `cli -> pipeline -> {transport, protocol, calibrate, sink}`;
//! `sim -> {protocol, transport}`; `protocol` imports nothing of the crate. Time is an input:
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

pub mod board;
pub mod calibrate;
pub mod cli;
pub mod estimate;
pub mod eval;
pub mod noise;
pub mod pipeline;
pub mod protocol;
pub mod session;
pub mod sim;
pub mod sink;
pub mod stats;
pub mod transport;
