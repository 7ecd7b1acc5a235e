//! Consistent Overhead Byte Stuffing (Cheshire & Baker, 1999): removes every `0x00` from a
//! frame so that `0x00` can delimit frames on the wire.
//!
//! Kept by hand rather than the `cobs` crate (0.5.1), whose decoder runs a state machine byte
//! by byte: `cargo bench --bench decode_calibrate` (2026-12-15, same run) gave 17.4 M
//! samples/s at N = 3 with the crate's `decode` against 28.4 M with this one (39 % slower; the
//! bar was 10 %), 4.7 M against 10.1 M at N = 32. `protocol/tests/vectors.rs` checks the round trip
//! and the vectors of SPEC.md.

/// Appends the COBS encoding of `input` to `out` (no delimiter).
pub fn encode(input: &[u8], out: &mut impl crate::ByteBuf) {
    let mut code_at = out.len();
    out.push(0);
    let mut code: u8 = 1;
    for &b in input {
        if b == 0 {
            out.set(code_at, code);
            code_at = out.len();
            out.push(0);
            code = 1;
        } else {
            out.push(b);
            code += 1;
            if code == 0xFF {
                out.set(code_at, code);
                code_at = out.len();
                out.push(0);
                code = 1;
            }
        }
    }
    out.set(code_at, code);
}

/// Why a COBS block could not be decoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CobsError {
    /// A code byte of zero (cannot occur between delimiters; kept for completeness).
    ZeroCode,
    /// A code byte points past the end of the frame.
    Truncated,
    /// The decoded frame would not fit the output buffer.
    TooLong,
}

/// Decodes one COBS frame (without its delimiter) into `out`; returns the decoded length.
///
/// Without a 0xFF code (every frame shorter than 254 bytes), the decoded frame is the input
/// shifted by one with each later code byte replaced by a zero: one copy, then a walk over the
/// code bytes. A 0xFF code falls back to the block-by-block loop.
#[inline]
pub fn decode(input: &[u8], out: &mut [u8]) -> Result<usize, CobsError> {
    let Some(n) = input.len().checked_sub(1) else {
        return Ok(0);
    };
    if n > out.len() {
        // Decoding never grows a frame, but it may shrink it: only the slow path knows.
        return decode_blocks(input, out);
    }
    let mut i = 0;
    while i < input.len() {
        let code = input[i] as usize;
        if code == 0 {
            return Err(CobsError::ZeroCode);
        }
        if code == 0xFF {
            return decode_blocks(input, out);
        }
        i += code;
    }
    if i > input.len() {
        return Err(CobsError::Truncated);
    }
    out[..n].copy_from_slice(&input[1..]);
    let mut i = input[0] as usize;
    while i < input.len() {
        out[i - 1] = 0;
        i += input[i] as usize;
    }
    Ok(n)
}

/// The general decoder, block by block.
fn decode_blocks(input: &[u8], out: &mut [u8]) -> Result<usize, CobsError> {
    let mut i = 0;
    let mut o = 0;
    while i < input.len() {
        let code = input[i] as usize;
        if code == 0 {
            return Err(CobsError::ZeroCode);
        }
        i += 1;
        let n = code - 1;
        if i + n > input.len() {
            return Err(CobsError::Truncated);
        }
        if o + n > out.len() {
            return Err(CobsError::TooLong);
        }
        out[o..o + n].copy_from_slice(&input[i..i + n]);
        o += n;
        i += n;
        if code != 0xFF && i < input.len() {
            if o >= out.len() {
                return Err(CobsError::TooLong);
            }
            out[o] = 0;
            o += 1;
        }
    }
    Ok(o)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn roundtrip(data: &[u8]) {
        let mut enc = Vec::new();
        encode(data, &mut enc);
        assert!(!enc.contains(&0), "encoded contains zero: {enc:?}");
        let mut out = vec![0u8; data.len() + 8];
        let n = decode(&enc, &mut out).unwrap();
        assert_eq!(&out[..n], data);
    }

    #[test]
    fn known_vectors() {
        // From the COBS paper / Wikipedia examples.
        let mut e = Vec::new();
        encode(&[0x00], &mut e);
        assert_eq!(e, [0x01, 0x01]);
        e.clear();
        encode(&[0x11, 0x22, 0x00, 0x33], &mut e);
        assert_eq!(e, [0x03, 0x11, 0x22, 0x02, 0x33]);
        e.clear();
        encode(&[0x11, 0x00, 0x00, 0x00], &mut e);
        assert_eq!(e, [0x02, 0x11, 0x01, 0x01, 0x01]);
    }

    #[test]
    fn roundtrips_including_long_runs() {
        roundtrip(&[]);
        roundtrip(&[0]);
        roundtrip(&[1; 253]);
        roundtrip(&[1; 254]);
        roundtrip(&[1; 255]);
        roundtrip(&[1; 600]);
        let mixed: Vec<u8> = (0..1000u32).map(|i| (i % 7) as u8).collect();
        roundtrip(&mixed);
    }

    proptest::proptest! {
        /// The one-copy fast path and the block loop agree on any run between delimiters, valid or
        /// not.
        #[test]
        fn fast_path_equals_block_loop(input in proptest::collection::vec(1u8..=255, 0..700)) {
            let mut a = [0u8; 1024];
            let mut b = [0u8; 1024];
            let ra = decode(&input, &mut a);
            let rb = decode_blocks(&input, &mut b);
            proptest::prop_assert_eq!(ra, rb);
            if let Ok(n) = ra {
                proptest::prop_assert_eq!(&a[..n], &b[..n]);
            }
        }
    }

    #[test]
    fn truncated_is_an_error() {
        let mut out = [0u8; 16];
        assert_eq!(decode(&[0x05, 1, 2], &mut out), Err(CobsError::Truncated));
    }
}

#[cfg(test)]
mod crate_agrees {
    //! The `cobs` crate (a peer implementation) against this one.
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn encoding_and_decoding_agree_with_the_cobs_crate(
            data in proptest::collection::vec(prop_oneof![Just(0u8), any::<u8>()], 0..700)
        ) {
            let mut ours = Vec::new();
            super::encode(&data, &mut ours);
            prop_assert_eq!(&ours, &::cobs::encode_vec(&data));
            let mut back = vec![0u8; data.len() + 1];
            let n = super::decode(&ours, &mut back).unwrap();
            prop_assert_eq!(&back[..n], &data[..]);
            prop_assert_eq!(::cobs::decode_vec(&ours).unwrap(), data);
        }
    }
}
