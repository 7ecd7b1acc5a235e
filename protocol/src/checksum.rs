//! The link's checks: CRC-16/IBM-3740 (poly 0x1021, init 0xFFFF, no reflection, xorout 0x0000,
//! check 0x29B1) sliced by 16 bytes for UART frames, and CRC-8/SAE-J1850 for CAN frames.
//!
//! A frame is a few dozen bytes, so the classic byte-at-a-time table (one dependent lookup per
//! byte) dominated decoding. Here 16 bytes cost 16 independent lookups in 16 tables
//! (`T[k][b]` = the CRC of byte `b` followed by `k` zero bytes, from state 0). A length that is
//! not a multiple of 16 is padded in front with zeros, starting from the state that 8 * pad
//! zero bits turn into 0xFFFF (`PRE[pad]`), so every input runs as whole blocks.
//! `tests::matches_the_catalogue_crate` checks it against the `crc` crate on random inputs.
//!
//! Kept by hand, not the `crc` crate's `Crc<u16, Table<16>>`, because the crate is slower
//! here: `cargo bench --bench decode_calibrate` (2026-12-15, same run) gave 23.7 M samples/s
//! at N = 3 with the crate against 28.4 M with this (17 % slower; the bar was 10 %),
//! and 9.1 M against 10.1 M at N = 32.

const POLY: u16 = 0x1021;
/// The initial value of CRC-16/IBM-3740.
const INIT: u16 = 0xFFFF;

const fn make_tables() -> [[u16; 256]; 16] {
    let mut t = [[0u16; 256]; 16];
    let mut b = 0;
    while b < 256 {
        let mut s = (b as u16) << 8;
        let mut bit = 0;
        while bit < 8 {
            s = if s & 0x8000 != 0 {
                (s << 1) ^ POLY
            } else {
                s << 1
            };
            bit += 1;
        }
        t[0][b] = s;
        b += 1;
    }
    let mut k = 1;
    while k < 16 {
        let mut b = 0;
        while b < 256 {
            let prev = t[k - 1][b];
            t[k][b] = (prev << 8) ^ t[0][(prev >> 8) as usize];
            b += 1;
        }
        k += 1;
    }
    t
}

/// The state that `8 * pad` zero bits carry to [`INIT`], for pad = 0..16.
const fn make_pre() -> [u16; 16] {
    let mut pre = [0u16; 16];
    let mut pad = 0;
    while pad < 16 {
        let mut s = INIT;
        let mut bit = 0;
        while bit < 8 * pad {
            // Inverse of one shift step: bit 0 is set only if the polynomial was added.
            s = if s & 1 != 0 {
                ((s ^ POLY) >> 1) | 0x8000
            } else {
                s >> 1
            };
            bit += 1;
        }
        pre[pad] = s;
        pad += 1;
    }
    pre
}

static TABLES: [[u16; 256]; 16] = make_tables();
static PRE: [u16; 16] = make_pre();

#[inline(always)]
fn block(s: u16, b: &[u8; 16]) -> u16 {
    let t = &TABLES;
    let [hi, lo] = s.to_be_bytes();
    t[15][(b[0] ^ hi) as usize]
        ^ t[14][(b[1] ^ lo) as usize]
        ^ t[13][b[2] as usize]
        ^ t[12][b[3] as usize]
        ^ t[11][b[4] as usize]
        ^ t[10][b[5] as usize]
        ^ t[9][b[6] as usize]
        ^ t[8][b[7] as usize]
        ^ t[7][b[8] as usize]
        ^ t[6][b[9] as usize]
        ^ t[5][b[10] as usize]
        ^ t[4][b[11] as usize]
        ^ t[3][b[12] as usize]
        ^ t[2][b[13] as usize]
        ^ t[1][b[14] as usize]
        ^ t[0][b[15] as usize]
}

/// CRC-16/IBM-3740 of `bytes`.
pub fn crc16(bytes: &[u8]) -> u16 {
    let head = bytes.len() % 16;
    let (mut s, rest) = if head == 0 {
        (INIT, bytes)
    } else {
        let pad = 16 - head;
        let mut first = [0u8; 16];
        first[pad..].copy_from_slice(&bytes[..head]);
        (block(PRE[pad], &first), &bytes[head..])
    };
    for c in rest.chunks_exact(16) {
        s = block(s, c.try_into().expect("16-byte chunk"));
    }
    s
}

/// CRC-8/SAE-J1850 (poly 0x1D, init 0xFF, no reflection, xorout 0xFF, check 0x4B) of
/// `bytes`: the end-to-end check of every CAN frame (SPEC.md section 7), from the `crc`
/// crate's catalogue (8-byte frames: its one-table form is what a hand-written one would be).
#[inline]
pub fn crc8(bytes: &[u8]) -> u8 {
    static CRC8: crc::Crc<u8> = crc::Crc::<u8>::new(&crc::CRC_8_SAE_J1850);
    CRC8.checksum(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const REFERENCE: ::crc::Crc<u16> = ::crc::Crc::<u16>::new(&::crc::CRC_16_IBM_3740);

    #[test]
    fn check_value_and_empty_input() {
        assert_eq!(crc16(b"123456789"), 0x29B1);
        assert_eq!(crc16(b""), INIT);
    }

    #[test]
    fn every_length_up_to_80_matches() {
        let data: Vec<u8> = (0..80u32).map(|i| (i * 37 + 11) as u8).collect();
        for n in 0..=data.len() {
            assert_eq!(
                crc16(&data[..n]),
                REFERENCE.checksum(&data[..n]),
                "length {n}"
            );
        }
    }

    #[test]
    fn crc8_matches_the_catalogue_crate() {
        let reference = ::crc::Crc::<u8>::new(&::crc::CRC_8_SAE_J1850);
        assert_eq!(crc8(b"123456789"), 0x4B);
        let data: Vec<u8> = (0..40u32).map(|i| (i * 91 + 7) as u8).collect();
        for n in 0..=data.len() {
            assert_eq!(
                crc8(&data[..n]),
                reference.checksum(&data[..n]),
                "length {n}"
            );
        }
    }

    proptest! {
        #[test]
        fn matches_the_catalogue_crate(data in proptest::collection::vec(any::<u8>(), 0..600)) {
            prop_assert_eq!(crc16(&data), REFERENCE.checksum(&data));
        }
    }
}
