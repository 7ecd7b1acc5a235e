//! The synthetic sample stream shared by the decode benchmark and the profiling example.

use gyrobridge::board::Board;
use gyrobridge::protocol::*;

/// `frames` encoded sample frames of `n` gyros, and the board that describes them.
pub fn stream(n: usize, frames: usize) -> (Vec<u8>, Board) {
    let mut enc = Encoder::new();
    let mut out = Vec::new();
    for k in 0..frames {
        let counts: Vec<i32> = (0..n)
            .map(|i| 8_388_608 + ((k * 31 + i * 977) % 40_000) as i32)
            .collect();
        enc.encode(
            &Message::Sample(Sample {
                tick: (k as u32).wrapping_mul(1000),
                counts: Counts::from_slice(&counts).unwrap(),
                temperature_centi_c: Some(2500),
            }),
            &mut out,
        );
    }
    let info = BoardInfo {
        serial: gyrobridge::protocol::bounded("bench"),
        firmware: [1, 0, 0],
        sample_rate_hz: 1000,
        tick_rate_hz: 1_000_000,
        adc_bits: 24,
        polarity: Polarity::Unipolar,
        has_temperature: true,
        vref_v: 5.0,
        channels: std::iter::repeat_n(
            ChannelInfo {
                scale_factor_mv_per_dps: 4.3759,
                null_v: 2.5,
            },
            n,
        )
        .collect(),
    };
    (out, Board::from_info(&info))
}
