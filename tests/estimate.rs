//! T0: the estimators against truth drawn from their own models (Monte-Carlo, seeded).

use gyrobridge::estimate::*;
use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};

fn equi(n: usize, rho: f64) -> DMatrix<f64> {
    DMatrix::from_fn(n, n, |i, j| if i == j { 1.0 } else { rho })
}

fn normals(rng: &mut rand_chacha::ChaCha8Rng, n: usize) -> DVector<f64> {
    DVector::from_fn(n, |_, _| StandardNormal.sample(rng))
}

/// Truth from the joint model: white-jerk rate, random-walk drifts, correlated white noise.
struct Truth {
    rate: Vec<f64>,
    x: Vec<DVector<f64>>,
    y: Vec<Vec<f64>>,
}

fn simulate(noise: &ArrayNoise, jerk_psd: f64, steps: usize, seed: u64, drift0: f64) -> Truth {
    simulate_from(noise, jerk_psd, steps, seed, drift0, 0.0, 0.0)
}

/// As `simulate`, with the initial rate, acceleration and drifts drawn from the filter's
/// prior (`rate_prior`, 10 x `rate_prior`, `drift_prior`), so that the prior is honest.
fn simulate_from(
    noise: &ArrayNoise,
    jerk_psd: f64,
    steps: usize,
    seed: u64,
    drift0: f64,
    rate_prior: f64,
    drift_prior: f64,
) -> Truth {
    let n = noise.n();
    let t = noise.dt_s;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let qm = DMatrix::from_row_slice(
        3,
        3,
        &[
            t.powi(5) / 20.0,
            t.powi(4) / 8.0,
            t.powi(3) / 6.0,
            t.powi(4) / 8.0,
            t.powi(3) / 3.0,
            t * t / 2.0,
            t.powi(3) / 6.0,
            t * t / 2.0,
            t,
        ],
    ) * jerk_psd;
    let lm = qm.cholesky().map(|c| c.l()).unwrap_or(DMatrix::zeros(3, 3));
    let lr = noise.white_cov_dps2.clone().cholesky().unwrap().l();
    let lb = (noise.drift_rw_dps2_per_s.clone() * t)
        .cholesky()
        .map(|c| c.l())
        .unwrap_or(DMatrix::zeros(n, n));
    let mut x = DVector::zeros(n + 3);
    let z = normals(&mut rng, n + 3);
    x[1] = rate_prior * z[1];
    x[2] = 10.0 * rate_prior * z[2];
    for i in 0..n {
        x[3 + i] = drift0 * (i as f64 - 1.0) + drift_prior * z[3 + i];
    }
    let mut out = Truth {
        rate: vec![],
        x: vec![],
        y: vec![],
    };
    for _ in 0..steps {
        let (p, w, a) = (x[0], x[1], x[2]);
        x[0] = p + t * w + t * t / 2.0 * a;
        x[1] = w + t * a;
        let dm = &lm * normals(&mut rng, 3);
        for k in 0..3 {
            x[k] += dm[k];
        }
        let db = &lb * normals(&mut rng, n);
        for i in 0..n {
            x[3 + i] += db[i];
        }
        let v = &lr * normals(&mut rng, n);
        out.y.push((0..n).map(|i| x[1] + x[3 + i] + v[i]).collect());
        out.rate.push(x[1]);
        out.x.push(x.clone());
    }
    out
}

fn noise3(rho_white: f64, rrw: f64) -> ArrayNoise {
    ArrayNoise::from_ieee952(
        &[6.0; 3],
        &[rrw; 3],
        &equi(3, rho_white),
        &equi(3, 0.2),
        1000.0,
    )
}

#[test]
fn optimal_error_matches_its_own_sigma_and_nees_is_honest() {
    // Monte-Carlo over seeds: drift errors vary slowly, so one run holds few independent
    // draws of them; NEES is a statement about the ensemble.
    let noise = noise3(0.3, 60.0);
    let jerk = 1e3;
    let cfg = OptimalConfig {
        jerk_psd: jerk,
        static_until_s: None,
        zupt_sigma_dps: 1e-4,
        drift_prior_dps: 1e-3,
        rate_prior_dps: 1e-3,
        steady_state: true,
    };
    let (mut se, mut sig2, mut nis, mut count) = (0.0, 0.0, 0.0, 0.0);
    let (mut nees, mut nees_count) = (0.0, 0.0);
    for seed in 0..24 {
        let truth = simulate_from(&noise, jerk, 6_000, 100 + seed, 0.0, 1e-3, 1e-3);
        let mut f = Optimal::new(&noise, &cfg).unwrap();
        for (k, y) in truth.y.iter().enumerate() {
            let e = f.update(k as f64 * noise.dt_s, y).clone();
            if k < 3_000 {
                continue;
            }
            se += (e.rate_dps - truth.rate[k]).powi(2);
            sig2 += e.rate_sigma_dps.powi(2);
            nis += e.nis.unwrap();
            count += 1.0;
            if k % 500 == 0 {
                // NEES over [omega, alpha, b_1..b_N] (phi is never observed).
                let x = f.state();
                let p = f.covariance();
                let err = DVector::from_fn(5, |a, _| x[a + 1] - truth.x[k][a + 1]);
                let ps = DMatrix::from_fn(5, 5, |a, b| p[(a + 1, b + 1)]);
                nees += (err.transpose() * ps.try_inverse().unwrap() * &err)[(0, 0)];
                nees_count += 1.0;
            }
        }
    }
    let rms = (se / count).sqrt();
    let sigma = (sig2 / count).sqrt();
    assert!(
        (rms / sigma - 1.0).abs() < 0.05,
        "rms {rms} vs predicted {sigma}"
    );
    assert!(
        (nis / count / 3.0 - 1.0).abs() < 0.05,
        "mean NIS {}",
        nis / count
    );
    let mean_nees = nees / nees_count;
    assert!(
        (mean_nees / 5.0 - 1.0).abs() < 0.2,
        "mean NEES {mean_nees} over {nees_count} draws"
    );
}

#[test]
fn optimal_equals_the_blue_bound_when_it_cannot_average_over_time() {
    // Static white case with drifts known to be zero and a motion model that lets the rate
    // jump every sample: nothing to average over time, so the filter is the BLUE.
    let noise = noise3(0.4, 0.0);
    let truth = simulate(&noise, 0.0, 20_000, 9, 0.0);
    let cfg = OptimalConfig {
        jerk_psd: 1e15,
        static_until_s: None,
        zupt_sigma_dps: 1e-4,
        drift_prior_dps: 1e-9,
        rate_prior_dps: 100.0,
        steady_state: true,
    };
    let mut f = Optimal::new(&noise, &cfg).unwrap();
    let mut se = 0.0;
    for (k, y) in truth.y.iter().enumerate() {
        let e = f.update(k as f64 * noise.dt_s, y);
        se += (e.rate_dps - truth.rate[k]).powi(2);
    }
    let rms = (se / truth.y.len() as f64).sqrt();
    let bound = noise.blue_variance_dps2().sqrt();
    assert!(
        (rms / bound - 1.0).abs() < 0.05,
        "rms {rms} vs BLUE {bound}"
    );
    let mut b = Blue::new(&noise).unwrap();
    let se_b: f64 = truth
        .y
        .iter()
        .zip(&truth.rate)
        .map(|(y, r)| (b.update(0.0, y).rate_dps - r).powi(2))
        .sum();
    let rms_b = (se_b / truth.y.len() as f64).sqrt();
    assert!(
        (rms / rms_b - 1.0).abs() < 0.05,
        "optimal {rms} vs blue {rms_b}"
    );
    // The plain mean is worse than BLUE only when the noise is unequal; here equal: same.
    let mut m = Mean::new(&noise);
    let se_m: f64 = truth
        .y
        .iter()
        .zip(&truth.rate)
        .map(|(y, r)| (m.update(0.0, y).rate_dps - r).powi(2))
        .sum();
    assert!(((se_m / se_b).sqrt() - 1.0).abs() < 0.02);
}

#[test]
fn dc_gain_is_one_for_every_live_estimator() {
    let noise = noise3(0.0, 0.0);
    let tuning = Tuning {
        static_until_s: None,
        ..Tuning::default()
    };
    let rate = 10.0;
    for kind in EstimatorKind::ALL {
        let name = kind.name();
        let mut e = build(kind, &noise, &tuning).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        let sigma = noise.white_cov_dps2[(0, 0)].sqrt();
        let mut sum = 0.0;
        let steps = 30_000;
        let mut count = 0.0;
        for k in 0..steps {
            let y: Vec<f64> = (0..3)
                .map(|_| {
                    let z: f64 = StandardNormal.sample(&mut rng);
                    rate + sigma * z
                })
                .collect::<Vec<f64>>();
            let out = e.update(k as f64 * noise.dt_s, &y).rate_dps;
            if k >= steps / 2 {
                sum += out;
                count += 1.0;
            }
        }
        let gain = sum / count / rate;
        if name == "paper-static" {
            // As written, the paper's static filter barely moves (q_w = 1e-4 var): its dc
            // gain after 30 s is far from 1. This is the honest finding of docs/estimation.md section 4.
            assert!(gain < 0.99, "{name}: dc gain {gain}");
        } else {
            assert!((gain - 1.0).abs() < 0.01, "{name}: dc gain {gain}");
        }
    }
}

#[test]
fn zero_rate_update_makes_the_common_mode_drift_observable() {
    let c = equi(3, 0.0);
    let noise = ArrayNoise::from_ieee952(&[0.6; 3], &[0.0; 3], &c, &c, 1000.0);
    let truth = simulate(&noise, 0.0, 10_000, 3, 0.05);
    let mut y = truth.y.clone();
    for row in &mut y {
        for v in row.iter_mut() {
            *v += 0.2; // common-mode drift 0.2 deg/s on every gyro
        }
    }
    let run = |static_until_s| {
        let cfg = OptimalConfig {
            jerk_psd: 1e2,
            static_until_s,
            zupt_sigma_dps: 1e-4,
            drift_prior_dps: 1.0,
            rate_prior_dps: 100.0,
            steady_state: true,
        };
        let mut f = Optimal::new(&noise, &cfg).unwrap();
        let mut tail = 0.0;
        for (k, row) in y.iter().enumerate() {
            let r = f.update(k as f64 * noise.dt_s, row).rate_dps;
            if k >= 8_000 {
                tail += r / 2_000.0;
            }
        }
        tail
    };
    let with = run(Some(5.0));
    let without = run(None);
    assert!(with.abs() < 0.02, "with ZUPT: {with}");
    assert!(
        without > 0.1,
        "without ZUPT the common mode stays in the rate: {without}"
    );
}

#[test]
fn rts_is_at_least_as_good_as_the_filter() {
    let noise = noise3(0.2, 60.0);
    let jerk = 1e3;
    let truth = simulate(&noise, jerk, 4_000, 8, 0.0);
    let cfg = OptimalConfig {
        jerk_psd: jerk,
        static_until_s: None,
        zupt_sigma_dps: 1e-4,
        drift_prior_dps: 1e-3,
        rate_prior_dps: 1e-3,
        steady_state: false,
    };
    let times: Vec<f64> = (0..truth.y.len()).map(|k| k as f64 * noise.dt_s).collect();
    let smooth = rts_smooth(&noise, &cfg, &times, &truth.y).unwrap();
    let mut f = Optimal::new(&noise, &cfg).unwrap();
    let (mut se_f, mut se_s) = (0.0, 0.0);
    for (k, y) in truth.y.iter().enumerate() {
        let e = f.update(times[k], y);
        if k > 1000 {
            se_f += (e.rate_dps - truth.rate[k]).powi(2);
            se_s += (smooth[k].0 - truth.rate[k]).powi(2);
        }
    }
    assert!(se_s < se_f * 0.9, "smoother {se_s} vs filter {se_f}");
}

#[test]
fn the_frozen_gain_gives_what_the_time_varying_filter_gives() {
    // Fast-converging drifts (large RRW) so that the steady state is reached quickly; gyros
    // that differ, so that the filter is not the uniform array's exact split.
    let noise = ArrayNoise::from_ieee952(
        &[0.3, 0.35, 0.4],
        &[5e4; 3],
        &equi(3, 0.2),
        &equi(3, 0.1),
        1000.0,
    );
    let truth = simulate(&noise, 1e3, 20_000, 12, 0.0);
    let mut cfg = OptimalConfig {
        jerk_psd: 1e3,
        static_until_s: None,
        zupt_sigma_dps: 1e-4,
        drift_prior_dps: 1e-2,
        rate_prior_dps: 1e-2,
        steady_state: true,
    };
    let mut fast = Optimal::new(&noise, &cfg).unwrap();
    assert!(!fast.is_split());
    cfg.steady_state = false;
    let mut exact = Optimal::new(&noise, &cfg).unwrap();
    let (mut worst, mut worst_sigma): (f64, f64) = (0.0, 0.0);
    let mut froze_at = None;
    for (k, y) in truth.y.iter().enumerate() {
        let a = fast.update(k as f64 * noise.dt_s, y).clone();
        let b = exact.update(k as f64 * noise.dt_s, y).clone();
        if fast.is_steady() {
            froze_at.get_or_insert(k);
            worst = worst.max((a.rate_dps - b.rate_dps).abs());
            worst_sigma = worst_sigma.max((a.rate_sigma_dps / b.rate_sigma_dps - 1.0).abs());
        }
    }
    let froze_at = froze_at.expect("steady state reached");
    assert!(froze_at < 15_000, "froze at {froze_at}");
    assert!(worst < 1e-6, "steady-state output differs by {worst} deg/s");
    assert!(
        worst_sigma < 1e-6,
        "steady-state sigma differs by {worst_sigma} (relative)"
    );
}

/// Runs `fast` (freezes its gain) beside `exact` (never does) over `y` and returns the sample
/// at which `fast` froze and the worst differences after it: states (deg/s), rate sigma and
/// drift sigma (relative). The NIS must agree too.
fn compare_frozen<E: Estimator>(
    mut fast: E,
    mut exact: E,
    is_steady: fn(&E) -> bool,
    y: &[Vec<f64>],
    dt_s: f64,
) -> (usize, f64, f64, f64) {
    let (mut worst, mut worst_sigma, mut worst_drift_sigma): (f64, f64, f64) = (0.0, 0.0, 0.0);
    let mut froze_at = None;
    for (k, y) in y.iter().enumerate() {
        let a = fast.update(k as f64 * dt_s, y).clone();
        let b = exact.update(k as f64 * dt_s, y).clone();
        if is_steady(&fast) {
            froze_at.get_or_insert(k);
            worst = worst.max((a.rate_dps - b.rate_dps).abs());
            for i in 0..y.len() {
                worst = worst.max((a.drift_dps[i] - b.drift_dps[i]).abs());
                worst_drift_sigma = worst_drift_sigma
                    .max((a.drift_sigma_dps[i] / b.drift_sigma_dps[i] - 1.0).abs());
            }
            worst_sigma = worst_sigma.max((a.rate_sigma_dps / b.rate_sigma_dps - 1.0).abs());
            let (na, nb) = (a.nis.unwrap(), b.nis.unwrap());
            assert!(
                (na - nb).abs() < 1e-6 * (1.0 + nb),
                "nis {na} vs {nb} at {k}"
            );
        }
    }
    let froze_at = froze_at.expect("steady state reached");
    (froze_at, worst, worst_sigma, worst_drift_sigma)
}

#[test]
fn the_paper_filters_frozen_give_what_the_time_varying_filters_give() {
    // The paper's white-noise gyros at 1 kHz, with drift, over a moving truth.
    let noise =
        ArrayNoise::from_ieee952(&[0.3; 3], &[5.0; 3], &equi(3, 0.0), &equi(3, 0.0), 1000.0);
    let truth = simulate(&noise, 10.0, 60_000, 21, 0.01);
    let t = Tuning::default();
    let dynamic = || PaperDynamic::new(&noise, t.paper_rho, t.jerk_psd).unwrap();
    let stat = || PaperStatic::new(&noise, t.paper_rho).unwrap();
    let results = [
        (
            "paper-dynamic",
            compare_frozen(
                dynamic(),
                dynamic().time_varying(),
                PaperDynamic::is_steady,
                &truth.y,
                noise.dt_s,
            ),
        ),
        (
            "paper-static",
            compare_frozen(
                stat(),
                stat().time_varying(),
                PaperStatic::is_steady,
                &truth.y,
                noise.dt_s,
            ),
        ),
    ];
    for (name, (froze_at, worst, worst_sigma, worst_drift_sigma)) in results {
        assert!(froze_at < 50_000, "{name} froze at {froze_at}");
        assert!(worst < 1e-9, "{name}: output differs by {worst} deg/s");
        assert!(
            worst_sigma < 1e-6,
            "{name}: rate sigma differs by {worst_sigma}"
        );
        assert!(
            worst_drift_sigma < 1e-7,
            "{name}: drift sigma differs by {worst_drift_sigma}"
        );
        eprintln!(
            "{name}: froze at {froze_at}, worst {worst:e} deg/s, sigma {worst_sigma:e}, \
             drift sigma {worst_drift_sigma:e}"
        );
    }
}

#[test]
fn a_uniform_array_runs_the_joint_filter_split_exactly_from_the_first_sample() {
    // The default model (MPU-6000 preset: ARW 0.3 deg/sqrt(h), RRW 10 deg/h/sqrt(h)) with
    // independent gyros, and an equicorrelated one; a zero-rate update at the start in one.
    // The last cases with the bias instability as Gauss-Markov states (B deg/h, tau s).
    let cases = [
        (3, 0.0, 0.0, None, 40_000, None),
        (3, 0.3, 0.2, Some(0.5), 40_000, None),
        (8, -0.1, 0.4, None, 10_000, None),
        (32, 0.1, 0.0, Some(0.2), 1_500, None),
        (3, 0.0, 0.0, None, 40_000, Some((4.6, 2.0))),
        (3, 0.3, 0.2, Some(0.5), 40_000, Some((30.0, 0.5))),
        (16, 0.1, 0.3, Some(0.2), 3_000, Some((30.0, 1.0))),
    ];
    for (n, rho_white, rho_drift, zupt, steps, gm) in cases {
        let noise = ArrayNoise::from_ieee952(
            &vec![0.3; n],
            &vec![10.0; n],
            &equi(n, rho_white),
            &equi(n, rho_drift),
            1000.0,
        );
        let noise = match gm {
            Some((b, tau)) => {
                noise.with_bias_instability(&vec![b; n], &vec![Some(tau); n], &equi(n, rho_drift))
            }
            None => noise,
        };
        let tuning = Tuning {
            static_until_s: zupt,
            ..Tuning::default()
        };
        let mut cfg = OptimalConfig::from_tuning(&tuning);
        let mut fast = Optimal::new(&noise, &cfg).unwrap();
        assert!(fast.is_split(), "n = {n}: uniform, so split");
        cfg.steady_state = false;
        let mut exact = Optimal::new(&noise, &cfg).unwrap();
        let truth = simulate(&noise, tuning.jerk_psd, steps, 40 + n as u64, 0.05);
        let (mut worst, mut worst_sigma, mut worst_nis): (f64, f64, f64) = (0.0, 0.0, 0.0);
        for (k, y) in truth.y.iter().enumerate() {
            let t = k as f64 * noise.dt_s;
            let a = fast.update(t, y).clone();
            let b = exact.update(t, y).clone();
            worst = worst.max((a.rate_dps - b.rate_dps).abs());
            worst_sigma = worst_sigma.max((a.rate_sigma_dps / b.rate_sigma_dps - 1.0).abs());
            for i in 0..n {
                worst = worst.max((a.drift_dps[i] - b.drift_dps[i]).abs());
                worst_sigma =
                    worst_sigma.max((a.drift_sigma_dps[i] / b.drift_sigma_dps[i] - 1.0).abs());
            }
            let (na, nb) = (a.nis.unwrap(), b.nis.unwrap());
            worst_nis = worst_nis.max((na - nb).abs() / (1.0 + nb));
        }
        eprintln!(
            "n = {n}: outputs {worst:.2e} deg/s, sigma {worst_sigma:.2e}, nis {worst_nis:.2e}"
        );
        assert!(worst < 1e-9, "n = {n}: output differs by {worst} deg/s");
        assert!(
            worst_sigma < 1e-6,
            "n = {n}: sigma differs by {worst_sigma}"
        );
        assert!(worst_nis < 1e-6, "n = {n}: nis differs by {worst_nis}");
        // The covariance and state the split reports are the joint filter's.
        let (pa, pb) = (fast.covariance(), exact.covariance());
        let dim = pb.nrows();
        assert_eq!(pa.nrows(), dim);
        for i in 1..dim {
            for j in 1..dim {
                let scale = (pb[(i, i)] * pb[(j, j)]).sqrt();
                assert!(
                    (pa[(i, j)] - pb[(i, j)]).abs() < 1e-6 * scale,
                    "n = {n}: P[{i},{j}] {} vs {}",
                    pa[(i, j)],
                    pb[(i, j)]
                );
            }
        }
        let (xa, xb) = (fast.state(), exact.state());
        assert_eq!(xa.len(), dim);
        for i in 1..dim {
            assert!((xa[i] - xb[i]).abs() < 1e-9, "n = {n}: x[{i}]");
        }
    }
}

/// Three gyros whose drift is a Gauss-Markov bias instability (B `b_dph` deg/h, correlation
/// time `tau_s`) plus an RRW of `rrw_dphsh`, ARWs that differ (so no split), drift
/// correlation 0.3.
fn gm_noise(b_dph: f64, tau_s: f64, rrw_dphsh: f64, rate_hz: f64) -> ArrayNoise {
    ArrayNoise::from_ieee952(
        &[0.3, 0.35, 0.4],
        &[rrw_dphsh; 3],
        &equi(3, 0.1),
        &equi(3, 0.3),
        rate_hz,
    )
    .with_bias_instability(&[b_dph; 3], &[Some(tau_s); 3], &equi(3, 0.3))
}

/// At rest: white noise, RRW and a Gauss-Markov drift per gyro drawn here from their
/// definitions (`g' = -g / tau + w`, stationary sigma `gm_sigma_dps(B)`, correlated by
/// `C_b`), not from the filter's matrices. Returns the measurements and each step's true
/// drifts (deg/s).
fn simulate_gm(
    noise: &ArrayNoise,
    b_dph: f64,
    tau_s: f64,
    steps: usize,
    seed: u64,
) -> (Vec<Vec<f64>>, Vec<Vec<f64>>) {
    let n = noise.n();
    let t = noise.dt_s;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let lc = equi(n, 0.3).cholesky().unwrap().l();
    let lr = noise.white_cov_dps2.clone().cholesky().unwrap().l();
    let lk = (noise.drift_rw_dps2_per_s.clone() * t)
        .cholesky()
        .unwrap()
        .l();
    let sigma = gm_sigma_dps(b_dph);
    let phi = (-t / tau_s).exp();
    let mut g = &lc * normals(&mut rng, n) * sigma;
    let mut rw = DVector::zeros(n);
    let (mut ys, mut drifts) = (vec![], vec![]);
    for _ in 0..steps {
        g = g * phi + &lc * normals(&mut rng, n) * (sigma * (1.0 - phi * phi).sqrt());
        rw += &lk * normals(&mut rng, n);
        let v = &lr * normals(&mut rng, n);
        ys.push((0..n).map(|i| g[i] + rw[i] + v[i]).collect());
        drifts.push((0..n).map(|i| g[i] + rw[i]).collect());
    }
    (ys, drifts)
}

/// The time-varying joint filter with a zero-rate update for the first 10 s, a slow motion
/// model (jerk PSD 0.01), and the drift prior the stationary sigma of a bias instability
/// of `b_dph` deg/h.
fn calibrated_at_rest(b_dph: f64) -> OptimalConfig {
    OptimalConfig {
        static_until_s: Some(10.0),
        drift_prior_dps: gm_sigma_dps(b_dph),
        steady_state: false,
        ..OptimalConfig::from_tuning(&Tuning {
            jerk_psd: 1e-2,
            ..Tuning::default()
        })
    }
}

/// Issue 19, item 2: with the bias instability as Gauss-Markov states the joint filter's
/// sigma tells the truth where the drift wanders and comes back; the same filter without
/// them (white noise and RRW only) believes the calibrated drift stays put.
#[test]
fn gauss_markov_states_keep_the_sigma_honest_after_a_zero_rate_calibration() {
    let (b_dph, tau_s, rate_hz) = (30.0, 20.0, 100.0);
    let with = gm_noise(b_dph, tau_s, 0.5, rate_hz);
    let without = ArrayNoise {
        gauss_markov: None,
        ..with.clone()
    };
    // A zero-rate update for 10 s, then 50 s at rest that the filter does not know of.
    let cfg = calibrated_at_rest(b_dph);
    let seeds = 24;
    let mut stats = vec![];
    for noise in [&with, &without] {
        let (mut se, mut nees, mut drift_nees, mut count) = (0.0, 0.0, 0.0, 0.0);
        for seed in 0..seeds {
            let (ys, drifts) = simulate_gm(&with, b_dph, tau_s, 6_000, 300 + seed);
            let mut f = Optimal::new(noise, &cfg).unwrap();
            for (k, y) in ys.iter().enumerate() {
                let e = f.update(k as f64 * with.dt_s, y);
                if k >= 2_000 && k % 50 == 0 {
                    se += e.rate_dps.powi(2);
                    nees += (e.rate_dps / e.rate_sigma_dps).powi(2);
                    for (i, d) in drifts[k].iter().enumerate() {
                        drift_nees += ((e.drift_dps[i] - d) / e.drift_sigma_dps[i]).powi(2) / 3.0;
                    }
                    count += 1.0;
                }
            }
        }
        stats.push((
            (se / count).sqrt() * 3600.0,
            nees / count,
            drift_nees / count,
        ));
    }
    let ((rms_gm, nees_gm, dnees_gm), (rms_rw, nees_rw, dnees_rw)) = (stats[0], stats[1]);
    eprintln!(
        "with Gauss-Markov states: rms {rms_gm:.3} deg/h, rate NEES {nees_gm:.3}, drift NEES \
         {dnees_gm:.3}; without: rms {rms_rw:.3} deg/h, rate NEES {nees_rw:.3}, drift NEES \
         {dnees_rw:.3}"
    );
    assert!((0.7..1.4).contains(&nees_gm), "rate NEES {nees_gm}");
    assert!((0.7..1.4).contains(&dnees_gm), "drift NEES {dnees_gm}");
    assert!(dnees_rw > 5.0, "without: drift NEES {dnees_rw}");
    assert!(rms_gm <= rms_rw * 1.02, "rms {rms_gm} vs {rms_rw}");
}

#[test]
fn the_frozen_gain_with_gauss_markov_states_gives_what_the_time_varying_filter_gives() {
    // An RRW large enough that the drift modes converge within the run.
    let noise = gm_noise(30.0, 2.0, 2e3, 1000.0);
    let (ys, _) = simulate_gm(&noise, 30.0, 2.0, 50_000, 5);
    let cfg = OptimalConfig {
        drift_prior_dps: gm_sigma_dps(30.0),
        ..OptimalConfig::from_tuning(&Tuning::default())
    };
    let fast = Optimal::new(&noise, &cfg).unwrap();
    assert!(!fast.is_split(), "Gauss-Markov states run joint");
    assert_eq!(fast.state().len(), 3 + 2 * 3);
    let exact = Optimal::new(
        &noise,
        &OptimalConfig {
            steady_state: false,
            ..cfg.clone()
        },
    )
    .unwrap();
    let (froze_at, worst, worst_sigma, worst_drift_sigma) =
        compare_frozen(fast, exact, Optimal::is_steady, &ys, noise.dt_s);
    eprintln!(
        "froze at {froze_at}, worst {worst:e} deg/s, sigma {worst_sigma:e}, drift sigma \
         {worst_drift_sigma:e}"
    );
    assert!(froze_at < 40_000, "froze at {froze_at}");
    assert!(worst < 1e-9, "output differs by {worst} deg/s");
    assert!(worst_sigma < 1e-6, "rate sigma differs by {worst_sigma}");
    assert!(
        worst_drift_sigma < 1e-6,
        "drift sigma differs by {worst_drift_sigma}"
    );
}

/// The same on the simulator's bias instability (flicker: a sum of nine Gauss-Markov terms
/// from 0.1 s to 1000 s, which no one term is), with the one term `allan --model` would
/// write for these gyros from an hour's record (the middle of the flat region, 20 s, over
/// 1.89: 10.6 s): the drift's NEES within a factor of 3 of honest (seen: 2.4), where without
/// the term it is 141.
#[test]
fn one_gauss_markov_term_stands_for_the_simulators_flicker() {
    use gyrobridge::noise::{GyroNoise, NoiseModel, NoiseState};
    let (b_dph, k_dphsh, rate_hz) = (30.0, 1.0, 100.0);
    let arws = [0.3, 0.35, 0.4];
    let mut model = NoiseModel::uniform(3, GyroNoise::default());
    for (g, a) in model.gyros.iter_mut().zip(arws) {
        g.arw_dpsh = a;
        g.bias_instability_dph = b_dph;
        g.rrw_dphsh = k_dphsh;
    }
    // allan's rule from the truth: tau_1 = (N / 0.664 B)^2, tau_2 = 3 (0.664 B / K)^2 held to
    // a tenth of an hour; their geometric mean over 1.8926.
    let floor = 0.664 * b_dph / 3600.0;
    let n_mean = arws.iter().sum::<f64>() / 3.0 / 60.0;
    let tau_2 = (3.0 * (floor / (k_dphsh / 216_000.0)).powi(2)).min(360.0);
    let tau = ((n_mean / floor).powi(2) * tau_2).sqrt() / 1.8926;
    let base =
        ArrayNoise::from_ieee952(&arws, &[k_dphsh; 3], &equi(3, 0.0), &equi(3, 0.0), rate_hz);
    let mut stats = vec![];
    for tau_s in [Some(tau), None] {
        let noise = base
            .clone()
            .with_bias_instability(&[b_dph; 3], &[tau_s; 3], &equi(3, 0.0));
        let cfg = calibrated_at_rest(b_dph);
        let (mut se, mut nees, mut dnees, mut count) = (0.0, 0.0, 0.0, 0.0);
        for seed in 0..16 {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(500 + seed);
            let mut st = NoiseState::new(model.clone(), &mut rng).unwrap();
            let (mut b, mut w) = ([0.0; 3], [0.0; 3]);
            let mut f = Optimal::new(&noise, &cfg).unwrap();
            for k in 0..12_000 {
                st.step(noise.dt_s, &mut rng, &mut b, &mut w);
                let y: Vec<f64> = (0..3).map(|i| b[i] + w[i]).collect();
                let e = f.update(k as f64 * noise.dt_s, &y);
                if k >= 2_000 && k % 50 == 0 {
                    se += e.rate_dps.powi(2);
                    nees += (e.rate_dps / e.rate_sigma_dps).powi(2);
                    for (i, bi) in b.iter().enumerate() {
                        dnees += ((e.drift_dps[i] - bi) / e.drift_sigma_dps[i]).powi(2) / 3.0;
                    }
                    count += 1.0;
                }
            }
        }
        stats.push(((se / count).sqrt() * 3600.0, nees / count, dnees / count));
    }
    let ((rms_gm, nees_gm, dnees_gm), (rms_rw, nees_rw, dnees_rw)) = (stats[0], stats[1]);
    eprintln!(
        "one term of {tau:.1} s: rms {rms_gm:.3} deg/h, rate NEES {nees_gm:.3}, drift NEES \
         {dnees_gm:.3}; without: rms {rms_rw:.3} deg/h, rate NEES {nees_rw:.3}, drift NEES \
         {dnees_rw:.3}"
    );
    assert!((5.0..15.0).contains(&tau), "tau {tau}");
    assert!((0.7..1.4).contains(&nees_gm), "rate NEES {nees_gm}");
    assert!(dnees_gm < 3.0, "drift NEES {dnees_gm}");
    assert!(dnees_rw > 30.0, "without: drift NEES {dnees_rw}");
    assert!(rms_gm <= rms_rw, "rms {rms_gm} vs {rms_rw}");
}
