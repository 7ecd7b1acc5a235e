//! ns per sample of each live estimator at N = 3, 8 and 32 (`optimal` in its steady state).

use criterion::{Criterion, criterion_group, criterion_main};
use gyrobridge::estimate::{ArrayNoise, Tuning, build};
use nalgebra::DMatrix;
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    for n in [3usize, 8, 32] {
        let corr = DMatrix::from_fn(n, n, |i, j| if i == j { 1.0 } else { 0.1 });
        // Fast-converging drifts so that `optimal` reaches its steady state in the warm-up.
        let noise = ArrayNoise::from_ieee952(&vec![0.3; n], &vec![5e4; n], &corr, &corr, 1000.0);
        let tuning = Tuning::default();
        let mut g = c.benchmark_group(format!("estimator_n{n}"));
        for name in ["mean", "blue", "paper-static", "paper-dynamic", "optimal"] {
            let mut e = build(name, &noise, &tuning).unwrap();
            let y: Vec<f64> = (0..n).map(|i| 0.01 * i as f64).collect();
            for k in 0..30_000 {
                e.update(k as f64 * 1e-3, &y);
            }
            let mut k = 30_000u64;
            g.bench_function(name, |b| {
                b.iter(|| {
                    k += 1;
                    black_box(e.update(k as f64 * 1e-3, black_box(&y)).rate_dps)
                })
            });
        }
        g.finish();
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
