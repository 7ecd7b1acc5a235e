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
//! 3. mode probabilities from log-likelihoods: `mu_j ~ c_j exp(l_j - max_k l_k)`, where
//!    `l_j = -(NIS_j + ln det S_j) / 2` (the term of R alone is common to all models and
//!    cancels), so a 1000-sigma step overflows nothing: the likelihoods themselves, far
//!    below the smallest double, are never formed;
//! 4. output: the mixture's mean and covariance `sum_j mu_j (P_j + (x_j - x)(x_j - x)')`.
//!
//! There is no steady-state gain: the mixing makes every model's covariance depend on the
//! data through the mode probabilities, so no gain converges. The shortcut that exists is
//! the structure: for a uniform array (every preset; `split.rs`) the joint filter splits
//! exactly into a four-state (five with a Gauss-Markov term) motion filter and the differential drift modes, and those modes
//! do not see the motion, so they are the same in every model and mixing leaves them alone:
//! the bank is M four-state filters and one copy of the modes, `O(M^2 + M N)` per sample
//! (tested equal to the joint bank to 1e-9). Otherwise M time-varying joint filters plus the
//! mixing, `O(M^2 (N + 3)^2 + M N (N + 3)^2)`. Measured (README, Speed): with the default 12
//! models about 2 us per sample at every N split, 20 us at N = 3 and 0.9 ms at N = 32
//! joint.

use super::kalman::Kf;
use super::optimal::{DRIFT_Q_FLOOR_DPS2, joint_dim, joint_drift, joint_filter};
use super::split::{Modes, Motion, Priors, Uniform, array_mean};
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
    /// Mixing weights below this are dropped ([`MIX_FLOOR`]; 0: the textbook IMM, which
    /// tools/imm_check.py compares with filterpy's IMMEstimator).
    pub mix_floor: f64,
    /// Run a uniform array's models as their exact split (`split.rs`: four states per
    /// model, O(N)); `false`: the joint filters (the reference the split is tested against).
    pub split_uniform: bool,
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
            mix_floor: MIX_FLOOR,
            split_uniform: true,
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

/// The models' filters: the joint filters, or for a uniform array their exact split (each
/// model's four-state motion filter, and the differential drift modes, which do not see the
/// motion and so are the same in every model: one copy serves all).
enum Bank {
    Joint {
        filters: Vec<Kf>,
        /// The models' states before mixing (workspace).
        xs: Vec<DVector<f64>>,
        ps: Vec<DMatrix<f64>>,
        y_zupt: Vec<f64>,
    },
    Split {
        /// Each model's motion filter, and their states before mixing (workspace).
        motions: Motions,
        modes: Modes,
    },
}

/// The split bank's motion filters, four states each or five with a Gauss-Markov term, and
/// their means and covariances before mixing (workspace).
enum Motions {
    Four(Vec<Motion<4>>, Vec<Moments<4>>),
    Five(Vec<Motion<5>>, Vec<Moments<5>>),
}

/// A motion filter's mean and covariance.
type Moments<const D: usize> = ([f64; D], [[f64; D]; D]);

impl Motions {
    /// Model j's `(omega, P_omega, c, P_c)`: the rate and the common-mode drift (with its
    /// Gauss-Markov part) with their variances.
    fn rate_and_common(&self, j: usize) -> (f64, f64, f64, f64) {
        fn get<const D: usize>(m: &Motion<D>) -> (f64, f64, f64, f64) {
            let (c, var) = m.common_drift();
            (m.x[1], m.p[1][1], c, var)
        }
        match self {
            Motions::Four(m, _) => get(&m[j]),
            Motions::Five(m, _) => get(&m[j]),
        }
    }
}

/// Mixing of the split bank's motion filters (step 1 of the module doc): `rows[j]` the
/// weights of model j's start (`None`: left alone).
fn mix_motions<'a, const D: usize>(
    motions: &mut [Motion<D>],
    before: &mut [Moments<D>],
    rows: impl Iterator<Item = Option<&'a [f64]>>,
) {
    for (b, f) in before.iter_mut().zip(motions.iter()) {
        *b = (f.x, f.p);
    }
    for (j, (f, w)) in motions.iter_mut().zip(rows).enumerate() {
        let Some(w) = w else { continue };
        // A model that starts from itself alone (its weight 1, every other 0) is left as
        // it is: the sums below would give it back bit for bit.
        if w.iter().enumerate().all(|(i, &wi)| (wi > 0.0) == (i == j)) {
            continue;
        }
        let mut x = [0.0; D];
        for ((bx, _), &wi) in before.iter().zip(w) {
            if wi > 0.0 {
                for (xa, ba) in x.iter_mut().zip(bx) {
                    *xa += wi * ba;
                }
            }
        }
        let mut p = [[0.0; D]; D];
        for ((bx, bp), &wi) in before.iter().zip(w) {
            if wi > 0.0 {
                let d: [f64; D] = std::array::from_fn(|k| bx[k] - x[k]);
                for r in 0..D {
                    for c in 0..D {
                        p[r][c] += wi * (bp[r][c] + d[r] * d[c]);
                    }
                }
            }
        }
        f.x = x;
        f.p = p;
    }
}

/// Step 2 for the split bank's motion filters: `(nis, ln det S)` of each live model (one
/// with `c_j > 0`), written to `res`.
fn update_motions<const D: usize>(
    motions: &mut [Motion<D>],
    c: &[f64],
    z: f64,
    zupt: bool,
    res: &mut [Option<(f64, f64)>],
) {
    for ((f, &cj), r) in motions.iter_mut().zip(c).zip(res) {
        *r = (cj > 0.0)
            .then(|| {
                f.predict();
                f.update_mean(z, zupt)
            })
            .filter(|(nis, log_det)| nis.is_finite() && log_det.is_finite());
    }
}

/// The IMM filter.
pub struct Adaptive {
    bank: Bank,
    /// Each model's probability after the last update.
    mu: Vec<f64>,
    /// Probability of staying in a model for one step, and of going to one other model.
    stay: f64,
    switch: f64,
    /// Workspace: the mixing weights, row j for model j.
    weights: Vec<f64>,
    /// Workspace: the predicted mode probabilities `c_j` (then `c_j exp(l_j - max l)`),
    /// and each model's `(nis, ln det S)`.
    c: Vec<f64>,
    res: Vec<Option<(f64, f64)>>,
    n: usize,
    cfg: AdaptiveConfig,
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
        let pr = Priors {
            rate_prior_dps: cfg.rate_prior_dps,
            drift_prior_dps: cfg.drift_prior_dps,
            zupt_sigma_dps: cfg.zupt_sigma_dps,
        };
        let filters = cfg
            .jerk_psds
            .iter()
            .map(|&q| joint_filter(noise, q, &pr))
            .collect::<Result<Vec<Kf>, _>>()?;
        let bank = match Uniform::of(noise, DRIFT_Q_FLOOR_DPS2) {
            Some(u) if cfg.split_uniform => {
                let motions = if u.gm.is_some() {
                    let m = filters
                        .iter()
                        .map(|f| Motion::<5>::new(n, &u, &f.f, &f.q, &pr))
                        .collect::<Result<Vec<_>, _>>()?;
                    Motions::Five(m, vec![Default::default(); cfg.jerk_psds.len()])
                } else {
                    let m = filters
                        .iter()
                        .map(|f| Motion::<4>::new(n, &u, &f.f, &f.q, &pr))
                        .collect::<Result<Vec<_>, _>>()?;
                    Motions::Four(m, vec![Default::default(); cfg.jerk_psds.len()])
                };
                Bank::Split {
                    motions,
                    modes: Modes::new(n, u, &pr),
                }
            }
            _ => {
                let dim = joint_dim(noise);
                Bank::Joint {
                    filters,
                    xs: vec![DVector::zeros(dim); m],
                    ps: vec![DMatrix::zeros(dim, dim); m],
                    y_zupt: vec![0.0; n + 1],
                }
            }
        };
        // Leave to every other model alike.
        let leave = cfg.switch_rate_hz * noise.dt_s;
        let (stay, switch) = if m == 1 {
            (1.0, 0.0)
        } else {
            (1.0 - leave, leave / (m - 1) as f64)
        };
        Ok(Adaptive {
            bank,
            mu: vec![1.0 / m as f64; m],
            stay,
            switch,
            weights: vec![0.0; m * m],
            c: vec![0.0; m],
            res: vec![None; m],
            n,
            cfg: cfg.clone(),
            out: Estimate {
                drift_dps: vec![0.0; n],
                drift_sigma_dps: vec![0.0; n],
                ..Estimate::default()
            },
        })
    }

    /// Each model's probability after the last sample, in the order of `jerk_psds`.
    pub fn mode_probabilities(&self) -> Vec<f64> {
        self.mu.clone()
    }

    /// The jerk PSDs of the models, (deg/s^3)^2/Hz.
    pub fn jerk_psds(&self) -> &[f64] {
        &self.cfg.jerk_psds
    }

    /// True when the models run as the exact split of a uniform array (`split.rs`).
    pub fn is_split(&self) -> bool {
        matches!(self.bank, Bank::Split { .. })
    }

    /// The predicted mode probabilities `c_j = sum_i pi_ij mu_i` (`pi_ij`: the probability
    /// that the motion goes from model i to model j in one step: `stay` for i = j, `switch`
    /// otherwise), from `self.mu` into `self.c`.
    fn predict_modes(&mut self) {
        let total: f64 = self.mu.iter().sum();
        for (cj, &mj) in self.c.iter_mut().zip(&self.mu) {
            *cj = self.switch * (total - mj) + self.stay * mj;
        }
    }

    /// The mixing weights `mu_i|j = pi_ij mu_i / c_j` of every model j (row j of `w`),
    /// those below `mix_floor` dropped and the rest renormalised (a row with `c_j = 0`,
    /// a model no other model can reach, is left alone).
    fn mixing_weights(&self, mu: &[f64], c: &[f64], w: &mut [f64]) {
        let m = mu.len();
        for (j, row) in w.chunks_exact_mut(m).enumerate() {
            if c[j] <= 0.0 {
                continue;
            }
            let mut total = 0.0;
            for (i, v) in row.iter_mut().enumerate() {
                let pi = if i == j { self.stay } else { self.switch };
                *v = pi * mu[i] / c[j];
                if *v < self.cfg.mix_floor {
                    *v = 0.0;
                }
                total += *v;
            }
            row.iter_mut().for_each(|v| *v /= total);
        }
    }

    /// Mixing: every model's starting point for this step.
    fn mix(&mut self) {
        let m = self.mu.len();
        let mut weights = std::mem::take(&mut self.weights);
        self.mixing_weights(&self.mu, &self.c, &mut weights);
        let rows = weights
            .chunks_exact(m)
            .zip(&self.c)
            .map(|(w, &cj)| (cj > 0.0).then_some(w));
        match &mut self.bank {
            Bank::Joint {
                filters, xs, ps, ..
            } => {
                for (i, f) in filters.iter().enumerate() {
                    xs[i].copy_from(&f.x);
                    ps[i].copy_from(&f.p);
                }
                for (f, w) in filters.iter_mut().zip(rows) {
                    let Some(w) = w else { continue };
                    f.x.fill(0.0);
                    for (x, &wi) in xs.iter().zip(w) {
                        if wi > 0.0 {
                            f.x.axpy(wi, x, 1.0);
                        }
                    }
                    f.p.fill(0.0);
                    for ((x, p), &wi) in xs.iter().zip(ps.iter()).zip(w) {
                        if wi > 0.0 {
                            for (a, b) in f.p.as_mut_slice().iter_mut().zip(p.as_slice()) {
                                *a += wi * b;
                            }
                            let d = x - &f.x;
                            f.p.ger(wi, &d, &d, 1.0);
                        }
                    }
                }
            }
            Bank::Split { motions, .. } => match motions {
                Motions::Four(m, before) => mix_motions(m, before, rows),
                Motions::Five(m, before) => mix_motions(m, before, rows),
            },
        }
        self.weights = weights;
    }

    /// Each model's predict and update: `(nis, ln det S)` of the models that updated, in
    /// `self.res` (`None` for a model no other reaches, or one whose covariance went
    /// indefinite); returns the part of every model's NIS that the models share (the
    /// differential drift modes' of a split bank).
    fn update_models(&mut self, rates_dps: &[f64], zupt: bool) -> f64 {
        let n = self.n;
        let (c, res) = (&self.c, &mut self.res);
        match &mut self.bank {
            Bank::Joint {
                filters, y_zupt, ..
            } => {
                if zupt {
                    y_zupt[..n].copy_from_slice(rates_dps);
                    y_zupt[n] = 0.0;
                }
                for ((f, &cj), r) in filters.iter_mut().zip(c).zip(res.iter_mut()) {
                    *r = if cj > 0.0 {
                        f.predict();
                        let r = if zupt {
                            f.update_alt(y_zupt)
                        } else {
                            f.update(rates_dps)
                        };
                        r.ok()
                            .filter(|nis| nis.is_finite())
                            .map(|nis| (nis, f.last_log_det))
                    } else {
                        None
                    };
                }
                0.0
            }
            Bank::Split { motions, modes, .. } => {
                let z = array_mean(rates_dps);
                match motions {
                    Motions::Four(m, _) => update_motions(m, c, z, zupt, res),
                    Motions::Five(m, _) => update_motions(m, c, z, zupt, res),
                };
                modes.update(rates_dps, z)
            }
        }
    }

    /// Model j's `(x_k, P_kk)` for output `k` (1: the rate, `3 + i`: drift i, with its
    /// Gauss-Markov term where the model has one).
    fn moment(&self, j: usize, k: usize) -> (f64, f64) {
        match &self.bank {
            Bank::Joint { filters, .. } if k >= 3 => {
                joint_drift(&filters[j].x, &filters[j].p, self.n, k - 3)
            }
            Bank::Joint { filters, .. } => (filters[j].x[k], filters[j].p[(k, k)]),
            Bank::Split { motions, modes, .. } => {
                let (w, p_w, c, p_c) = motions.rate_and_common(j);
                match k {
                    1 => (w, p_w),
                    _ => (c + modes.diff(k - 3), p_c + modes.var_dps2()),
                }
            }
        }
    }
}

impl Estimator for Adaptive {
    fn name(&self) -> &'static str {
        "adaptive"
    }

    fn update(&mut self, t_s: f64, rates_dps: &[f64]) -> &Estimate {
        let zupt = self.cfg.static_until_s.is_some_and(|until| t_s < until);
        let m = self.mu.len();
        // The predicted mode probabilities `c_j` (before this step's likelihoods).
        self.predict_modes();
        self.mix();
        let nis_shared = self.update_models(rates_dps, zupt);
        // Log-likelihoods `l_j = -(NIS_j + ln det S_j) / 2`; then `mu_j ~ c_j exp(l_j - max l)`:
        // the largest factor is `c_j` itself, so nothing overflows, and a model thousands of
        // sigma off gets a probability of 0 (harmless: `c_j` is at least the switch
        // probability, so it can come back in the next step).
        let l = |r: &Option<(f64, f64)>| r.map_or(f64::NEG_INFINITY, |(nis, ld)| -0.5 * (nis + ld));
        let top = self.res.iter().map(l).fold(f64::NEG_INFINITY, f64::max);
        let mut total = 0.0;
        for (cj, r) in self.c.iter_mut().zip(&self.res) {
            *cj *= (l(r) - top).exp();
            total += *cj;
        }
        if !(top.is_finite() && total > 0.0 && total.is_finite()) {
            self.out.rate_dps = f64::NAN;
            self.out.nis = None;
            return &self.out;
        }
        for (mj, post) in self.mu.iter_mut().zip(&self.c) {
            *mj = post / total;
        }
        // The mixture's mean and the diagonal of its covariance (the models without a
        // likelihood have probability 0).
        let mut out = std::mem::take(&mut self.out);
        let w = &self.mu;
        let mixture = |k: usize| -> (f64, f64) {
            let mean: f64 = (0..m).map(|j| w[j] * self.moment(j, k).0).sum();
            let var: f64 = (0..m)
                .map(|j| {
                    let (x, p) = self.moment(j, k);
                    w[j] * (p + (x - mean).powi(2))
                })
                .sum();
            (mean, var.max(0.0).sqrt())
        };
        (out.rate_dps, out.rate_sigma_dps) = mixture(1);
        match &self.bank {
            // b_i = c + d_i with d shared by every model: the mixture of c, shifted.
            Bank::Split { modes, .. } => {
                let (c, sigma_c) = mixture(3);
                let d0 = modes.diff(0);
                for i in 0..self.n {
                    (out.drift_dps[i], out.drift_sigma_dps[i]) = (c - d0 + modes.diff(i), sigma_c);
                }
            }
            Bank::Joint { .. } => {
                for i in 0..self.n {
                    (out.drift_dps[i], out.drift_sigma_dps[i]) = mixture(3 + i);
                }
            }
        }
        out.nis = Some(
            self.res
                .iter()
                .zip(&self.mu)
                .filter_map(|(r, wj)| r.map(|(nis, _)| wj * (nis + nis_shared)))
                .sum(),
        );
        self.out = out;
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

    /// With one model the IMM is the joint filter itself (mixing is the identity), also
    /// with the bias instability as Gauss-Markov states (drifts and their sigmas the sums
    /// of the two drift states').
    #[test]
    fn one_model_is_the_joint_filter() {
        let eye = DMatrix::identity(3, 3);
        let gm = noise().with_bias_instability(&[20.0, 30.0, 40.0], &[Some(5.0); 3], &eye);
        for n in [noise(), gm] {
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
                for i in 0..3 {
                    assert!((ea.drift_dps[i] - eo.drift_dps[i]).abs() < 1e-12);
                    assert!((ea.drift_sigma_dps[i] / eo.drift_sigma_dps[i] - 1.0).abs() < 1e-9);
                }
            }
            assert_eq!(
                o.state().len(),
                if n.gauss_markov.is_some() { 9 } else { 6 }
            );
        }
    }

    /// On a uniform array the split bank is the joint bank: the same rate, drifts, sigmas,
    /// NIS and mode probabilities, through a zero-rate start, rest, a step and a sinusoid;
    /// also with the bias instability as Gauss-Markov states (five-state motion filters).
    #[test]
    fn the_split_bank_is_the_joint_bank_on_a_uniform_array() {
        let corr = DMatrix::from_fn(4, 4, |i, j| if i == j { 1.0 } else { 0.2 });
        let drift = DMatrix::from_fn(4, 4, |i, j| if i == j { 1.0 } else { 0.5 });
        let plain = ArrayNoise::from_ieee952(&[0.3; 4], &[20.0; 4], &corr, &drift, 1000.0);
        let gm = plain
            .clone()
            .with_bias_instability(&[30.0; 4], &[Some(1.0); 4], &drift);
        for n in [plain, gm] {
            split_equals_joint(&n);
        }
    }

    fn split_equals_joint(n: &ArrayNoise) {
        let n = n.clone();
        let t = Tuning {
            static_until_s: Some(0.5),
            ..Tuning::default()
        };
        let cfg = AdaptiveConfig::from_tuning(&t);
        let mut split = Adaptive::new(&n, &cfg).unwrap();
        let mut joint = Adaptive::new(
            &n,
            &AdaptiveConfig {
                split_uniform: false,
                ..cfg
            },
        )
        .unwrap();
        assert!(split.is_split() && !joint.is_split());
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let sd = n.white_cov_dps2[(0, 0)].sqrt();
        for k in 0..6000 {
            let t_s = k as f64 * n.dt_s;
            let truth = match k {
                0..2000 => 0.0,
                2000..4000 => 10.0,
                _ => 30.0 * (t_s * 3.0).sin(),
            };
            let y: Vec<f64> = (0..4)
                .map(|i| {
                    let z: f64 = StandardNormal.sample(&mut rng);
                    truth + 0.01 * i as f64 + sd * z
                })
                .collect();
            let a = split.update(t_s, &y).clone();
            let b = joint.update(t_s, &y);
            let close = |x: f64, y: f64, tol: f64| (x - y).abs() <= tol * (1.0 + y.abs());
            assert!(close(a.rate_dps, b.rate_dps, 1e-9), "step {k}: rate");
            assert!(close(a.rate_sigma_dps, b.rate_sigma_dps, 1e-6), "step {k}");
            for i in 0..4 {
                assert!(close(a.drift_dps[i], b.drift_dps[i], 1e-9), "step {k}");
                assert!(close(a.drift_sigma_dps[i], b.drift_sigma_dps[i], 1e-6));
            }
            assert!(close(a.nis.unwrap(), b.nis.unwrap(), 1e-6), "step {k}: nis");
            for (p, q) in split
                .mode_probabilities()
                .iter()
                .zip(joint.mode_probabilities())
            {
                assert!((p - q).abs() < 1e-6, "step {k}: {p} against {q}");
            }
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
