//! ns per sample of each live estimator at N = 3, 8 and 32 (`optimal` and `paper-dynamic` in
//! their steady state), and of `optimal` behind the failing-gyro detector
//! (`optimal+isolate`, what `run` uses by default). The input is seeded white noise around a small rate, cycled from a
//! 4096-sample buffer: a constant input would let the states decay into subnormal numbers and
//! measure the FPU's slow path instead of the filter.

use criterion::{Criterion, criterion_group, criterion_main};
use gyrobridge::estimate::{ArrayNoise, Estimator, EstimatorKind, Isolating, Tuning, build};
use nalgebra::DMatrix;
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    for n in [3usize, 8, 32] {
        let corr = DMatrix::from_fn(n, n, |i, j| if i == j { 1.0 } else { 0.1 });
        // Fast-converging drifts so that `optimal` reaches its steady state in the warm-up.
        let noise = ArrayNoise::from_ieee952(&vec![0.3; n], &vec![5e4; n], &corr, &corr, 1000.0);
        let tuning = Tuning::default();
        let mut g = c.benchmark_group(format!("estimator_n{n}"));
        let names = ["mean", "blue", "paper-static", "paper-dynamic", "optimal"];
        for name in names.into_iter().chain(["optimal+isolate"]) {
            let kind = |s: &str| s.parse::<EstimatorKind>().unwrap();
            let mut e: Box<dyn Estimator> = match name.strip_suffix("+isolate") {
                Some(inner) => Box::new(Isolating::new(kind(inner), &noise, &tuning).unwrap()),
                None => build(kind(name), &noise, &tuning).unwrap(),
            };
            let mut rng = rand::rngs::StdRng::seed_from_u64(7);
            let ys: Vec<Vec<f64>> = (0..4096)
                .map(|_| {
                    (0..n)
                        .map(|i| {
                            let w: f64 = StandardNormal.sample(&mut rng);
                            0.5 + 0.01 * i as f64 + 0.3 * w
                        })
                        .collect()
                })
                .collect();
            for k in 0..30_000 {
                e.update(k as f64 * 1e-3, &ys[k % ys.len()]);
            }
            let mut k = 30_000usize;
            g.bench_function(name, |b| {
                b.iter(|| {
                    k += 1;
                    let y = &ys[k % 4096];
                    black_box(e.update(k as f64 * 1e-3, black_box(y)).rate_dps)
                })
            });
        }
        g.finish();
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
