//! Decode + calibrate throughput, samples per second, for N = 3 and N = 32.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use gyrobridge::calibrate::Calibration;
use gyrobridge::protocol::*;
use std::hint::black_box;

#[path = "support/stream.rs"]
mod stream;
use stream::stream;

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
                    while let Some(ev) = d.poll_ref() {
                        if let EventRef::Frame(Frame {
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
