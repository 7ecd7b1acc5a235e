//! `adaptive`: an interacting multiple-model (IMM) filter over the joint state of
//! [`super::Optimal`] (docs/estimation.md section 4).
//!
//! Every model is the joint filter `[phi, omega, alpha, b_1 .. b_N]` with the same gyro noise
//! and drift model; they differ only in the white-jerk PSD of the motion (deg^2/s^5), from
//! `0` (rest, or a constant acceleration: the exact model there) up to a PSD at which the
//! rate follows every sample (a manoeuvre). The mode is a Markov chain: in each step the
//! motion leaves its model with probability `switch_rate_hz * T`, to any other model alike.
//! Each step (Blom and Bar-Shalom's IMM):
//!
//! 1. mixing: model j starts from `x0_j = sum_i mu_i|j x_i` and
//!    `P0_j = sum_i mu_i|j (P_i + (x_i - x0_j)(x_i - x0_j)')`, with
//!    `mu_i|j = pi_ij mu_i / c_j` and `c_j = sum_i pi_ij mu_i`; weights below
//!    [`MIX_FLOOR`] are dropped (the one departure from the textbook IMM, and why: there);
//! 2. each model predicts and updates (the sequential Joseph form of `kalman.rs`);
//! 3. mode probabilities in log form: `ln mu_j = ln c_j + l_j - logsumexp`, where
//!    `l_j = -(NIS_j + ln det S_j) / 2` (the term of R alone is common to all models and
//!    cancels), so a 1000-sigma step neither underflows nor overflows anything;
//! 4. output: the mixture's mean and covariance `sum_j mu_j (P_j + (x_j - x)(x_j - x)')`.
//!
//! There is no steady-state shortcut: the mixing makes every model's covariance depend on the
//! data through the mode probabilities, so no gain converges. Cost per sample: M time-varying
//! joint filters plus the mixing, `O(M^2 (N + 3)^2 + M N (N + 3)^2)`: with the default 12
//! models about 10 us at N = 3 (README, Speed), which is why `run` keeps `optimal` as its
//! default.

use super::kalman::{Kf, Meas};
use super::optimal::joint_model;
use super::{ArrayNoise, Estimate, EstimateError, Estimator, Tuning};
use nalgebra::{DMatrix, DVector};

/// Configuration of [`Adaptive`].
#[derive(Debug, Clone, PartialEq)]
pub struct AdaptiveConfig {
    /// White-jerk PSD of each model, (deg/s^3)^2/Hz, in increasing order.
    pub jerk_psds: Vec<f64>,
    /// Expected number of mode changes per second, 1/s: in each step the motion leaves
    /// its model with probability `switch_rate_hz * T`.
    pub switch_rate_hz: f64,
    /// Zero-rate updates until this board time, s.
    pub static_until_s: Option<f64>,
    /// Standard deviation of the zero-rate pseudo-measurement, deg/s.
    pub zupt_sigma_dps: f64,
    /// Prior standard deviation of each drift, deg/s.
    pub drift_prior_dps: f64,
    /// Prior standard deviation of the rate, deg/s.
    pub rate_prior_dps: f64,
}

/// The default models' jerk PSDs, (deg/s^3)^2/Hz: rest (0: a constant rate or a constant
/// acceleration), then one rung per decade from 10^-1.5 to 10^4.5 (slow white-jerk motion,
/// where the best PSD matters most), then 1e6, 1e8, 1e12 and 1e16 (a filter that follows
/// every sample of a 120 Hz sinusoid at 1 kHz). Not tuned to any scenario: the `matched`
/// scenario's true PSD (0.1) lies half a decade from the two models beside it, the worst
/// place.
pub const DEFAULT_JERK_PSDS: [f64; 12] = [
    0.0, 3.162e-2, 3.162e-1, 3.162, 3.162e1, 3.162e2, 3.162e3, 3.162e4, 1e6, 1e8, 1e12, 1e16,
];

/// Default expected mode changes per second, 1/s: one per 100 s. It is the prior odds that
/// the evidence of a manoeuvre must beat (at 1 kHz, 1e-5 per step); a 10 deg/s step beats
/// it in one sample, while noise at rest rarely does.
pub const DEFAULT_SWITCH_RATE_HZ: f64 = 0.01;

impl AdaptiveConfig {
    /// From the shared tuning (its `jerk_psd` is not used: the models span the motion).
    pub fn from_tuning(t: &Tuning) -> AdaptiveConfig {
        AdaptiveConfig {
            jerk_psds: DEFAULT_JERK_PSDS.to_vec(),
            switch_rate_hz: DEFAULT_SWITCH_RATE_HZ,
            static_until_s: t.static_until_s,
            zupt_sigma_dps: 1e-4,
            drift_prior_dps: t.drift_prior_dps,
            rate_prior_dps: 100.0,
        }
    }
}

/// Mixing weights `mu_i|j` below this are dropped (and the rest renormalised). A weight
/// w moves model j's mean by at most `w |x_i - x_j|` but adds `w P_i`, and a manoeuvre
/// model's covariance of the acceleration is many orders above the rest model's: kept, the
/// tiny weights that a rest model gets from the other models at rest turn it into a manoeuvre
/// model (measured in eval's paper-static run: rms error 6x the rest model's alone with them,
/// within 1 % without).
pub const MIX_FLOOR: f64 = 1e-3;

/// The IMM filter.
pub struct Adaptive {
    filters: Vec<Kf>,
    /// ln of each model's probability after the last update.
    log_mu: Vec<f64>,
    /// `trans[i][j]`: probability that the motion goes from model i to model j in one step.
    trans: Vec<Vec<f64>>,
    n: usize,
    cfg: AdaptiveConfig,
    y_zupt: Vec<f64>,
    // Workspace: the models' states before mixing.
    xs: Vec<DVector<f64>>,
    ps: Vec<DMatrix<f64>>,
    mixed_x: DVector<f64>,
    d: DVector<f64>,
    out: Estimate,
}

impl Adaptive {
    /// The IMM filter for `noise`.
    pub fn new(noise: &ArrayNoise, cfg: &AdaptiveConfig) -> Result<Adaptive, EstimateError> {
        let n = noise.n();
        let m = cfg.jerk_psds.len();
        if m == 0 {
            return Err("the adaptive filter needs at least one motion model".into());
        }
        if !(cfg.switch_rate_hz >= 0.0 && cfg.switch_rate_hz * noise.dt_s < 0.5) {
            return Err(format!(
                "switch rate {} /s is not below half the sample rate",
                cfg.switch_rate_hz
            )
            .into());
        }
        if noise.white_cov_dps2.clone().cholesky().is_none() {
            return Err("white-noise covariance is not positive definite".into());
        }
        let dim = n + 3;
        let mut p0 = DMatrix::zeros(dim, dim);
        p0[(0, 0)] = 1.0;
        p0[(1, 1)] = cfg.rate_prior_dps.powi(2);
        p0[(2, 2)] = (cfg.rate_prior_dps * 10.0).powi(2);
        for i in 0..n {
            p0[(3 + i, 3 + i)] = cfg.drift_prior_dps.powi(2);
        }
        let mut filters = Vec::with_capacity(m);
        for &q in &cfg.jerk_psds {
            let model = joint_model(noise, q);
            let mut h_zupt = DMatrix::zeros(n + 1, dim);
            h_zupt.view_mut((0, 0), (n, dim)).copy_from(&model.h);
            h_zupt[(n, 1)] = 1.0;
            let mut r_zupt = DMatrix::zeros(n + 1, n + 1);
            r_zupt.view_mut((0, 0), (n, n)).copy_from(&model.r);
            r_zupt[(n, n)] = cfg.zupt_sigma_dps.powi(2);
            let mut kf = Kf::new(model, DVector::zeros(dim), p0.clone())?;
            kf.alt = Some(Meas::new(h_zupt, r_zupt)?);
            filters.push(kf);
        }
        // Leave to every other model alike.
        let leave = cfg.switch_rate_hz * noise.dt_s;
        let trans = (0..m)
            .map(|i| {
                (0..m)
                    .map(|j| match (m, j == i) {
                        (1, _) => 1.0,
                        (_, true) => 1.0 - leave,
                        (_, false) => leave / (m - 1) as f64,
                    })
                    .collect()
            })
            .collect();
        Ok(Adaptive {
            filters,
            log_mu: vec![-(m as f64).ln(); m],
            trans,
            n,
            cfg: cfg.clone(),
            y_zupt: vec![0.0; n + 1],
            xs: vec![DVector::zeros(dim); m],
            ps: vec![DMatrix::zeros(dim, dim); m],
            mixed_x: DVector::zeros(dim),
            d: DVector::zeros(dim),
            out: Estimate {
                drift_dps: vec![0.0; n],
                drift_sigma_dps: vec![0.0; n],
                ..Estimate::default()
            },
        })
    }

    /// Each model's probability after the last sample, in the order of `jerk_psds`.
    pub fn mode_probabilities(&self) -> Vec<f64> {
        self.log_mu.iter().map(|l| l.exp()).collect()
    }

    /// The jerk PSDs of the models, (deg/s^3)^2/Hz.
    pub fn jerk_psds(&self) -> &[f64] {
        &self.cfg.jerk_psds
    }

    /// Mixing: every model's starting point for this step.
    fn mix(&mut self) {
        let m = self.filters.len();
        for (i, f) in self.filters.iter().enumerate() {
            self.xs[i].copy_from(&f.x);
            self.ps[i].copy_from(&f.p);
        }
        let mu: Vec<f64> = self.log_mu.iter().map(|l| l.exp()).collect();
        for j in 0..m {
            let c: f64 = (0..m).map(|i| self.trans[i][j] * mu[i]).sum();
            if c <= 0.0 {
                continue;
            }
            let mut w: Vec<f64> = (0..m).map(|i| self.trans[i][j] * mu[i] / c).collect();
            w.iter_mut().for_each(|v| {
                if *v < MIX_FLOOR {
                    *v = 0.0
                }
            });
            let total: f64 = w.iter().sum();
            w.iter_mut().for_each(|v| *v /= total);
            self.mixed_x.fill(0.0);
            for (i, &wi) in w.iter().enumerate() {
                if wi > 0.0 {
                    self.mixed_x.axpy(wi, &self.xs[i], 1.0);
                }
            }
            let f = &mut self.filters[j];
            f.x.copy_from(&self.mixed_x);
            f.p.fill(0.0);
            for (i, &wi) in w.iter().enumerate() {
                if wi > 0.0 {
                    for (a, b) in f.p.as_mut_slice().iter_mut().zip(self.ps[i].as_slice()) {
                        *a += wi * b;
                    }
                    self.d.copy_from(&self.xs[i]);
                    self.d -= &self.mixed_x;
                    f.p.ger(wi, &self.d, &self.d, 1.0);
                }
            }
        }
    }

    /// The predicted mode probabilities `c_j` (before this step's likelihoods), as logs.
    fn log_prior(&self) -> Vec<f64> {
        let m = self.filters.len();
        let mu: Vec<f64> = self.log_mu.iter().map(|l| l.exp()).collect();
        (0..m)
            .map(|j| (0..m).map(|i| self.trans[i][j] * mu[i]).sum::<f64>().ln())
            .collect()
    }
}

impl Estimator for Adaptive {
    fn name(&self) -> &'static str {
        "adaptive"
    }

    fn update(&mut self, t_s: f64, rates_dps: &[f64]) -> &Estimate {
        let zupt = self.cfg.static_until_s.is_some_and(|until| t_s < until);
        let n = self.n;
        let log_c = self.log_prior();
        self.mix();
        if zupt {
            self.y_zupt[..n].copy_from_slice(rates_dps);
            self.y_zupt[n] = 0.0;
        }
        let mut log_post = vec![f64::NEG_INFINITY; self.filters.len()];
        let mut nis_all = vec![f64::NAN; self.filters.len()];
        for (j, f) in self.filters.iter_mut().enumerate() {
            if !log_c[j].is_finite() {
                continue;
            }
            f.predict();
            let res = if zupt {
                f.update_alt(&self.y_zupt)
            } else {
                f.update(rates_dps)
            };
            if let Ok(nis) = res
                && nis.is_finite()
            {
                log_post[j] = log_c[j] - 0.5 * (nis + f.last_log_det);
                nis_all[j] = nis;
            }
        }
        let top = log_post.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        if !top.is_finite() {
            self.out.rate_dps = f64::NAN;
            self.out.nis = None;
            return &self.out;
        }
        let lse = top + log_post.iter().map(|l| (l - top).exp()).sum::<f64>().ln();
        for (lm, lp) in self.log_mu.iter_mut().zip(&log_post) {
            *lm = lp - lse;
        }
        // The mixture's mean and the diagonal of its covariance (over the models that gave a
        // likelihood).
        let mu: Vec<f64> = self
            .log_mu
            .iter()
            .zip(&nis_all)
            .map(|(l, v)| if v.is_finite() { l.exp() } else { 0.0 })
            .collect();
        let total: f64 = mu.iter().sum();
        let mu: Vec<f64> = mu.iter().map(|m| m / total).collect();
        let mean = |k: usize| -> f64 {
            self.filters
                .iter()
                .zip(&mu)
                .map(|(f, w)| w * f.x[k])
                .sum::<f64>()
        };
        let var = |k: usize, xk: f64| -> f64 {
            self.filters
                .iter()
                .zip(&mu)
                .map(|(f, w)| w * (f.p[(k, k)] + (f.x[k] - xk).powi(2)))
                .sum::<f64>()
        };
        let rate = mean(1);
        self.out.rate_dps = rate;
        self.out.rate_sigma_dps = var(1, rate).max(0.0).sqrt();
        for i in 0..n {
            let b = mean(3 + i);
            self.out.drift_dps[i] = b;
            self.out.drift_sigma_dps[i] = var(3 + i, b).max(0.0).sqrt();
        }
        self.out.nis = Some(
            nis_all
                .iter()
                .zip(&mu)
                .filter(|(v, _)| v.is_finite())
                .map(|(v, w)| v * w)
                .sum(),
        );
        &self.out
    }

    fn zero_rate_until(&mut self, until_s: f64) -> Result<(), String> {
        self.cfg.static_until_s = Some(until_s);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimate::{Optimal, OptimalConfig};
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};

    fn noise() -> ArrayNoise {
        let corr = DMatrix::from_fn(3, 3, |i, j| if i == j { 1.0 } else { 0.3 });
        ArrayNoise::from_ieee952(&[0.3, 0.4, 0.5], &[10.0; 3], &corr, &corr, 1000.0)
    }

    fn samples(steps: usize, rate: impl Fn(usize) -> f64) -> Vec<Vec<f64>> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let n = noise();
        (0..steps)
            .map(|k| {
                (0..3)
                    .map(|i| {
                        let z: f64 = StandardNormal.sample(&mut rng);
                        rate(k) + n.white_cov_dps2[(i, i)].sqrt() * z
                    })
                    .collect()
            })
            .collect()
    }

    /// With one model the IMM is the joint filter itself (mixing is the identity).
    #[test]
    fn one_model_is_the_joint_filter() {
        let n = noise();
        let t = Tuning::default();
        let cfg = AdaptiveConfig {
            jerk_psds: vec![t.jerk_psd],
            ..AdaptiveConfig::from_tuning(&t)
        };
        let mut a = Adaptive::new(&n, &cfg).unwrap();
        let mut o = Optimal::new(
            &n,
            &OptimalConfig {
                steady_state: false,
                ..OptimalConfig::from_tuning(&t)
            },
        )
        .unwrap();
        for (k, y) in samples(3000, |k| (k as f64 * 0.01).sin())
            .iter()
            .enumerate()
        {
            let ta = k as f64 * n.dt_s;
            let ea = a.update(ta, y).clone();
            let eo = o.update(ta, y);
            assert!((ea.rate_dps - eo.rate_dps).abs() < 1e-12, "step {k}");
            assert!((ea.rate_sigma_dps / eo.rate_sigma_dps - 1.0).abs() < 1e-12);
            assert!((ea.nis.unwrap() - eo.nis.unwrap()).abs() < 1e-9);
        }
    }

    /// A 10 deg/s step at rest (thousands of sigma): probabilities stay finite and sum to 1,
    /// the filter follows within a few samples, and at rest it settles on the rest model.
    #[test]
    fn a_step_far_beyond_the_noise_is_followed_without_overflow() {
        let n = noise();
        let mut a = Adaptive::new(&n, &AdaptiveConfig::from_tuning(&Tuning::default())).unwrap();
        let rate = |k: usize| if k < 5000 { 0.0 } else { 10.0 };
        let ys = samples(10_000, rate);
        for (k, y) in ys.iter().enumerate() {
            let e = a.update(k as f64 * n.dt_s, y).clone();
            let mu = a.mode_probabilities();
            assert!(
                (mu.iter().sum::<f64>() - 1.0).abs() < 1e-9,
                "step {k}: {mu:?}"
            );
            assert!(e.rate_dps.is_finite() && e.rate_sigma_dps.is_finite());
            if k == 4999 {
                assert!(mu[0] > 0.9, "at rest the rest model leads: {mu:?}");
            }
            if k >= 5010 {
                // Within 10 samples of the step: within 5 sigma of a single sample.
                let sigma = n.white_cov_dps2[(0, 0)].sqrt();
                assert!(
                    (e.rate_dps - 10.0).abs() < 5.0 * sigma,
                    "step {k}: {}",
                    e.rate_dps
                );
            }
        }
        assert!(
            a.mode_probabilities()[0] > 0.5,
            "{:?}",
            a.mode_probabilities()
        );
    }
}
