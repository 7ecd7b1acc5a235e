//! The gyrobridge link protocol, version 1, without I/O (sans-IO), for both ends of the link:
//! the host (the bridge) and the board's firmware.
//!
//! `SPEC.md` beside this crate's Cargo.toml is the source of truth; this crate implements it.
//!
//! `#![no_std]` with no allocation, no clock and no I/O: messages are fixed-capacity
//! ([`heapless`] strings and vectors bounded by [`MAX_GYROS`] and the text limits), encoding
//! writes into any [`ByteBuf`] (a caller-owned `heapless::Vec`, or a `Vec` on the host), and
//! [`FrameDecoder`] takes bytes one at a time into a buffer of its own fixed size. The feature
//! `std` adds the host's conveniences: the chunked [`Decoder`], the link codecs (`codec`),
//! SocketCAN records (`kframe`) and the SLCAN stream parser; `serde` adds serde and
//! schemars derives.
//! Frames are COBS-encoded and end with a `0x00` delimiter; inside, every frame carries a
//! version byte, a message type, a `u32` sequence counter, the payload and a CRC-16/IBM-3740.
//!
//! - [`Encoder`] turns typed [`Message`]s into bytes.
//! - [`Decoder`] takes bytes in any chunking ([`Decoder::push`]) and hands back [`Event`]s
//!   ([`Decoder::poll`]): decoded frames, or errors that name the stream offset. It counts
//!   everything it sees in [`LinkCounters`].
//!
//! This crate depends on nothing of the bridge.

#![cfg_attr(not(any(feature = "std", test)), no_std)]
#![forbid(unsafe_code)]
#![warn(missing_docs)]

pub use heapless;

mod buf;
pub mod can;
mod checksum;
pub mod cobs;
#[cfg(feature = "std")]
pub mod codec;
mod decoder;
mod encoder;
#[cfg(feature = "std")]
pub mod kframe;
mod message;
pub mod seq;
pub mod slcan;

pub use buf::ByteBuf;
#[cfg(feature = "std")]
pub use decoder::Decoder;
pub use decoder::{
    DecodeError, DecodeErrorKind, Event, EventRef, Frame, FrameDecoder, LinkCounters,
};
pub use encoder::{Encoder, encode_frame, encode_frame_into};
pub use message::*;

/// Protocol version carried in byte 0 of every frame.
pub const VERSION: u8 = 1;
/// Largest number of gyros a board may carry (channels in one sample).
pub const MAX_GYROS: usize = 32;
/// Largest payload of one frame, in bytes.
pub const MAX_PAYLOAD: usize = 512;
/// Header length in bytes: version (1), type (1), sequence (4).
pub const HEADER_LEN: usize = 6;
/// CRC length in bytes.
pub const CRC_LEN: usize = 2;
/// Largest decoded frame (header + payload + CRC), in bytes.
pub const MAX_DECODED: usize = HEADER_LEN + MAX_PAYLOAD + CRC_LEN;
/// Largest encoded frame on the wire without its delimiter, in bytes (COBS adds one byte per
/// 254 bytes, plus one).
pub const MAX_ENCODED: usize = MAX_DECODED + MAX_DECODED / 254 + 1;
/// Status code a board sends when it powers up (after a reset, a watchdog, a brown-out):
/// the host restarts its time mapping and its handshake (SPEC.md, 0x06 status).
pub const STATUS_POWER_UP: u16 = 1;

pub use checksum::{crc8, crc16};
