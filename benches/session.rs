//! Sessions: replay throughput (recorded link reads through the pipeline with the optimal
//! estimator, no sinks) and the MCAP write path, samples per second, N = 3.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use gyrobridge::pipeline::{
    CalibratedSample, Discard, EstimatorConfig, Event, Output, Processor, RunOptions,
};
use gyrobridge::protocol::*;
use gyrobridge::session::{McapRecorder, SessionMeta};
use std::hint::black_box;

const SAMPLES: usize = 200_000;

/// A recorded link: board info, then samples, in 4 KiB reads.
fn link_bytes() -> Vec<u8> {
    let mut enc = Encoder::new();
    let mut out = Vec::new();
    enc.encode(
        &Message::BoardInfo(BoardInfo {
            serial: gyrobridge::protocol::bounded("bench"),
            firmware: [1, 0, 0],
            sample_rate_hz: 1000,
            tick_rate_hz: 1_000_000,
            adc_bits: 24,
            polarity: Polarity::Unipolar,
            has_temperature: false,
            vref_v: 5.0,
            channels: [ChannelInfo {
                scale_factor_mv_per_dps: 4.3759,
                null_v: 2.5,
            }; 3]
                .into_iter()
                .collect(),
        }),
        &mut out,
    );
    for k in 0..SAMPLES {
        let counts: Vec<i32> = (0..3)
            .map(|i| 8_388_608 + ((k * 31 + i * 977) % 4000) as i32)
            .collect();
        enc.encode(
            &Message::Sample(Sample {
                tick: (k as u32).wrapping_mul(1000),
                counts: Counts::from_slice(&counts).unwrap(),
                temperature_centi_c: None,
            }),
            &mut out,
        );
    }
    out
}

fn options(rrw_dphsh: f64) -> RunOptions {
    RunOptions {
        estimator: Some(EstimatorConfig {
            kind: gyrobridge::estimate::EstimatorKind::Optimal,
            model: None,
            default_gyro: gyrobridge::noise::GyroNoise {
                arw_dpsh: 0.3,
                bias_instability_dph: 4.6,
                rrw_dphsh,
                ..Default::default()
            },
            tuning: gyrobridge::estimate::Tuning::default(),
            isolate: true,
        }),
        send_results_hz: Some(0.0),
        ..RunOptions::default()
    }
}

fn bench(c: &mut Criterion) {
    let bytes = link_bytes();
    let mut g = c.benchmark_group("session");
    g.sample_size(10);
    g.throughput(Throughput::Elements(SAMPLES as u64));
    // A fast-converging drift model reaches the steady-state gain within the first samples
    // (the long-session case); the MPU-6000 model stays in the time-varying phase (with its
    // convergence check every sample) for all 200 000.
    for (name, rrw) in [
        ("replay_optimal_steady_n3", 5e4),
        ("replay_optimal_converging_n3", 10.0),
    ] {
        let opts = options(rrw);
        g.bench_function(name, |b| {
            b.iter(|| {
                let mut p = Processor::new(&opts);
                let mut sink = Discard;
                for (k, chunk) in bytes.chunks(4096).enumerate() {
                    let t = k as i64 * 1_000_000;
                    p.receive(chunk, t, t as f64 * 1e-9, &mut sink);
                }
                black_box(p.bridge.samples())
            })
        });
    }
    let sample = CalibratedSample {
        seq: 0,
        board_time_ns: 0,
        host_time_ns: 1_797_000_000_000_000_000,
        rx_time_ns: 1_797_000_000_000_000_000,
        rates_dps: vec![0.1, -0.2, 0.3],
        counts: Counts::from_slice(&[1, 2, 3]).unwrap(),
        temperature_c: None,
        estimate: None,
        lost_before: 0,
        late: false,
        tick_glitch: false,
        out_of_range: 0,
    };
    let with_estimate = CalibratedSample {
        estimate: Some(gyrobridge::estimate::Estimate {
            rate_dps: 0.0123456789,
            rate_sigma_dps: 0.00123456789,
            drift_dps: vec![0.001234567, -0.002345678, 0.003456789],
            drift_sigma_dps: vec![0.0001234567, 0.0001234567, 0.0001234567],
            nis: Some(2.87654321),
            isolated_mask: 0,
        }),
        ..sample.clone()
    };
    let meta = SessionMeta {
        version: "bench".into(),
        framing: Default::default(),
        estimator: None,
        send_results_hz: None,
        board_toml: None,
        link: None,
    };
    for (name, sample) in [
        ("mcap_write_samples_n3", &sample),
        ("mcap_write_samples_and_estimates_n3", &with_estimate),
    ] {
        g.bench_function(name, |b| {
            b.iter(|| {
                let mut r = McapRecorder::new(
                    std::io::Cursor::new(Vec::with_capacity(16 << 20)),
                    std::path::Path::new("bench.mcap"),
                    &meta,
                )
                .unwrap();
                let mut s = (*sample).clone();
                for k in 0..SAMPLES as u32 {
                    s.seq = k;
                    s.rx_time_ns += 1_000_000;
                    s.host_time_ns += 1_000_000;
                    r.event(&Event::Sample(&s)).unwrap();
                }
                r.finish().unwrap();
                black_box(r.messages)
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
