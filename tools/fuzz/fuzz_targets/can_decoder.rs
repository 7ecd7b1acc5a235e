//! The CAN sample assembler and message decoder on arbitrary frames (13 input bytes per frame:
//! identifier, flags, length, data): never a panic, whatever the order, repeats or gaps.
#![no_main]
use gyrobridge::protocol::can::{CanDecoder, CanFrame};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let mut dec = CanDecoder::new(0x100);
    for c in data.chunks_exact(12) {
        let id = u32::from(u16::from_le_bytes([c[0], c[1]]));
        let flags = c[2];
        let len = c[3] % 9;
        let mut d = [0u8; 8];
        d.copy_from_slice(&c[4..12]);
        // Mostly the board's own identifiers, sometimes anything.
        let id = if flags & 0x80 == 0 {
            0x100 + id % 0x60
        } else {
            id & 0x7FF
        };
        let f = CanFrame {
            id: if flags & 1 != 0 {
                id | (u32::from(c[1]) << 11)
            } else {
                id
            },
            extended: flags & 1 != 0,
            remote: flags & 2 != 0,
            len,
            data: d,
        };
        let _ = dec.result_part(&f);
        let _ = dec.push(&f);
    }
    let _ = dec.counters();
});
