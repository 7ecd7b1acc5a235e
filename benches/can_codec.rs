//! CAN frame decoding and the SLCAN text codec, frames per second (N = 3 samples: a sync and
//! two data frames each).

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use gyrobridge::protocol::can::{CanDecoder, CanEncoder, CanFrame, DEFAULT_BASE_ID};
use gyrobridge::protocol::codec::{CanHost, Codec};
use gyrobridge::protocol::slcan::{SlcanParser, write_frame};
use gyrobridge::protocol::{Counts, Message, Sample};
use std::hint::black_box;

fn frames(samples: u32) -> Vec<CanFrame> {
    let mut enc = CanEncoder::new(DEFAULT_BASE_ID);
    let mut out = Vec::new();
    for k in 0..samples {
        let s = Sample {
            tick: k * 1000,
            counts: Counts::from_slice(&[
                8_000_000 + (k % 977) as i32,
                8_100_000 - (k % 311) as i32,
                7_900_000 + (k % 101) as i32,
            ])
            .unwrap(),
            temperature_centi_c: None,
        };
        enc.encode(&Message::Sample(s), &mut out);
    }
    out
}

fn bench(c: &mut Criterion) {
    let fr = frames(100_000);
    let mut text = Vec::new();
    for f in &fr {
        write_frame(f, None, &mut text);
    }
    let mut g = c.benchmark_group("can");
    g.throughput(Throughput::Elements(fr.len() as u64));
    g.bench_function("decode_frames", |b| {
        b.iter(|| {
            let mut d = CanDecoder::new(DEFAULT_BASE_ID);
            let mut n = 0u64;
            for f in &fr {
                n += u64::from(d.push(f).is_some());
            }
            black_box(n)
        })
    });
    g.bench_function("slcan_write", |b| {
        let mut out = Vec::with_capacity(text.len());
        b.iter(|| {
            out.clear();
            for f in &fr {
                write_frame(f, None, &mut out);
            }
            black_box(out.len())
        })
    });
    g.bench_function("slcan_parse_4k_chunks", |b| {
        b.iter(|| {
            let mut p = SlcanParser::new();
            let mut n = 0u64;
            for chunk in text.chunks(4096) {
                p.push(chunk);
                while let Some(l) = p.poll() {
                    n += u64::from(l.is_ok());
                }
            }
            black_box(n)
        })
    });
    g.bench_function("slcan_host_parse_and_decode", |b| {
        b.iter(|| {
            let mut h = CanHost::slcan(DEFAULT_BASE_ID, None, false);
            let mut n = 0u64;
            for chunk in text.chunks(4096) {
                h.push(chunk);
                while h.poll_ref().is_some() {
                    n += 1;
                }
            }
            black_box(n)
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
