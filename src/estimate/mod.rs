//! Array estimators: pure math on nalgebra. No async, no clock, no protocol types; time is
//! an input (`t_s`, seconds of board time).
//!
//! Every estimator takes one calibrated sample of N rates (deg/s) at a time and gives an
//! [`Estimate`]: the fused rate, per-gyro drift estimates and their one-sigma uncertainties,
//! and the normalised innovation squared where the estimator has one.
//!
//! | name | what | notes |
//! |---|---|---|
//! | `mean` | plain average | baseline |
//! | `blue` | best linear unbiased combination, weights `R^-1 1 / (1' R^-1 1)` | white-noise bound |
//! | `paper-static` | the paper's eq 8-11, 20: state `[b_1..b_N, omega]`, `H = [I | 1]` | as written |
//! | `paper-dynamic` | eq 12-16 difference drift identifier, then eq 17-19 smoother | as written |
//! | `optimal` | joint filter `[phi, omega, alpha, b_1..b_N]` (and `g_1..g_N`, Gauss-Markov bias instability, when modelled), correlated R and Q | a uniform array: split exactly (`split.rs`); else steady-state gain once converged |
//! | `adaptive` | IMM over `optimal`'s state: a ladder of jerk PSDs from rest to manoeuvre | time-varying, M filters per sample (`adaptive.rs`) |

mod adaptive;
pub mod isolate;
mod kalman;
mod optimal;
mod paper;
mod split;
mod steady;
pub mod wavelet;

pub use adaptive::{
    Adaptive, AdaptiveConfig, DEFAULT_JERK_PSDS, DEFAULT_SWITCH_RATE_HZ, MIX_FLOOR,
};
pub use isolate::{FaultDetector, Isolating, IsolationEvent};
pub use optimal::{Optimal, OptimalConfig, rts_smooth};
pub use paper::{PaperDynamic, PaperStatic};

use nalgebra::{DMatrix, DVector};

/// What an estimator says after one sample.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Estimate {
    /// Fused angular rate, deg/s.
    pub rate_dps: f64,
    /// One-sigma uncertainty of the fused rate as the estimator sees it, deg/s.
    pub rate_sigma_dps: f64,
    /// Each gyro's estimated drift (bias), deg/s.
    pub drift_dps: Vec<f64>,
    /// One-sigma uncertainty of each drift estimate, deg/s.
    pub drift_sigma_dps: Vec<f64>,
    /// Normalised innovation squared of this update (dimensionless; mean = measurement
    /// dimension when the filter's covariance is honest), if the estimator has innovations.
    pub nis: Option<f64>,
    /// Gyros left out as failing (bit i: gyro i), by [`Isolating`]; 0 otherwise.
    pub isolated_mask: u32,
}

/// An array estimator.
pub trait Estimator: Send {
    /// Its name as on the command line.
    fn name(&self) -> &'static str;
    /// Feeds one sample: `t_s` board time in seconds, `rates_dps` one rate per gyro.
    fn update(&mut self, t_s: f64, rates_dps: &[f64]) -> &Estimate;
    /// Gyros isolated or taken back since the last call (only [`Isolating`] has any).
    fn take_isolation_events(&mut self) -> Vec<IsolationEvent> {
        Vec::new()
    }
    /// From now until board time `until_s` (s), a zero-rate pseudo-measurement joins every
    /// update: the array is held still, and the drifts are calibrated at rest. `Err` says
    /// why this estimator cannot (only the joint filter has the update).
    fn zero_rate_until(&mut self, until_s: f64) -> Result<(), String> {
        let _ = until_s;
        Err(format!(
            "the {} estimator has no zero-rate update",
            self.name()
        ))
    }
}

/// The noise the estimators assume, per sample at period `dt_s`.
#[derive(Debug, Clone, PartialEq)]
pub struct ArrayNoise {
    /// Sample period, s.
    pub dt_s: f64,
    /// Covariance of the gyros' white noise per sample, (deg/s)^2 (N x N).
    pub white_cov_dps2: DMatrix<f64>,
    /// Drift rate-random-walk intensity: covariance of the drift increment per second,
    /// (deg/s)^2 / s (N x N): `K^2 C_b` with K in deg/s/sqrt(s).
    pub drift_rw_dps2_per_s: DMatrix<f64>,
    /// The bias instability as one first-order Gauss-Markov term per gyro, if modelled
    /// (the joint filters then carry a second drift state per gyro).
    pub gauss_markov: Option<GaussMarkov>,
}

/// The stationary sigma, deg/s, of the one Gauss-Markov term that stands for a bias
/// instability of `bias_instability_dph` (deg/h): the term's Allan deviation peaks at the
/// flicker floor, `GM_ADEV_PEAK sigma = 0.664 B` ([`crate::stats::GM_ADEV_PEAK`]).
pub fn gm_sigma_dps(bias_instability_dph: f64) -> f64 {
    0.664 * bias_instability_dph / 3600.0 / crate::stats::GM_ADEV_PEAK
}

/// The bias instability of each gyro as a first-order Gauss-Markov process
/// `g' = -g / tau + w` (docs/estimation.md section 2).
#[derive(Debug, Clone, PartialEq)]
pub struct GaussMarkov {
    /// Correlation time of each gyro's term, s.
    pub tau_s: Vec<f64>,
    /// Stationary covariance of the terms, (deg/s)^2 (N x N): `sigma_i sigma_j C_b`, the
    /// drift correlation `C_b`.
    pub cov_dps2: DMatrix<f64>,
}

impl GaussMarkov {
    /// Per step of `dt_s` seconds: each term's factor `exp(-dt / tau)` and the covariance
    /// of the increments, `cov_ij (1 - phi_i phi_j)` (deg/s)^2 (what keeps the terms
    /// stationary).
    pub fn step(&self, dt_s: f64) -> (Vec<f64>, DMatrix<f64>) {
        let phi: Vec<f64> = self.tau_s.iter().map(|t| (-dt_s / t).exp()).collect();
        let n = phi.len();
        let q = DMatrix::from_fn(n, n, |i, j| self.cov_dps2[(i, j)] * (1.0 - phi[i] * phi[j]));
        (phi, q)
    }
}

impl ArrayNoise {
    /// Number of gyros.
    pub fn n(&self) -> usize {
        self.white_cov_dps2.nrows()
    }

    /// From per-gyro ARW N (deg/sqrt(h)), RRW K (deg/h/sqrt(h)) and the correlation matrices
    /// of the white noise and of the drift, at sample rate `rate_hz`.
    pub fn from_ieee952(
        arw_dpsh: &[f64],
        rrw_dphsh: &[f64],
        white_corr: &DMatrix<f64>,
        drift_corr: &DMatrix<f64>,
        rate_hz: f64,
    ) -> ArrayNoise {
        let n = arw_dpsh.len();
        let dt_s = 1.0 / rate_hz;
        let sigma: Vec<f64> = arw_dpsh.iter().map(|a| a / 60.0 / dt_s.sqrt()).collect();
        let k: Vec<f64> = rrw_dphsh.iter().map(|k| k / 216_000.0).collect();
        ArrayNoise {
            dt_s,
            white_cov_dps2: DMatrix::from_fn(n, n, |i, j| white_corr[(i, j)] * sigma[i] * sigma[j]),
            drift_rw_dps2_per_s: DMatrix::from_fn(n, n, |i, j| drift_corr[(i, j)] * k[i] * k[j]),
            gauss_markov: None,
        }
    }

    /// The same noise with each gyro's bias instability `bias_instability_dph` (B, deg/h)
    /// as a Gauss-Markov term of correlation time `tau_s` (s) and stationary sigma
    /// [`gm_sigma_dps`], correlated across gyros by `drift_corr`: the `bias_instability_tau_s`
    /// of a noise-model file. Unchanged unless every gyro has a time and some gyro a B.
    pub fn with_bias_instability(
        mut self,
        bias_instability_dph: &[f64],
        tau_s: &[Option<f64>],
        drift_corr: &DMatrix<f64>,
    ) -> ArrayNoise {
        let taus: Option<Vec<f64>> = tau_s.iter().copied().collect();
        if let Some(tau_s) = taus
            && bias_instability_dph.iter().any(|&b| b > 0.0)
        {
            let s: Vec<f64> = bias_instability_dph
                .iter()
                .map(|&b| gm_sigma_dps(b))
                .collect();
            let n = s.len();
            self.gauss_markov = Some(GaussMarkov {
                tau_s,
                cov_dps2: DMatrix::from_fn(n, n, |i, j| drift_corr[(i, j)] * s[i] * s[j]),
            });
        }
        self
    }

    /// Variance of the best linear unbiased combination of one sample, (deg/s)^2:
    /// `1 / (1' R^-1 1)`.
    pub fn blue_variance_dps2(&self) -> f64 {
        let n = self.n();
        let ones = DVector::from_element(n, 1.0);
        let rinv = self
            .white_cov_dps2
            .clone()
            .try_inverse()
            .unwrap_or_else(|| DMatrix::identity(n, n) * f64::INFINITY);
        1.0 / (ones.transpose() * rinv * ones)[(0, 0)]
    }
}

/// The plain average.
pub struct Mean {
    out: Estimate,
    sigma_dps: f64,
}

impl Mean {
    /// A mean over the array; its sigma is `sqrt(1' R 1) / N`.
    pub fn new(noise: &ArrayNoise) -> Mean {
        let n = noise.n();
        let sigma_dps = (noise.white_cov_dps2.sum()).sqrt() / n as f64;
        Mean {
            out: Estimate {
                drift_dps: vec![0.0; n],
                drift_sigma_dps: vec![0.0; n],
                ..Estimate::default()
            },
            sigma_dps,
        }
    }
}

impl Estimator for Mean {
    fn name(&self) -> &'static str {
        "mean"
    }
    fn update(&mut self, _t_s: f64, rates_dps: &[f64]) -> &Estimate {
        self.out.rate_dps = rates_dps.iter().sum::<f64>() / rates_dps.len() as f64;
        self.out.rate_sigma_dps = self.sigma_dps;
        &self.out
    }
}

/// The best linear unbiased combination of one sample under the white-noise covariance.
pub struct Blue {
    weights: Vec<f64>,
    out: Estimate,
}

impl Blue {
    /// Weights `R^-1 1 / (1' R^-1 1)`; fails when R is singular.
    pub fn new(noise: &ArrayNoise) -> Result<Blue, EstimateError> {
        let n = noise.n();
        let rinv = noise
            .white_cov_dps2
            .clone()
            .try_inverse()
            .ok_or("white-noise covariance is singular: BLUE is undefined")?;
        let w = &rinv * DVector::from_element(n, 1.0);
        let total = w.sum();
        Ok(Blue {
            weights: w.iter().map(|x| x / total).collect(),
            out: Estimate {
                rate_sigma_dps: (1.0 / total).sqrt(),
                drift_dps: vec![0.0; n],
                drift_sigma_dps: vec![0.0; n],
                ..Estimate::default()
            },
        })
    }

    /// The weights, summing to 1.
    pub fn weights(&self) -> &[f64] {
        &self.weights
    }
}

impl Estimator for Blue {
    fn name(&self) -> &'static str {
        "blue"
    }
    fn update(&mut self, _t_s: f64, rates_dps: &[f64]) -> &Estimate {
        self.out.rate_dps = self.weights.iter().zip(rates_dps).map(|(w, x)| w * x).sum();
        &self.out
    }
}

/// The live estimators, by kind. Named on the command line and in session metadata in
/// kebab case (`paper-static`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EstimatorKind {
    /// The plain mean of the gyros.
    Mean,
    /// The best linear unbiased combination of one sample (no memory).
    Blue,
    /// The paper's static array Kalman filter.
    PaperStatic,
    /// The paper's dynamic, difference-based drift identifier.
    PaperDynamic,
    /// The statistically optimal joint filter (rate, jerk model, every gyro's drift).
    Optimal,
    /// The motion-adaptive IMM filter over the joint filter's state.
    Adaptive,
}

impl EstimatorKind {
    /// Every live estimator, in the order the tables list them.
    pub const ALL: [EstimatorKind; 6] = [
        EstimatorKind::Mean,
        EstimatorKind::Blue,
        EstimatorKind::PaperStatic,
        EstimatorKind::PaperDynamic,
        EstimatorKind::Optimal,
        EstimatorKind::Adaptive,
    ];

    /// Its name as on the command line.
    pub fn name(self) -> &'static str {
        match self {
            EstimatorKind::Mean => "mean",
            EstimatorKind::Blue => "blue",
            EstimatorKind::PaperStatic => "paper-static",
            EstimatorKind::PaperDynamic => "paper-dynamic",
            EstimatorKind::Optimal => "optimal",
            EstimatorKind::Adaptive => "adaptive",
        }
    }
}

impl std::fmt::Display for EstimatorKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for EstimatorKind {
    type Err = EstimateError;
    fn from_str(s: &str) -> Result<EstimatorKind, EstimateError> {
        EstimatorKind::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| EstimateError::UnknownEstimator(s.to_string()))
    }
}

/// Why an estimator could not be built or run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EstimateError {
    /// No live estimator has this name.
    #[error(
        "unknown estimator {0:?} (live: mean, blue, paper-static, paper-dynamic, optimal, adaptive)"
    )]
    UnknownEstimator(String),
    /// The noise model or the tuning cannot make this filter (the text says why: a
    /// covariance not positive definite, too few gyros, dimensions that disagree).
    #[error("{0}")]
    Model(String),
}

impl From<String> for EstimateError {
    fn from(s: String) -> EstimateError {
        EstimateError::Model(s)
    }
}

impl From<&str> for EstimateError {
    fn from(s: &str) -> EstimateError {
        EstimateError::Model(s.to_string())
    }
}

/// Tuning shared by the estimators that need it beyond the noise model.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Tuning {
    /// The paper's assumed correlation rho between gyros (eq 20).
    pub paper_rho: f64,
    /// White-jerk PSD of the motion model, (deg/s^3)^2 / Hz (= deg^2/s^5): how fast the
    /// true rate may change.
    pub jerk_psd: f64,
    /// Zero-rate update until this board time, s (the board is known to be at rest).
    pub static_until_s: Option<f64>,
    /// Prior one-sigma of each gyro's drift at the start, deg/s (what is known of the
    /// turn-on bias).
    pub drift_prior_dps: f64,
}

impl Default for Tuning {
    fn default() -> Self {
        Tuning {
            paper_rho: 0.5,
            jerk_psd: 1e4,
            static_until_s: None,
            drift_prior_dps: 1.0,
        }
    }
}

/// Builds a live estimator.
pub fn build(
    kind: EstimatorKind,
    noise: &ArrayNoise,
    tuning: &Tuning,
) -> Result<Box<dyn Estimator>, EstimateError> {
    Ok(match kind {
        EstimatorKind::Mean => Box::new(Mean::new(noise)),
        EstimatorKind::Blue => Box::new(Blue::new(noise)?),
        EstimatorKind::PaperStatic => Box::new(PaperStatic::new(noise, tuning.paper_rho)?),
        EstimatorKind::PaperDynamic => {
            Box::new(PaperDynamic::new(noise, tuning.paper_rho, tuning.jerk_psd)?)
        }
        EstimatorKind::Optimal => {
            Box::new(Optimal::new(noise, &OptimalConfig::from_tuning(tuning))?)
        }
        EstimatorKind::Adaptive => {
            Box::new(Adaptive::new(noise, &AdaptiveConfig::from_tuning(tuning))?)
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blue_bound_matches_the_closed_form_for_equicorrelation() {
        let n = 3;
        let rho = 0.3;
        let corr = DMatrix::from_fn(n, n, |i, j| if i == j { 1.0 } else { rho });
        let noise = ArrayNoise::from_ieee952(&[6.0; 3], &[0.0; 3], &corr, &corr, 1000.0);
        let s2 = noise.white_cov_dps2[(0, 0)];
        let want = s2 * (1.0 + (n as f64 - 1.0) * rho) / n as f64;
        assert!((noise.blue_variance_dps2() / want - 1.0).abs() < 1e-12);
        let b = Blue::new(&noise).unwrap();
        assert!((b.weights().iter().sum::<f64>() - 1.0).abs() < 1e-12);
    }
}
