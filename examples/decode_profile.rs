//! Decodes and calibrates a synthetic stream once (for profilers: callgrind, perf).
use gyrobridge::board::Board;
use gyrobridge::calibrate::Calibration;
use gyrobridge::protocol::*;

fn main() {
    let n = 3;
    let mut enc = Encoder::new();
    let mut bytes = Vec::new();
    for k in 0..200_000usize {
        let counts: Vec<i32> = (0..n)
            .map(|i| 8_388_608 + ((k * 31 + i * 977) % 40_000) as i32)
            .collect();
        enc.encode(
            &Message::Sample(Sample {
                tick: (k as u32).wrapping_mul(1000),
                counts: Counts::from_slice(&counts).unwrap(),
                temperature_centi_c: Some(2500),
            }),
            &mut bytes,
        );
    }
    let info = BoardInfo {
        serial: "p".into(),
        firmware: [1, 0, 0],
        sample_rate_hz: 1000,
        tick_rate_hz: 1_000_000,
        adc_bits: 24,
        polarity: Polarity::Unipolar,
        has_temperature: true,
        vref_v: 5.0,
        channels: vec![
            ChannelInfo {
                scale_factor_mv_per_dps: 4.3759,
                null_v: 2.5
            };
            n
        ],
    };
    let cal = Calibration::new(&Board::from_info(&info));
    let t = std::time::Instant::now();
    let mut d = Decoder::new();
    let mut rates = vec![0.0; n];
    let mut acc = 0.0;
    for chunk in bytes.chunks(4096) {
        d.push(chunk);
        while let Some(Event::Frame(Frame {
            message: Message::Sample(s),
            ..
        })) = d.poll()
        {
            cal.rates_dps(s.counts.as_slice(), &mut rates);
            acc += rates[0];
        }
    }
    println!("{acc} {:?}", t.elapsed());
}
