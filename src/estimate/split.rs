//! The joint filter of a uniform array, split exactly into independent parts.
//!
//! When every gyro has the same white noise and drift, and the gyros are equicorrelated
//! (`R = r_d I + r_c 1 1'`, the same form for the drift's `Q_b`; every simulator preset, and
//! any model file whose gyros agree), the joint filter of `optimal.rs` separates exactly:
//!
//! - the array mean `z = 1'y / N = omega + c + n_z` sees the motion and the common-mode
//!   drift `c = 1'b / N` only, with noise `n_z` independent of the rest: a four-state filter
//!   `[phi, omega, alpha, c]` with one measurement (two during a zero-rate update);
//! - the deviations `e = y - z 1 = d + (n - n_z 1)` see the differential drifts
//!   `d = b - c 1` only; in any orthonormal basis of the sum-zero subspace their N - 1 modes
//!   are independent random walks observed in white noise, all with the same variances, so
//!   one scalar Riccati recursion gives every mode's gain.
//!
//! Prior, process noise and measurement noise of the parts are uncorrelated (that is what
//! the uniform form buys), so the parts' estimates and covariances are the joint filter's,
//! from the first sample, with no convergence to wait for: each sample costs a 4 x 4 update
//! and O(N). `b_i = c + d_i`, `var b_i = P_cc + P_d (1 - 1/N)`, and the NIS is the sum of
//! the parts' (the innovation covariance is block diagonal in the split coordinates).

use super::{ArrayNoise, Estimate};
use nalgebra::DMatrix;

/// The split of a uniform array's noise: the parts' variances per sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Uniform {
    /// White-noise variance of the array mean, (deg/s)^2.
    r_mean_dps2: f64,
    /// White-noise variance of one differential mode, (deg/s)^2.
    r_mode_dps2: f64,
    /// Drift increment variance of the common mode per step, (deg/s)^2.
    q_mean_dps2: f64,
    /// Drift increment variance of one differential mode per step, (deg/s)^2.
    q_mode_dps2: f64,
}

impl Uniform {
    /// The split of `noise`, if its covariances have the uniform form (to 1e-12 relative)
    /// and it has no Gauss-Markov bias instability.
    /// `q_floor_dps2` is the joint filter's floor on each drift's increment variance.
    pub(crate) fn of(noise: &ArrayNoise, q_floor_dps2: f64) -> Option<Uniform> {
        // The split's parts carry one drift state each (the Gauss-Markov terms would need a
        // second): such a model runs joint.
        if noise.gauss_markov.is_some() {
            return None;
        }
        let n = noise.n();
        let (r_diag, r_off) = uniform_form(&noise.white_cov_dps2)?;
        let (k_diag, k_off) = uniform_form(&noise.drift_rw_dps2_per_s)?;
        let (q_diag, q_off) = (k_diag * noise.dt_s + q_floor_dps2, k_off * noise.dt_s);
        let nf = n as f64;
        let u = Uniform {
            r_mean_dps2: (r_diag + (nf - 1.0) * r_off) / nf,
            r_mode_dps2: r_diag - r_off,
            q_mean_dps2: (q_diag + (nf - 1.0) * q_off) / nf,
            q_mode_dps2: q_diag - q_off,
        };
        let positive = u.r_mean_dps2 > 0.0 && u.q_mean_dps2 >= 0.0 && u.q_mode_dps2 >= 0.0;
        (positive && (n == 1 || u.r_mode_dps2 > 0.0)).then_some(u)
    }
}

/// `(diagonal, off-diagonal)` of a matrix with one value on its diagonal and one off it.
fn uniform_form(m: &DMatrix<f64>) -> Option<(f64, f64)> {
    let n = m.nrows();
    let diag = m[(0, 0)];
    let off = if n > 1 { m[(0, 1)] } else { 0.0 };
    let scale = diag.abs().max(off.abs()).max(1e-300);
    let same = |a: f64, b: f64| (a - b).abs() <= 1e-12 * scale;
    let ok = (0..n).all(|i| (0..n).all(|j| same(m[(i, j)], if i == j { diag } else { off })));
    ok.then_some((diag, off))
}

/// The split filter (see the module doc).
pub(crate) struct Split {
    n: usize,
    /// `[phi, omega, alpha, c]`, measuring the array mean (and omega = 0 in a zero-rate
    /// update).
    motion: Motion4,
    /// The differential drifts.
    modes: Modes,
}

impl Split {
    /// The split filter of a uniform array of `n` gyros (motion model from the joint
    /// filter's first three states: its transition `f` and process noise `q`).
    pub(crate) fn new(
        n: usize,
        u: Uniform,
        f: &DMatrix<f64>,
        q: &DMatrix<f64>,
        pr: &Priors,
    ) -> Result<Split, super::EstimateError> {
        Ok(Split {
            n,
            motion: Motion4::new(n, &u, f, q, pr)?,
            modes: Modes::new(n, u, pr),
        })
    }

    /// One sample; `zupt`: with the zero-rate pseudo-measurement. Writes `out`.
    pub(crate) fn update(&mut self, rates_dps: &[f64], zupt: bool, out: &mut Estimate) {
        let z = array_mean(rates_dps);
        self.motion.predict();
        let (nis_mean, _) = self.motion.update_mean(z, zupt);
        if !nis_mean.is_finite() {
            out.rate_dps = f64::NAN;
            out.nis = None;
            return;
        }
        let nis_modes = self.modes.update(rates_dps, z);
        let x = &self.motion.x;
        let sigma_b = (self.motion.p[3][3].max(0.0) + self.modes.var_dps2()).sqrt();
        for (i, d) in self.modes.d.iter().enumerate() {
            out.drift_dps[i] = x[3] + d;
            out.drift_sigma_dps[i] = sigma_b;
        }
        out.rate_dps = x[1];
        out.rate_sigma_dps = self.motion.p[1][1].max(0.0).sqrt();
        out.nis = Some(nis_mean + nis_modes);
    }

    /// The joint state `[phi, omega, alpha, b_1 .. b_N]`.
    pub(crate) fn state(&self) -> Vec<f64> {
        let x = &self.motion.x;
        let mut s = vec![x[0], x[1], x[2]];
        s.extend(self.modes.d.iter().map(|d| x[3] + d));
        s
    }

    /// The joint covariance, state order `[phi, omega, alpha, b_1 .. b_N]`.
    pub(crate) fn covariance(&self) -> DMatrix<f64> {
        let n = self.n;
        let p = &self.motion.p;
        // Motion and c: the four-state filter's; b_i = c + d_i with d independent of both.
        let part = |a: usize| if a < 3 { a } else { 3 };
        DMatrix::from_fn(n + 3, n + 3, |a, b| {
            let mut v = p[part(a)][part(b)];
            if a >= 3 && b >= 3 {
                let delta = if a == b { 1.0 } else { 0.0 };
                v += self.modes.p_mode_dps2 * (delta - 1.0 / n as f64);
            }
            v
        })
    }
}

/// The mean of one sample's rates, deg/s.
pub(crate) fn array_mean(rates_dps: &[f64]) -> f64 {
    rates_dps.iter().sum::<f64>() / rates_dps.len() as f64
}

/// The prior and the zero-rate pseudo-measurement of the joint filters (`optimal`,
/// `adaptive`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Priors {
    /// Prior standard deviation of the rate, deg/s (the acceleration's: ten times it, per
    /// second).
    pub rate_prior_dps: f64,
    /// Prior standard deviation of each drift, deg/s.
    pub drift_prior_dps: f64,
    /// Standard deviation of the zero-rate pseudo-measurement, deg/s.
    pub zupt_sigma_dps: f64,
}

/// The differential drift modes of a uniform array: N - 1 independent random walks with
/// the same variances, so one scalar Riccati recursion serves them all. They do not see the
/// motion: every motion model of `adaptive` shares them.
#[derive(Debug, Clone)]
pub(crate) struct Modes {
    /// Differential drift estimate, deg/s (sums to zero).
    pub d: Vec<f64>,
    /// Posterior variance of one differential mode, (deg/s)^2.
    pub p_mode_dps2: f64,
    u: Uniform,
}

impl Modes {
    pub(crate) fn new(n: usize, u: Uniform, pr: &Priors) -> Modes {
        Modes {
            d: vec![0.0; n],
            p_mode_dps2: pr.drift_prior_dps.powi(2),
            u,
        }
    }

    /// One sample with array mean `z`; returns the modes' part of the NIS (0 for one gyro).
    pub(crate) fn update(&mut self, rates_dps: &[f64], z: f64) -> f64 {
        let p_pred = self.p_mode_dps2 + self.u.q_mode_dps2;
        let s = p_pred + self.u.r_mode_dps2;
        let gain = p_pred / s;
        self.p_mode_dps2 = p_pred * self.u.r_mode_dps2 / s;
        let mut sum = 0.0;
        for (di, &y) in self.d.iter_mut().zip(rates_dps) {
            let innov = (y - z) - *di;
            sum += innov * innov;
            *di += gain * innov;
        }
        if self.d.len() > 1 { sum / s } else { 0.0 }
    }

    /// The modes' share of each drift's variance, `P_d (1 - 1/N)`, (deg/s)^2.
    pub(crate) fn var_dps2(&self) -> f64 {
        self.p_mode_dps2 * (1.0 - 1.0 / self.d.len() as f64)
    }
}

/// The four-state filter `[phi, omega, alpha, c]` on fixed-size arrays: the same sequential
/// Joseph-form updates as `kalman::Kf`, at a size where its loops cost more than the
/// arithmetic.
#[derive(Debug, Clone)]
pub(crate) struct Motion4 {
    f: [[f64; 4]; 4],
    q: [[f64; 4]; 4],
    /// State `[phi deg, omega deg/s, alpha deg/s^2, c deg/s]`.
    pub x: [f64; 4],
    /// Its covariance.
    pub p: [[f64; 4]; 4],
    /// 1 / sd of the array mean's noise, 1 / (deg/s).
    inv_sd_mean: f64,
    /// 1 / sd of the zero-rate pseudo-measurement, 1 / (deg/s).
    inv_sd_zupt: f64,
}

impl Motion4 {
    /// The motion part of the joint filter with transition `f` and process noise `q` (their
    /// first three states), for a uniform array of `n` gyros, at its prior.
    pub(crate) fn new(
        n: usize,
        u: &Uniform,
        f: &DMatrix<f64>,
        q: &DMatrix<f64>,
        pr: &Priors,
    ) -> Result<Motion4, super::EstimateError> {
        let mut f4 = [[0.0; 4]; 4];
        let mut q4 = [[0.0; 4]; 4];
        for i in 0..3 {
            for j in 0..3 {
                f4[i][j] = f[(i, j)];
                q4[i][j] = q[(i, j)];
            }
        }
        f4[3][3] = 1.0;
        q4[3][3] = u.q_mean_dps2;
        let prior = [
            1.0,
            pr.rate_prior_dps.powi(2),
            (pr.rate_prior_dps * 10.0).powi(2),
            pr.drift_prior_dps.powi(2) / n as f64,
        ];
        let mut p = [[0.0; 4]; 4];
        for (i, v) in prior.into_iter().enumerate() {
            p[i][i] = v;
        }
        if !(u.r_mean_dps2 > 0.0 && pr.zupt_sigma_dps > 0.0) {
            return Err("measurement noise covariance is not positive definite".into());
        }
        Ok(Motion4 {
            f: f4,
            q: q4,
            x: [0.0; 4],
            p,
            inv_sd_mean: 1.0 / u.r_mean_dps2.sqrt(),
            inv_sd_zupt: 1.0 / pr.zupt_sigma_dps,
        })
    }

    /// The update by the array mean `z` (and the zero-rate pseudo-measurement with
    /// `zupt`): returns the NIS and `ln det` of the whitened innovation covariance (the sum
    /// over the sequential updates; both not finite when the covariance is indefinite).
    #[inline]
    pub(crate) fn update_mean(&mut self, z: f64, zupt: bool) -> (f64, f64) {
        let (mut nis, s) = self.update([0.0, 1.0, 0.0, 1.0], z, self.inv_sd_mean);
        let mut log_det = s.ln();
        if zupt {
            let (nis_z, s_z) = self.update([0.0, 1.0, 0.0, 0.0], 0.0, self.inv_sd_zupt);
            nis += nis_z;
            log_det += s_z.ln();
        }
        self.symmetrize();
        (nis, log_det)
    }

    #[inline]
    pub(crate) fn predict(&mut self) {
        let (f, p) = (&self.f, &self.p);
        let mut x = [0.0; 4];
        let mut fp = [[0.0; 4]; 4];
        for i in 0..4 {
            for l in 0..4 {
                x[i] += f[i][l] * self.x[l];
                for j in 0..4 {
                    fp[i][j] += f[i][l] * p[l][j];
                }
            }
        }
        let mut np = self.q;
        for i in 0..4 {
            for j in 0..4 {
                for l in 0..4 {
                    np[i][j] += fp[i][l] * f[j][l];
                }
            }
        }
        self.x = x;
        self.p = np;
    }

    /// One scalar measurement `y = h x + v`, `v` with standard deviation `1 / inv_sd`
    /// (whitened, as `Kf` does); returns its NIS and whitened innovation variance (both
    /// NaN when the covariance is indefinite).
    #[inline]
    fn update(&mut self, h: [f64; 4], y: f64, inv_sd: f64) -> (f64, f64) {
        let h = h.map(|v| v * inv_sd);
        let p = &mut self.p;
        let mat_vec = |p: &[[f64; 4]; 4]| {
            let mut out = [0.0; 4];
            for i in 0..4 {
                for j in 0..4 {
                    out[i] += p[i][j] * h[j];
                }
            }
            out
        };
        let dot = |a: &[f64; 4], b: &[f64; 4]| a.iter().zip(b).map(|(a, b)| a * b).sum::<f64>();
        let ph = mat_vec(p);
        let s = dot(&h, &ph) + 1.0;
        if !(s > 0.0 && s.is_finite()) {
            return (f64::NAN, f64::NAN);
        }
        let innov = y * inv_sd - dot(&h, &self.x);
        let k = ph.map(|v| v / s);
        for i in 0..4 {
            self.x[i] += innov * k[i];
            for j in 0..4 {
                p[i][j] -= k[i] * ph[j];
            }
        }
        // Joseph form (see `kalman.rs`): P = M - (M h') k' + k k' with M = P - k ph'.
        let mh = mat_vec(p);
        for i in 0..4 {
            for j in 0..4 {
                p[i][j] += (k[i] - mh[i]) * k[j];
            }
        }
        (innov * innov / s, s)
    }

    fn symmetrize(&mut self) {
        for i in 0..4 {
            for j in 0..i {
                let v = 0.5 * (self.p[i][j] + self.p[j][i]);
                self.p[i][j] = v;
                self.p[j][i] = v;
            }
        }
    }
}
