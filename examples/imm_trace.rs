//! Writes a JSON trace of the `adaptive` filter as the textbook IMM (mixing floor 0: every
//! mixing weight kept) for tools/imm_check.py to replay with filterpy's IMMEstimator: each
//! model's joint matrices, the prior, the transition matrix, the measurements, and after
//! every sample our fused rate, drifts, rate variance and mode probabilities.
//! Usage: cargo run --release --example imm_trace [uniform] > trace.json
//!
//! By default gyros that differ (the bank of joint filters); with `uniform`, independent
//! identical gyros, where the bank runs as four-state motion filters sharing the differential
//! drift modes (`estimate/adaptive.rs`), checked against filterpy's joint filters.

use gyrobridge::estimate::{
    Adaptive, AdaptiveConfig, ArrayNoise, DEFAULT_JERK_PSDS, Estimator, Optimal, OptimalConfig,
    Tuning,
};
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
    let cfg = AdaptiveConfig {
        mix_floor: 0.0,
        ..AdaptiveConfig::from_tuning(&Tuning::default())
    };
    let mut f = Adaptive::new(&noise, &cfg).unwrap();
    assert_eq!(f.is_split(), uniform);
    // Each model's joint matrices, as the joint filter under that PSD has them.
    let models: Vec<serde_json::Value> = DEFAULT_JERK_PSDS
        .iter()
        .map(|&q| {
            let o = Optimal::new(
                &noise,
                &OptimalConfig {
                    jerk_psd: q,
                    steady_state: false,
                    ..OptimalConfig::from_tuning(&Tuning::default())
                },
            )
            .unwrap();
            let (fm, qm, h, r) = o.model();
            serde_json::json!({"jerk_psd": q, "F": mat(&fm), "Q": mat(&qm), "H": mat(&h), "R": mat(&r)})
        })
        .collect();
    let dim = n + 3;
    let mut p0 = vec![vec![0.0; dim]; dim];
    p0[0][0] = 1.0;
    p0[1][1] = cfg.rate_prior_dps.powi(2);
    p0[2][2] = (cfg.rate_prior_dps * 10.0).powi(2);
    for (i, row) in p0.iter_mut().enumerate().skip(3) {
        row[i] = cfg.drift_prior_dps.powi(2);
    }
    let m = cfg.jerk_psds.len();
    let leave = cfg.switch_rate_hz * noise.dt_s;
    let trans: Vec<Vec<f64>> = (0..m)
        .map(|i| {
            (0..m)
                .map(|j| {
                    if i == j {
                        1.0 - leave
                    } else {
                        leave / (m - 1) as f64
                    }
                })
                .collect()
        })
        .collect();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(42);
    let (mut zs, mut out) = (vec![], vec![]);
    for k in 0..2000 {
        let t = k as f64 * noise.dt_s;
        // Rest, then a slow swing: the probabilities move between the models.
        let truth = if k < 800 {
            0.0
        } else {
            5.0 * (2.0 * std::f64::consts::PI * 1.0 * (t - 0.8)).sin()
        };
        let z: Vec<f64> = (0..n)
            .map(|i| {
                let e: f64 = StandardNormal.sample(&mut rng);
                truth + 0.01 * i as f64 + noise.white_cov_dps2[(i, i)].sqrt() * e
            })
            .collect();
        let e = f.update(t, &z).clone();
        out.push(serde_json::json!({
            "rate_dps": e.rate_dps,
            "rate_var_dps2": e.rate_sigma_dps.powi(2),
            "drift_dps": e.drift_dps,
            "mu": f.mode_probabilities(),
        }));
        zs.push(z);
    }
    println!(
        "{}",
        serde_json::json!({
            "models": models, "P0": p0, "trans": trans, "mu0": vec![1.0 / m as f64; m],
            "z": zs, "ours": out,
        })
    );
}
