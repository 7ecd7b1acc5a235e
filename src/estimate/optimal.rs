//! The statistically optimal joint filter under the model (docs/estimation.md section 4).
//!
//! State `x = [phi, omega, alpha, b_1 .. b_N]` (angle deg, rate deg/s, angular acceleration
//! deg/s^2, drifts deg/s). Motion: white jerk with PSD `q_j`, the standard discretisation
//! `Q_m = q_j [[T^5/20, T^4/8, T^3/6], [T^4/8, T^3/3, T^2/2], [T^3/6, T^2/2, T]]`; drifts:
//! random walks with `Q_b = K^2 C_b T`. Measurements `y_i = omega + b_i + n_i`,
//! `R = sigma^2 C_a` (correlated). Joseph-form updates while the covariance is time-varying;
//! once the gain has converged (`steady::Watch`: largest relative change below 1e-9 per step
//! checked every 64 steps over 512, and no zero-rate update pending; a uniform array runs
//! split instead, `split.rs`) the gain is frozen: each sample then
//! costs one small matrix-vector product. `phi` integrates the rate and is never observed, so its variance
//! grows without bound; it is reported but does not take part in the convergence test.
//!
//! Bias instability: when the noise carries [`super::GaussMarkov`] terms (a model file's
//! `bias_instability_tau_s`), the state gains `g_1 .. g_N` after the drifts, each decaying by
//! `exp(-T / tau_i)` per step, started and driven at its stationary covariance; the
//! measurement is `omega + b_i + g_i + n_i` and the drift reported is `b_i + g_i`. A uniform
//! array with one correlation time still splits (`split.rs`, a five-state motion filter);
//! otherwise 3 + 2N states, the gain frozen once converged.
//!
//! Zero-rate update: while `t < static_until_s` a pseudo-measurement `omega = 0` with
//! standard deviation `zupt_sigma_dps` joins every update (bias calibration at rest; it makes
//! the common-mode drift observable).

use super::kalman::{Kf, Meas, Model};
use super::split::{Priors, Split, Uniform};
use super::steady::{Frozen, Watch};
use super::{ArrayNoise, Estimate, Estimator, Tuning};
use nalgebra::{DMatrix, DVector};

/// Configuration of [`Optimal`].
#[derive(Debug, Clone, PartialEq)]
pub struct OptimalConfig {
    /// White-jerk PSD of the motion, (deg/s^3)^2 / Hz.
    pub jerk_psd: f64,
    /// Zero-rate updates until this board time, s.
    pub static_until_s: Option<f64>,
    /// Standard deviation of the zero-rate pseudo-measurement, deg/s.
    pub zupt_sigma_dps: f64,
    /// Prior standard deviation of each drift, deg/s.
    pub drift_prior_dps: f64,
    /// Prior standard deviation of the rate, deg/s.
    pub rate_prior_dps: f64,
    /// The fast forms: a uniform array's exact split (`split.rs`) from the first sample,
    /// otherwise the gain frozen once converged. `false`: the plain time-varying joint
    /// filter (the reference the fast forms are tested against).
    pub steady_state: bool,
}

impl OptimalConfig {
    pub(crate) fn priors(&self) -> Priors {
        Priors {
            rate_prior_dps: self.rate_prior_dps,
            drift_prior_dps: self.drift_prior_dps,
            zupt_sigma_dps: self.zupt_sigma_dps,
        }
    }

    /// From the shared tuning.
    pub fn from_tuning(t: &Tuning) -> OptimalConfig {
        OptimalConfig {
            jerk_psd: t.jerk_psd,
            static_until_s: t.static_until_s,
            zupt_sigma_dps: 1e-4,
            drift_prior_dps: t.drift_prior_dps,
            rate_prior_dps: 100.0,
            steady_state: true,
        }
    }
}

/// The joint filter.
pub struct Optimal {
    kf: Kf,
    n: usize,
    cfg: OptimalConfig,
    y_zupt: Vec<f64>,
    watch: Watch,
    steady: Option<Frozen>,
    /// The exact split of a uniform array (then `kf` is not used).
    split: Option<Split>,
    out: Estimate,
}

/// Floor on each drift's increment variance per step, (deg/s)^2: keeps the drift covariance
/// positive when the model has no RRW.
pub(crate) const DRIFT_Q_FLOOR_DPS2: f64 = 1e-18;

/// The joint filter's state dimension: `[phi, omega, alpha, b_1 .. b_N]`, then with a
/// Gauss-Markov bias instability `g_1 .. g_N` (each gyro's drift is then `b_i + g_i`).
pub(crate) fn joint_dim(noise: &ArrayNoise) -> usize {
    let n = noise.n();
    if noise.gauss_markov.is_some() {
        3 + 2 * n
    } else {
        3 + n
    }
}

/// Drift `i` of the joint state `x` and its variance from the covariance `p`, deg/s and
/// (deg/s)^2: `b_i`, plus `g_i` when the state carries the Gauss-Markov terms.
pub(crate) fn joint_drift(x: &DVector<f64>, p: &DMatrix<f64>, n: usize, i: usize) -> (f64, f64) {
    let b = 3 + i;
    if x.len() == 3 + n {
        return (x[b], p[(b, b)]);
    }
    let g = 3 + n + i;
    (x[b] + x[g], p[(b, b)] + p[(g, g)] + 2.0 * p[(b, g)])
}

/// The model matrices of the joint filter.
pub(crate) fn joint_model(noise: &ArrayNoise, jerk_psd: f64) -> Model {
    let n = noise.n();
    let t = noise.dt_s;
    let dim = joint_dim(noise);
    let mut f = DMatrix::identity(dim, dim);
    f[(0, 1)] = t;
    f[(0, 2)] = t * t / 2.0;
    f[(1, 2)] = t;
    let mut q = DMatrix::zeros(dim, dim);
    let qm = [
        [t.powi(5) / 20.0, t.powi(4) / 8.0, t.powi(3) / 6.0],
        [t.powi(4) / 8.0, t.powi(3) / 3.0, t * t / 2.0],
        [t.powi(3) / 6.0, t * t / 2.0, t],
    ];
    for i in 0..3 {
        for j in 0..3 {
            q[(i, j)] = jerk_psd * qm[i][j];
        }
    }
    for i in 0..n {
        for j in 0..n {
            q[(3 + i, 3 + j)] = noise.drift_rw_dps2_per_s[(i, j)] * t;
        }
        q[(3 + i, 3 + i)] += DRIFT_Q_FLOOR_DPS2;
    }
    if let Some(gm) = &noise.gauss_markov {
        let (phi, qg) = gm.step(t);
        for i in 0..n {
            f[(3 + n + i, 3 + n + i)] = phi[i];
            for j in 0..n {
                q[(3 + n + i, 3 + n + j)] = qg[(i, j)];
            }
        }
    }
    let mut h = DMatrix::zeros(n, dim);
    for i in 0..n {
        h[(i, 1)] = 1.0;
        h[(i, 3 + i)] = 1.0;
        if dim > 3 + n {
            h[(i, 3 + n + i)] = 1.0;
        }
    }
    Model {
        f,
        q,
        h,
        r: noise.white_cov_dps2.clone(),
    }
}

/// The time-varying joint filter under jerk PSD `jerk_psd` ((deg/s^3)^2/Hz) at its prior,
/// with the zero-rate pseudo-measurement as its alternative measurement.
pub(crate) fn joint_filter(
    noise: &ArrayNoise,
    jerk_psd: f64,
    pr: &Priors,
) -> Result<Kf, super::EstimateError> {
    let n = noise.n();
    if noise.white_cov_dps2.clone().cholesky().is_none() {
        return Err("white-noise covariance is not positive definite".into());
    }
    let dim = joint_dim(noise);
    let model = joint_model(noise, jerk_psd);
    let mut p0 = DMatrix::zeros(dim, dim);
    p0[(0, 0)] = 1.0;
    p0[(1, 1)] = pr.rate_prior_dps.powi(2);
    p0[(2, 2)] = (pr.rate_prior_dps * 10.0).powi(2);
    for i in 0..n {
        p0[(3 + i, 3 + i)] = pr.drift_prior_dps.powi(2);
    }
    // The Gauss-Markov terms start from their stationary distribution.
    if let Some(gm) = &noise.gauss_markov {
        p0.view_mut((3 + n, 3 + n), (n, n)).copy_from(&gm.cov_dps2);
    }
    let mut h_zupt = DMatrix::zeros(n + 1, dim);
    h_zupt.view_mut((0, 0), (n, dim)).copy_from(&model.h);
    h_zupt[(n, 1)] = 1.0;
    let mut r_zupt = DMatrix::zeros(n + 1, n + 1);
    r_zupt.view_mut((0, 0), (n, n)).copy_from(&model.r);
    r_zupt[(n, n)] = pr.zupt_sigma_dps.powi(2);
    let mut kf = Kf::new(model, DVector::zeros(dim), p0)?;
    kf.alt = Some(Meas::new(h_zupt, r_zupt)?);
    Ok(kf)
}

impl Optimal {
    /// The joint filter for `noise`.
    pub fn new(noise: &ArrayNoise, cfg: &OptimalConfig) -> Result<Optimal, super::EstimateError> {
        let n = noise.n();
        let pr = cfg.priors();
        let kf = joint_filter(noise, cfg.jerk_psd, &pr)?;
        let split = match Uniform::of(noise, DRIFT_Q_FLOOR_DPS2) {
            Some(u) if cfg.steady_state => Some(Split::new(n, u, &kf.f, &kf.q, &pr)?),
            _ => None,
        };
        Ok(Optimal {
            split,
            kf,
            n,
            cfg: cfg.clone(),
            y_zupt: vec![0.0; n + 1],
            // phi integrates the unobservable common-mode rate: its variance grows faster
            // than linearly, so it stays out of the convergence test.
            watch: Watch::new(&[0]),
            steady: None,
            out: Estimate {
                drift_dps: vec![0.0; n],
                drift_sigma_dps: vec![0.0; n],
                ..Estimate::default()
            },
        })
    }

    /// The model matrices `(F, Q, H, R)` (for cross-checks against other implementations).
    pub fn model(&self) -> (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>, DMatrix<f64>) {
        let k = &self.kf;
        (k.f.clone(), k.q.clone(), k.meas.h.clone(), k.meas.r.clone())
    }

    /// True once the gain is frozen (never for a uniform array: its split filter is exact
    /// and as cheap from the first sample).
    pub fn is_steady(&self) -> bool {
        self.steady.is_some()
    }

    /// True when the filter runs as the exact split of a uniform array (see `split.rs`).
    pub fn is_split(&self) -> bool {
        self.split.is_some()
    }

    /// Current covariance, state order `[phi, omega, alpha, b..]` (in steady state
    /// `p0 + k dp`).
    pub fn covariance(&self) -> DMatrix<f64> {
        if let Some(s) = &self.split {
            return s.covariance();
        }
        match &self.steady {
            Some(s) => s.covariance(),
            None => self.kf.p.clone(),
        }
    }

    /// Current state.
    pub fn state(&self) -> Vec<f64> {
        if let Some(s) = &self.split {
            return s.state();
        }
        match &self.steady {
            Some(s) => s.x().to_vec(),
            None => self.kf.x.iter().copied().collect(),
        }
    }

    fn update_steady(&mut self, rates_dps: &[f64]) {
        let s = self.steady.as_mut().expect("steady");
        let nis = s.step(rates_dps);
        let x = s.x();
        self.out.rate_dps = x[1];
        self.out.rate_sigma_dps = s.var(1).sqrt();
        let n = self.n;
        let gm = x.len() > 3 + n;
        for i in 0..n {
            let (b, var) = if gm {
                let (b, g) = (3 + i, 3 + n + i);
                (x[b] + x[g], s.var(b) + s.var(g) + 2.0 * s.cov(b, g))
            } else {
                (x[3 + i], s.var(3 + i))
            };
            self.out.drift_dps[i] = b;
            self.out.drift_sigma_dps[i] = var.max(0.0).sqrt();
        }
        self.out.nis = Some(nis);
    }
}

impl Estimator for Optimal {
    fn name(&self) -> &'static str {
        "optimal"
    }

    fn update(&mut self, t_s: f64, rates_dps: &[f64]) -> &Estimate {
        let zupt = self.cfg.static_until_s.is_some_and(|until| t_s < until);
        if let Some(s) = &mut self.split {
            s.update(rates_dps, zupt, &mut self.out);
            return &self.out;
        }
        if self.steady.is_some() {
            self.update_steady(rates_dps);
            return &self.out;
        }
        let n = self.n;
        self.kf.predict();
        let res = if zupt {
            self.y_zupt[..n].copy_from_slice(rates_dps);
            self.y_zupt[n] = 0.0;
            let y = std::mem::take(&mut self.y_zupt);
            let r = self.kf.update_alt(&y);
            self.y_zupt = y;
            r
        } else {
            self.kf.update(rates_dps)
        };
        let Ok(nis) = res else {
            self.out.rate_dps = f64::NAN;
            self.out.nis = None;
            return &self.out;
        };
        self.out.rate_dps = self.kf.x[1];
        self.out.rate_sigma_dps = self.kf.p[(1, 1)].max(0.0).sqrt();
        for i in 0..n {
            let (b, var) = joint_drift(&self.kf.x, &self.kf.p, n, i);
            self.out.drift_dps[i] = b;
            self.out.drift_sigma_dps[i] = var.max(0.0).sqrt();
        }
        self.out.nis = Some(nis);
        if !zupt && self.cfg.steady_state {
            self.steady = self.watch.observe(&self.kf);
        }
        &self.out
    }

    fn zero_rate_until(&mut self, until_s: f64) -> Result<(), String> {
        if self.split.is_none() && self.steady.is_some() {
            // The frozen gain has no zero-rate form; the time-varying filter's state was
            // left behind when it froze.
            return Err(
                "the optimal filter froze its gain (a model whose gyros differ): \
                        reset the estimator and ask again before it converges, or give \
                        --static-until"
                    .into(),
            );
        }
        self.cfg.static_until_s = Some(until_s);
        Ok(())
    }
}

/// Rauch-Tung-Striebel smoothing of the joint filter over a recorded sequence: returns the
/// smoothed rate (deg/s) and its one-sigma (deg/s) for every sample. Offline.
pub fn rts_smooth(
    noise: &ArrayNoise,
    cfg: &OptimalConfig,
    times_s: &[f64],
    rates_dps: &[Vec<f64>],
) -> Result<Vec<(f64, f64)>, super::EstimateError> {
    let mut c = cfg.clone();
    c.steady_state = false;
    let mut f = Optimal::new(noise, &c)?;
    let steps = rates_dps.len();
    let mut xp = Vec::with_capacity(steps);
    let mut pp = Vec::with_capacity(steps);
    let mut xf = Vec::with_capacity(steps);
    let mut pf = Vec::with_capacity(steps);
    for (t, y) in times_s.iter().zip(rates_dps) {
        // Record the prediction the filter will make, then let it update.
        let fm = &f.kf.f;
        xp.push(fm * &f.kf.x);
        pp.push(fm * &f.kf.p * fm.transpose() + &f.kf.q);
        f.update(*t, y);
        xf.push(f.kf.x.clone());
        pf.push(f.kf.p.clone());
    }
    let fm = f.kf.f.clone();
    let mut xs = xf[steps - 1].clone();
    let mut ps = pf[steps - 1].clone();
    let mut out = vec![(0.0, 0.0); steps];
    out[steps - 1] = (xs[1], ps[(1, 1)].max(0.0).sqrt());
    for k in (0..steps - 1).rev() {
        // Invert the predicted covariance in correlation form (D^-1 P D^-1, D = sqrt of its
        // diagonal): the angle's variance and the drifts' differ by many orders of magnitude.
        let p1 = &pp[k + 1];
        let d = DVector::from_fn(p1.nrows(), |i, _| 1.0 / p1[(i, i)].max(1e-300).sqrt());
        let corr = DMatrix::from_fn(p1.nrows(), p1.ncols(), |i, j| p1[(i, j)] * d[i] * d[j]);
        let cinv = match corr.clone().cholesky() {
            Some(c) => c.inverse(),
            None => corr
                .try_inverse()
                .ok_or("predicted covariance is singular")?,
        };
        let pinv = DMatrix::from_fn(p1.nrows(), p1.ncols(), |i, j| cinv[(i, j)] * d[i] * d[j]);
        let c = &pf[k] * fm.transpose() * pinv;
        xs = &xf[k] + &c * (&xs - &xp[k + 1]);
        ps = &pf[k] + &c * (&ps - &pp[k + 1]) * c.transpose();
        out[k] = (xs[1], ps[(1, 1)].max(0.0).sqrt());
    }
    Ok(out)
}
