//! Writes a JSON trace of the `optimal` filter (model, measurements, state and covariance
//! after every update) for tools/filterpy_check.py to replay with filterpy.
//! Usage: cargo run --release --example filter_trace [uniform] > trace.json
//!
//! By default gyros that differ (the joint filter as written); with `uniform`, `run`'s
//! default model (the MPU-6000 preset, independent gyros) and steady-state forms on, so the
//! trace is the uniform array's split filter (`estimate/split.rs`), checked against
//! filterpy's joint filter.

use gyrobridge::estimate::{ArrayNoise, Estimator, Optimal, OptimalConfig};
use nalgebra::DMatrix;
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};

fn mat(m: &DMatrix<f64>) -> serde_json::Value {
    serde_json::json!(
        (0..m.nrows())
            .map(|i| (0..m.ncols()).map(|j| m[(i, j)]).collect::<Vec<_>>())
            .collect::<Vec<_>>()
    )
}

fn main() {
    let n = 3;
    let uniform = std::env::args().nth(1).as_deref() == Some("uniform");
    let corr = |r: f64| DMatrix::from_fn(n, n, |i, j| if i == j { 1.0 } else { r });
    let noise = if uniform {
        ArrayNoise::from_ieee952(&[0.3; 3], &[10.0; 3], &corr(0.0), &corr(0.0), 1000.0)
    } else {
        ArrayNoise::from_ieee952(
            &[0.3, 0.35, 0.4],
            &[10.0, 12.0, 8.0],
            &corr(0.3),
            &corr(0.2),
            1000.0,
        )
    };
    let cfg = OptimalConfig {
        jerk_psd: 1e3,
        static_until_s: None,
        zupt_sigma_dps: 1e-4,
        drift_prior_dps: 1.0,
        rate_prior_dps: 100.0,
        steady_state: uniform,
    };
    let mut f = Optimal::new(&noise, &cfg).unwrap();
    assert_eq!(f.is_split(), uniform);
    let (fm, q, h, r) = f.model();
    let x0 = f.state();
    let p0 = f.covariance();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(42);
    let (mut zs, mut xs, mut ps) = (vec![], vec![], vec![]);
    for k in 0..2000 {
        let t = k as f64 * noise.dt_s;
        let truth = 20.0 * (2.0 * std::f64::consts::PI * 2.0 * t).sin();
        let z: Vec<f64> = (0..n)
            .map(|i| {
                let e: f64 = StandardNormal.sample(&mut rng);
                truth + 0.01 * i as f64 + 0.2 * e
            })
            .collect();
        f.update(t, &z);
        zs.push(z);
        xs.push(f.state());
        ps.push(mat(&f.covariance()));
    }
    let out = serde_json::json!({
        "F": mat(&fm), "Q": mat(&q), "H": mat(&h), "R": mat(&r),
        "x0": x0, "P0": mat(&p0), "z": zs, "x": xs, "P": ps,
    });
    println!("{out}");
}
