//! Decode + calibrate throughput, samples per second, for N = 3 and N = 32.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use gyrobridge::board::Board;
use gyrobridge::calibrate::Calibration;
use gyrobridge::protocol::*;
use std::hint::black_box;

fn stream(n: usize, frames: usize) -> (Vec<u8>, Board) {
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
        serial: "bench".into(),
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
    (out, Board::from_info(&info))
}

fn bench(c: &mut Criterion) {
    for n in [3usize, 32] {
        let frames = 100_000;
        let (bytes, board) = stream(n, frames);
        let cal = Calibration::new(&board);
        let mut g = c.benchmark_group(format!("decode_calibrate_n{n}"));
        g.throughput(Throughput::Elements(frames as u64));
        g.bench_function("4k_chunks", |b| {
            let mut rates = vec![0.0; n];
            b.iter(|| {
                let mut d = Decoder::new();
                let mut acc = 0.0;
                for chunk in bytes.chunks(4096) {
                    d.push(chunk);
                    while let Some(ev) = d.poll() {
                        if let Event::Frame(Frame {
                            message: Message::Sample(s),
                            ..
                        }) = ev
                        {
                            cal.rates_dps(s.counts.as_slice(), &mut rates);
                            acc += rates[0];
                        }
                    }
                }
                black_box(acc)
            })
        });
        g.finish();
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
