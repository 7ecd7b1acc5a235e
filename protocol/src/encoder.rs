//! Frame encoder.

use super::message::{Message, write_payload};
use super::{ByteBuf, HEADER_LEN, MAX_DECODED, VERSION, cobs, crc16};

/// Appends one complete wire frame (COBS-encoded, `0x00`-terminated) for `msg` with sequence
/// number `seq` to `out`. `scratch` holds the decoded frame on the way (reused between calls:
/// no allocation once it has grown).
pub fn encode_frame(seq: u32, msg: &Message, scratch: &mut impl ByteBuf, out: &mut impl ByteBuf) {
    scratch.clear();
    scratch.push(VERSION);
    scratch.push(msg.msg_type() as u8);
    scratch.extend_from_slice(&seq.to_le_bytes());
    debug_assert_eq!(scratch.len(), HEADER_LEN);
    write_payload(msg, scratch);
    let crc = crc16(scratch.as_bytes());
    scratch.extend_from_slice(&crc.to_le_bytes());
    cobs::encode(scratch.as_bytes(), out);
    out.push(0);
}

/// [`encode_frame`] with its scratch on the stack ([`MAX_DECODED`] bytes): for a firmware,
/// whose `out` is a `heapless::Vec<u8, N>` of at least [`MAX_ENCODED`](crate::MAX_ENCODED) + 1
/// bytes (or the frames' own bound).
pub fn encode_frame_into(seq: u32, msg: &Message, out: &mut impl ByteBuf) {
    let mut scratch = heapless::Vec::<u8, MAX_DECODED>::new();
    encode_frame(seq, msg, &mut scratch, out);
}

/// Encoder that numbers its frames: the first frame gets sequence 0, each next one +1
/// (wrapping at 2^32).
#[derive(Default)]
pub struct Encoder {
    next_seq: u32,
    scratch: heapless::Vec<u8, MAX_DECODED>,
}

impl Encoder {
    /// A new encoder starting at sequence 0.
    pub fn new() -> Encoder {
        Encoder::default()
    }

    /// Sequence number the next frame will get.
    pub fn next_seq(&self) -> u32 {
        self.next_seq
    }

    /// Takes a sequence number without sending (a frame dropped before the wire).
    pub fn skip(&mut self) -> u32 {
        let s = self.next_seq;
        self.next_seq = self.next_seq.wrapping_add(1);
        s
    }

    /// Appends the frame for `msg` to `out`; returns its sequence number.
    pub fn encode(&mut self, msg: &Message, out: &mut impl ByteBuf) -> u32 {
        let seq = self.skip();
        encode_frame(seq, msg, &mut self.scratch, out);
        seq
    }
}
