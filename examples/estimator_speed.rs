//! ns per sample of `run --estimator optimal` (optimal behind the failing-gyro
//! detector) under each preset's noise model, independent gyros at 1 kHz, from the first
//! sample (a fresh estimator over 200 000 samples of seeded noisy input), at N = 3, 8, 16,
//! 32; one JSON object per line (for tools/bench_cli.py, which times filterpy beside it).
//! Usage: cargo run --release --example estimator_speed [adaptive]
//!
//! With `adaptive`: `run`'s default, the IMM filter, instead (its 12 default models;
//! mpu6000 noise, N = 3, 8, 16 and 32, 50 000 samples), for the same script's filterpy
//! IMMEstimator beside it.
//!
//! As `run` does, each gyro's bias instability (the preset's B) is a Gauss-Markov state at
//! the preset's correlation time (a uniform array: the split with five-state motion
//! filters). With `plain` after either: without it (white noise and RRW only); with
//! `differ`: the gyros' ARWs 1 % apart, as in a model file from `allan --model` (the joint
//! filters then run joint: 3 + 2N states).

use gyrobridge::estimate::{
    Adaptive, AdaptiveConfig, ArrayNoise, Estimator, EstimatorKind, Isolating, Tuning,
};
use gyrobridge::sim::Preset;
use nalgebra::DMatrix;
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};

fn main() {
    let presets = [
        ("mpu6000", Preset::Mpu6000),
        ("stim300", Preset::Stim300),
        ("adis16448", Preset::Adis16448),
        ("low", Preset::Low),
        ("mid", Preset::Mid),
        ("high", Preset::High),
        ("array", Preset::Array),
        ("paper", Preset::Paper),
    ];
    let args: Vec<String> = std::env::args().skip(1).collect();
    let adaptive = args.iter().any(|a| a == "adaptive");
    let gm = !args.iter().any(|a| a == "plain");
    let differ = args.iter().any(|a| a == "differ");
    let (steps, presets, sizes): (usize, &[_], &[usize]) = if adaptive {
        (50_000, &presets[..1], &[3, 8, 16, 32])
    } else {
        (200_000, &presets[..], &[3, 8, 16, 32])
    };
    for &(name, preset) in presets {
        for &n in sizes {
            let g = preset.noise(1000.0);
            let eye = DMatrix::identity(n, n);
            let arw: Vec<f64> = (0..n)
                .map(|i| g.arw_dpsh * if differ { 1.0 + 0.01 * i as f64 } else { 1.0 })
                .collect();
            let noise = ArrayNoise::from_ieee952(&arw, &vec![g.rrw_dphsh; n], &eye, &eye, 1000.0);
            let noise = if gm {
                noise.with_bias_instability(
                    &vec![g.bias_instability_dph; n],
                    &vec![g.bias_instability_tau_s; n],
                    &eye,
                )
            } else {
                noise
            };
            // The joint bank at large N is slow: fewer samples there.
            let steps = if adaptive && gm && n > 8 {
                steps / 25
            } else {
                steps
            };
            let sigma = noise.white_cov_dps2[(0, 0)].sqrt();
            let mut rng = rand::rngs::StdRng::seed_from_u64(7);
            let ys: Vec<Vec<f64>> = (0..4096)
                .map(|_| {
                    (0..n)
                        .map(|i| {
                            let w: f64 = StandardNormal.sample(&mut rng);
                            0.5 + 0.01 * i as f64 + sigma * w
                        })
                        .collect()
                })
                .collect();
            let mut e: Box<dyn Estimator> = if adaptive {
                Box::new(
                    Adaptive::new(&noise, &AdaptiveConfig::from_tuning(&Tuning::default()))
                        .unwrap(),
                )
            } else {
                Box::new(
                    Isolating::new(EstimatorKind::Optimal, &noise, &Tuning::default()).unwrap(),
                )
            };
            let t0 = std::time::Instant::now();
            let mut sink = 0.0;
            for k in 0..steps {
                sink += e.update(k as f64 * 1e-3, &ys[k % ys.len()]).rate_dps;
            }
            let ns = t0.elapsed().as_secs_f64() * 1e9 / steps as f64;
            println!(
                "{}",
                serde_json::json!({"preset": name, "n": n, "ns_per_sample": ns, "check": sink.is_finite()})
            );
        }
    }
}
