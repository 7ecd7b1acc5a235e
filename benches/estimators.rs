//! ns per sample of each live estimator under `run`'s default noise model (the MPU-6000
//! preset: ARW 0.3 deg/sqrt(h), RRW 10 deg/h/sqrt(h), independent gyros, 1 kHz) at N = 3, 8,
//! 16 and 32, from the first sample (no warm-up), and of `optimal` behind the failing-gyro
//! detector (`optimal+isolate`, what `run` uses by default). A second group,
//! `general_n{N}`, runs `optimal` on a model whose gyros differ (not the uniform split), after
//! a warm-up that lets its gain freeze. The input is seeded white noise around a small
//! rate, cycled from a 4096-sample buffer: a constant input would let the states decay into
//! subnormal numbers and measure the FPU's slow path instead of the filter.

use criterion::{Criterion, criterion_group, criterion_main};
use gyrobridge::estimate::{ArrayNoise, Estimator, EstimatorKind, Isolating, Tuning, build};
use nalgebra::DMatrix;
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use std::hint::black_box;

fn inputs(n: usize) -> Vec<Vec<f64>> {
    let mut rng = rand::rngs::StdRng::seed_from_u64(7);
    (0..4096)
        .map(|_| {
            (0..n)
                .map(|i| {
                    let w: f64 = StandardNormal.sample(&mut rng);
                    0.5 + 0.01 * i as f64 + 0.16 * w
                })
                .collect()
        })
        .collect()
}

fn run(
    g: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>,
    name: &str,
    mut e: Box<dyn Estimator>,
    ys: &[Vec<f64>],
    warm_up: usize,
) {
    for k in 0..warm_up {
        e.update(k as f64 * 1e-3, &ys[k % ys.len()]);
    }
    let mut k = warm_up;
    g.bench_function(name, |b| {
        b.iter(|| {
            k += 1;
            let y = &ys[k % 4096];
            black_box(e.update(k as f64 * 1e-3, black_box(y)).rate_dps)
        })
    });
}

fn bench(c: &mut Criterion) {
    let kind = |s: &str| s.parse::<EstimatorKind>().unwrap();
    let tuning = Tuning::default();
    for n in [3usize, 8, 16, 32] {
        let eye = DMatrix::identity(n, n);
        let noise = ArrayNoise::from_ieee952(&vec![0.3; n], &vec![10.0; n], &eye, &eye, 1000.0);
        let ys = inputs(n);
        let mut g = c.benchmark_group(format!("estimator_n{n}"));
        let names = [
            "mean",
            "blue",
            "paper-static",
            "paper-dynamic",
            "optimal",
            "adaptive",
        ];
        for name in names {
            run(
                &mut g,
                name,
                build(kind(name), &noise, &tuning).unwrap(),
                &ys,
                0,
            );
        }
        let iso = Box::new(Isolating::new(kind("optimal"), &noise, &tuning).unwrap());
        run(&mut g, "optimal+isolate", iso, &ys, 0);
        g.finish();
    }
    for n in [3usize, 8, 32] {
        // Gyros that differ, fast-converging drifts so that the gain freezes in the warm-up.
        let corr = DMatrix::from_fn(n, n, |i, j| if i == j { 1.0 } else { 0.1 });
        let arw: Vec<f64> = (0..n).map(|i| 0.3 + 0.01 * i as f64).collect();
        let noise = ArrayNoise::from_ieee952(&arw, &vec![5e4; n], &corr, &corr, 1000.0);
        let ys = inputs(n);
        let mut g = c.benchmark_group(format!("general_n{n}"));
        run(
            &mut g,
            "optimal_frozen",
            build(kind("optimal"), &noise, &tuning).unwrap(),
            &ys,
            30_000,
        );
        g.finish();
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
