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
//!
//! With a Gauss-Markov bias instability of one correlation time and the uniform form (every
//! preset's), each part gains its Gauss-Markov state: the motion filter
//! `[phi, omega, alpha, c, c_g]` (five states, `z = omega + c + c_g + n_z`) and every mode a
//! pair `[d, d_g]` (one 2 x 2 recursion for all of them); `b_i + g_i = c + c_g + d_i + d_g,i`.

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
    /// The Gauss-Markov part, when the noise has one.
    pub(crate) gm: Option<UniformGm>,
}

/// The Gauss-Markov bias instability of a uniform array in the split's parts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct UniformGm {
    /// Decay per step, `exp(-T / tau)` (dimensionless).
    phi: f64,
    /// Stationary variance of the array mean's term, (deg/s)^2 (its prior).
    p0_mean_dps2: f64,
    /// Stationary variance of one differential mode's term, (deg/s)^2.
    p0_mode_dps2: f64,
}

impl Uniform {
    /// The split of `noise`, if its covariances have the uniform form (to 1e-12 relative)
    /// and its Gauss-Markov part, if any, has one correlation time and the uniform form.
    /// `q_floor_dps2` is the joint filter's floor on each drift's increment variance.
    pub(crate) fn of(noise: &ArrayNoise, q_floor_dps2: f64) -> Option<Uniform> {
        let n = noise.n();
        // A Gauss-Markov part splits when every gyro has the same correlation time and its
        // covariance has the uniform form.
        let gm = match &noise.gauss_markov {
            None => None,
            Some(g) => {
                let tau = g.tau_s[0];
                if g.tau_s.iter().any(|t| (t - tau).abs() > 1e-12 * tau) {
                    return None;
                }
                let (s_diag, s_off) = uniform_form(&g.cov_dps2)?;
                let nf = n as f64;
                Some(UniformGm {
                    phi: (-noise.dt_s / tau).exp(),
                    p0_mean_dps2: (s_diag + (nf - 1.0) * s_off) / nf,
                    p0_mode_dps2: s_diag - s_off,
                })
            }
        };
        let (r_diag, r_off) = uniform_form(&noise.white_cov_dps2)?;
        let (k_diag, k_off) = uniform_form(&noise.drift_rw_dps2_per_s)?;
        let (q_diag, q_off) = (k_diag * noise.dt_s + q_floor_dps2, k_off * noise.dt_s);
        let nf = n as f64;
        let u = Uniform {
            r_mean_dps2: (r_diag + (nf - 1.0) * r_off) / nf,
            r_mode_dps2: r_diag - r_off,
            q_mean_dps2: (q_diag + (nf - 1.0) * q_off) / nf,
            q_mode_dps2: q_diag - q_off,
            gm,
        };
        let gm_ok = gm.is_none_or(|g| g.p0_mean_dps2 >= 0.0 && g.p0_mode_dps2 >= 0.0);
        let positive = u.r_mean_dps2 > 0.0 && u.q_mean_dps2 >= 0.0 && u.q_mode_dps2 >= 0.0 && gm_ok;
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
    /// `[phi, omega, alpha, c]` (and `c_g`), measuring the array mean (and omega = 0 in a
    /// zero-rate update).
    motion: AnyMotion,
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
            motion: AnyMotion::new(n, &u, f, q, pr)?,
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
        let (c, var_c) = self.motion.common_drift();
        let sigma_b = (var_c.max(0.0) + self.modes.var_dps2()).sqrt();
        for i in 0..self.n {
            out.drift_dps[i] = c + self.modes.diff(i);
            out.drift_sigma_dps[i] = sigma_b;
        }
        out.rate_dps = self.motion.x(1);
        out.rate_sigma_dps = self.motion.p(1, 1).max(0.0).sqrt();
        out.nis = Some(nis_mean + nis_modes);
    }

    /// The joint state `[phi, omega, alpha, b_1 .. b_N]` (then `g_1 .. g_N` with the
    /// Gauss-Markov terms).
    pub(crate) fn state(&self) -> Vec<f64> {
        let m = &self.motion;
        let mut s = vec![m.x(0), m.x(1), m.x(2)];
        s.extend(self.modes.d.iter().map(|d| m.x(3) + d));
        if m.dim() == 5 {
            s.extend(self.modes.g.iter().map(|g| m.x(4) + g));
        }
        s
    }

    /// The joint covariance, in the order of [`Split::state`].
    pub(crate) fn covariance(&self) -> DMatrix<f64> {
        let n = self.n;
        let m = &self.motion;
        let gm = m.dim() == 5;
        // Motion, c and c_g: the motion filter's; b_i = c + d_i and g_i = c_g + d_g,i with
        // the modes independent of it. `part`: the motion state and the mode state (0: d,
        // 1: d_g) of a joint index.
        let part = |a: usize| match a {
            0..3 => (a, None),
            _ if a < 3 + n => (3, Some(0)),
            _ => (4, Some(1)),
        };
        let dim = if gm { 3 + 2 * n } else { 3 + n };
        let gyro = |a: usize| if a < 3 + n { a - 3 } else { a - 3 - n };
        DMatrix::from_fn(dim, dim, |a, b| {
            let ((ma, ka), (mb, kb)) = (part(a), part(b));
            let mut v = m.p(ma, mb);
            if let (Some(ka), Some(kb)) = (ka, kb) {
                let delta = if gyro(a) == gyro(b) { 1.0 } else { 0.0 };
                v += self.modes.p[ka][kb] * (delta - 1.0 / n as f64);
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

/// The differential drift modes of a uniform array: N - 1 independent random walks (each
/// with its Gauss-Markov term, when the noise has one) with the same variances, so one
/// Riccati recursion (scalar, or 2 x 2) serves them all. They do not see the motion: every
/// motion model of `adaptive` shares them.
#[derive(Debug, Clone)]
pub(crate) struct Modes {
    /// Differential random-walk drift estimate, deg/s (sums to zero).
    pub d: Vec<f64>,
    /// Differential Gauss-Markov estimate, deg/s (sums to zero; empty without the term).
    pub g: Vec<f64>,
    /// Posterior covariance of one mode's `[d, d_g]`, (deg/s)^2 (only `[0][0]` without the
    /// Gauss-Markov term).
    pub p: [[f64; 2]; 2],
    u: Uniform,
}

impl Modes {
    pub(crate) fn new(n: usize, u: Uniform, pr: &Priors) -> Modes {
        let p_gm = u.gm.map_or(0.0, |g| g.p0_mode_dps2);
        Modes {
            d: vec![0.0; n],
            g: if u.gm.is_some() {
                vec![0.0; n]
            } else {
                Vec::new()
            },
            p: [[pr.drift_prior_dps.powi(2), 0.0], [0.0, p_gm]],
            u,
        }
    }

    /// One sample with array mean `z`; returns the modes' part of the NIS (0 for one gyro).
    pub(crate) fn update(&mut self, rates_dps: &[f64], z: f64) -> f64 {
        let r = self.u.r_mode_dps2;
        let Some(gm) = self.u.gm else {
            let p_pred = self.p[0][0] + self.u.q_mode_dps2;
            let s = p_pred + r;
            let gain = p_pred / s;
            self.p[0][0] = p_pred * r / s;
            let mut sum = 0.0;
            for (di, &y) in self.d.iter_mut().zip(rates_dps) {
                let innov = (y - z) - *di;
                sum += innov * innov;
                *di += gain * innov;
            }
            return if self.d.len() > 1 { sum / s } else { 0.0 };
        };
        // Predict: d a random walk, d_g decaying by phi (its increment keeps it stationary).
        let phi = gm.phi;
        let p = &mut self.p;
        p[0][0] += self.u.q_mode_dps2;
        p[0][1] *= phi;
        p[1][0] = p[0][1];
        p[1][1] = phi * phi * p[1][1] + gm.p0_mode_dps2 * (1.0 - phi * phi);
        // Update by the deviation, H = [1, 1].
        let ph = [p[0][0] + p[0][1], p[1][0] + p[1][1]];
        let s = ph[0] + ph[1] + r;
        let k = [ph[0] / s, ph[1] / s];
        // Joseph form, P = (I - k h) P (I - k h)' + k r k', for symmetry and sign.
        let a = [[1.0 - k[0], -k[0]], [-k[1], 1.0 - k[1]]];
        let mut np = [[0.0; 2]; 2];
        for i in 0..2 {
            for j in 0..2 {
                let mut v = k[i] * r * k[j];
                for l in 0..2 {
                    for m in 0..2 {
                        v += a[i][l] * p[l][m] * a[j][m];
                    }
                }
                np[i][j] = v;
            }
        }
        np[0][1] = 0.5 * (np[0][1] + np[1][0]);
        np[1][0] = np[0][1];
        *p = np;
        let mut sum = 0.0;
        for ((di, gi), &y) in self.d.iter_mut().zip(self.g.iter_mut()).zip(rates_dps) {
            *gi *= phi;
            let innov = (y - z) - *di - *gi;
            sum += innov * innov;
            *di += k[0] * innov;
            *gi += k[1] * innov;
        }
        if self.d.len() > 1 { sum / s } else { 0.0 }
    }

    /// Gyro `i`'s differential drift (with its Gauss-Markov part), deg/s.
    #[inline]
    pub(crate) fn diff(&self, i: usize) -> f64 {
        self.d[i] + self.g.get(i).copied().unwrap_or(0.0)
    }

    /// The modes' share of each drift's variance, `P_d (1 - 1/N)` (`P_d` the variance of
    /// `d + d_g`), (deg/s)^2.
    pub(crate) fn var_dps2(&self) -> f64 {
        let p = &self.p;
        let v = if self.g.is_empty() {
            p[0][0]
        } else {
            p[0][0] + p[1][1] + 2.0 * p[0][1]
        };
        v * (1.0 - 1.0 / self.d.len() as f64)
    }
}

/// The motion filter of the split: four states, or five with the Gauss-Markov term.
#[derive(Debug, Clone)]
pub(crate) enum AnyMotion {
    /// `[phi, omega, alpha, c]`.
    Four(Box<Motion<4>>),
    /// `[phi, omega, alpha, c, c_g]`.
    Five(Box<Motion<5>>),
}

impl AnyMotion {
    /// The motion part of the joint filter for a uniform array (see [`Motion::new`]): five
    /// states when `u` has a Gauss-Markov term.
    pub(crate) fn new(
        n: usize,
        u: &Uniform,
        f: &DMatrix<f64>,
        q: &DMatrix<f64>,
        pr: &Priors,
    ) -> Result<AnyMotion, super::EstimateError> {
        Ok(if u.gm.is_some() {
            AnyMotion::Five(Box::new(Motion::new(n, u, f, q, pr)?))
        } else {
            AnyMotion::Four(Box::new(Motion::new(n, u, f, q, pr)?))
        })
    }

    /// The number of states.
    pub(crate) fn dim(&self) -> usize {
        match self {
            AnyMotion::Four(_) => 4,
            AnyMotion::Five(_) => 5,
        }
    }

    /// State `i`.
    #[inline]
    pub(crate) fn x(&self, i: usize) -> f64 {
        match self {
            AnyMotion::Four(m) => m.x[i],
            AnyMotion::Five(m) => m.x[i],
        }
    }

    /// Covariance `(i, j)`.
    #[inline]
    pub(crate) fn p(&self, i: usize, j: usize) -> f64 {
        match self {
            AnyMotion::Four(m) => m.p[i][j],
            AnyMotion::Five(m) => m.p[i][j],
        }
    }

    /// The common-mode drift and its variance ([`Motion::common_drift`]).
    #[inline]
    pub(crate) fn common_drift(&self) -> (f64, f64) {
        match self {
            AnyMotion::Four(m) => m.common_drift(),
            AnyMotion::Five(m) => m.common_drift(),
        }
    }

    #[inline]
    pub(crate) fn predict(&mut self) {
        match self {
            AnyMotion::Four(m) => m.predict(),
            AnyMotion::Five(m) => m.predict(),
        }
    }

    #[inline]
    pub(crate) fn update_mean(&mut self, z: f64, zupt: bool) -> (f64, f64) {
        match self {
            AnyMotion::Four(m) => m.update_mean(z, zupt),
            AnyMotion::Five(m) => m.update_mean(z, zupt),
        }
    }
}

/// The `D`-state motion filter `[phi, omega, alpha, c]` (`D` = 4) or
/// `[phi, omega, alpha, c, c_g]` (`D` = 5) on fixed-size arrays: the same sequential
/// Joseph-form updates as `kalman::Kf`, at a size where its loops cost more than the
/// arithmetic.
#[derive(Debug, Clone)]
pub(crate) struct Motion<const D: usize> {
    f: [[f64; D]; D],
    /// The nonzero entries of `f`: row `i`'s columns are `f_cols[i][..f_len[i]]`, in
    /// increasing order (the kinematic block is upper triangular, the drift states
    /// diagonal: 8 of 25 with five states), so the predict's sums skip only exact zeros and
    /// are the dense sums bit for bit.
    f_cols: [[usize; D]; D],
    f_len: [usize; D],
    q: [[f64; D]; D],
    /// State `[phi deg, omega deg/s, alpha deg/s^2, c deg/s (, c_g deg/s)]`.
    pub x: [f64; D],
    /// Its covariance.
    pub p: [[f64; D]; D],
    /// 1 / sd of the array mean's noise, 1 / (deg/s).
    inv_sd_mean: f64,
    /// 1 / sd of the zero-rate pseudo-measurement, 1 / (deg/s).
    inv_sd_zupt: f64,
}

impl<const D: usize> Motion<D> {
    /// The motion part of the joint filter with transition `f` and process noise `q` (their
    /// first three states), for a uniform array of `n` gyros, at its prior; `D` = 5 carries
    /// `u`'s Gauss-Markov term.
    pub(crate) fn new(
        n: usize,
        u: &Uniform,
        f: &DMatrix<f64>,
        q: &DMatrix<f64>,
        pr: &Priors,
    ) -> Result<Motion<D>, super::EstimateError> {
        let mut fd = [[0.0; D]; D];
        let mut qd = [[0.0; D]; D];
        for i in 0..3 {
            for j in 0..3 {
                fd[i][j] = f[(i, j)];
                qd[i][j] = q[(i, j)];
            }
        }
        fd[3][3] = 1.0;
        qd[3][3] = u.q_mean_dps2;
        let mut p = [[0.0; D]; D];
        p[0][0] = 1.0;
        p[1][1] = pr.rate_prior_dps.powi(2);
        p[2][2] = (pr.rate_prior_dps * 10.0).powi(2);
        p[3][3] = pr.drift_prior_dps.powi(2) / n as f64;
        if D == 5 {
            let gm =
                u.gm.ok_or("a five-state motion filter needs the Gauss-Markov term")?;
            fd[4][4] = gm.phi;
            qd[4][4] = gm.p0_mean_dps2 * (1.0 - gm.phi * gm.phi);
            p[4][4] = gm.p0_mean_dps2;
        }
        if !(u.r_mean_dps2 > 0.0 && pr.zupt_sigma_dps > 0.0) {
            return Err("measurement noise covariance is not positive definite".into());
        }
        let mut f_cols = [[0; D]; D];
        let mut f_len = [0; D];
        for ((row, cols), len) in fd.iter().zip(&mut f_cols).zip(&mut f_len) {
            for (j, _) in row.iter().enumerate().filter(|(_, v)| **v != 0.0) {
                cols[*len] = j;
                *len += 1;
            }
        }
        Ok(Motion {
            f: fd,
            f_cols,
            f_len,
            q: qd,
            x: [0.0; D],
            p,
            inv_sd_mean: 1.0 / u.r_mean_dps2.sqrt(),
            inv_sd_zupt: 1.0 / pr.zupt_sigma_dps,
        })
    }

    /// The common-mode drift `c` (plus `c_g` with five states) and its variance, deg/s and
    /// (deg/s)^2.
    #[inline]
    pub(crate) fn common_drift(&self) -> (f64, f64) {
        if D == 5 {
            (
                self.x[3] + self.x[4],
                self.p[3][3] + self.p[4][4] + 2.0 * self.p[3][4],
            )
        } else {
            (self.x[3], self.p[3][3])
        }
    }

    /// The update by the array mean `z` (and the zero-rate pseudo-measurement with
    /// `zupt`): returns the NIS and `ln det` of the whitened innovation covariance (the sum
    /// over the sequential updates; both not finite when the covariance is indefinite).
    #[inline]
    pub(crate) fn update_mean(&mut self, z: f64, zupt: bool) -> (f64, f64) {
        // The mean sees omega, c and c_g; the zero-rate pseudo-measurement omega alone.
        let (mut nis, s) = self.update(
            if D == 5 { &[1, 3, 4] } else { &[1, 3] },
            z,
            self.inv_sd_mean,
        );
        let mut log_det = s.ln();
        if zupt {
            let (nis_z, s_z) = self.update(&[1], 0.0, self.inv_sd_zupt);
            nis += nis_z;
            log_det += s_z.ln();
        }
        self.symmetrize();
        (nis, log_det)
    }

    /// `x = F x`, `P = F P F' + Q`, over the nonzero entries of `F` only.
    #[inline]
    pub(crate) fn predict(&mut self) {
        let (f, p) = (&self.f, &self.p);
        let mut x = [0.0; D];
        let mut fp = [[0.0; D]; D];
        for i in 0..D {
            for &l in &self.f_cols[i][..self.f_len[i]] {
                let fil = f[i][l];
                x[i] += fil * self.x[l];
                for j in 0..D {
                    fp[i][j] += fil * p[l][j];
                }
            }
        }
        let mut np = self.q;
        for j in 0..D {
            let cols = &self.f_cols[j][..self.f_len[j]];
            for (npi, fpi) in np.iter_mut().zip(&fp) {
                let mut acc = npi[j];
                for &l in cols {
                    acc += fpi[l] * f[j][l];
                }
                npi[j] = acc;
            }
        }
        self.x = x;
        self.p = np;
    }

    /// One scalar measurement `y = h x + v` with `h` 1 at the states `h_ones` (increasing)
    /// and 0 elsewhere, `v` with standard deviation `1 / inv_sd` (whitened, as `Kf` does);
    /// returns its NIS and whitened innovation variance (both NaN when the covariance is
    /// indefinite).
    #[inline]
    fn update(&mut self, h_ones: &[usize], y: f64, inv_sd: f64) -> (f64, f64) {
        let p = &mut self.p;
        // P h' and h v, h whitened (each 1 of h times inv_sd).
        let mat_vec = |p: &[[f64; D]; D]| {
            let mut out = [0.0; D];
            for i in 0..D {
                for &j in h_ones {
                    out[i] += p[i][j] * inv_sd;
                }
            }
            out
        };
        let dot = |v: &[f64; D]| h_ones.iter().map(|&j| inv_sd * v[j]).sum::<f64>();
        let ph = mat_vec(p);
        let s = dot(&ph) + 1.0;
        if !(s > 0.0 && s.is_finite()) {
            return (f64::NAN, f64::NAN);
        }
        let innov = y * inv_sd - dot(&self.x);
        let k = ph.map(|v| v / s);
        for i in 0..D {
            self.x[i] += innov * k[i];
            for j in 0..D {
                p[i][j] -= k[i] * ph[j];
            }
        }
        // Joseph form (see `kalman.rs`): P = M - (M h') k' + k k' with M = P - k ph'.
        let mh = mat_vec(p);
        for i in 0..D {
            for j in 0..D {
                p[i][j] += (k[i] - mh[i]) * k[j];
            }
        }
        (innov * innov / s, s)
    }

    fn symmetrize(&mut self) {
        for i in 0..D {
            for j in 0..i {
                let v = 0.5 * (self.p[i][j] + self.p[j][i]);
                self.p[i][j] = v;
                self.p[j][i] = v;
            }
        }
    }
}
