//! IEEE 952 fit of the Allan variance: weighted least squares over the basis curves
//! `AVAR(tau) = 3 Q^2 / tau^2 + N^2 / tau + (0.664 B)^2 + K^2 tau / 3 + R^2 tau^2 / 2`
//! (Q quantisation, N angle random walk, B bias instability, K rate random walk, R rate
//! ramp; data in deg/s). Weights are `1 / var(AVAR_i)` with `var = 2 AVAR_i^2 / edf_i`;
//! coefficients are kept non-negative by dropping negative ones and refitting. The
//! parameter uncertainties come from the covariance `(X' W X)^-1` of the coefficients,
//! scaled by the fit's reduced chi-square when it exceeds 1.

use super::allan::{AdevPoint, edf_white};
use nalgebra::{DMatrix, DVector};

/// A fitted parameter with its one-sigma uncertainty and 95 % interval (same unit).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Param {
    /// Value.
    pub value: f64,
    /// One-sigma uncertainty.
    pub sigma: f64,
    /// Lower end of the 95 % interval.
    pub lo: f64,
    /// Upper end of the 95 % interval.
    pub hi: f64,
}

impl Param {
    /// A value with a symmetric normal interval (`value +- 1.96 sigma`, clipped at 0 below).
    pub fn normal(value: f64, sigma: f64) -> Param {
        Param {
            value,
            sigma,
            lo: (value - 1.96 * sigma).max(0.0),
            hi: value + 1.96 * sigma,
        }
    }

    /// A correlation with a normal interval clipped to [-1, 1].
    pub fn correlation(value: f64, sigma: f64) -> Param {
        Param {
            value,
            sigma,
            lo: (value - 1.96 * sigma).max(-1.0),
            hi: (value + 1.96 * sigma).min(1.0),
        }
    }

    /// True when `truth` lies inside the 95 % interval.
    pub fn covers(&self, truth: f64) -> bool {
        self.lo <= truth && truth <= self.hi
    }
}

/// The five IEEE 952 terms in base units (data in deg/s): Q deg, N deg/sqrt(s), B deg/s,
/// K deg/s/sqrt(s), R deg/s^2.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Fit {
    /// Quantisation noise Q, deg.
    pub q_deg: Param,
    /// Angle random walk N, deg/sqrt(s).
    pub n_dpss: Param,
    /// Bias instability B, deg/s.
    pub b_dps: Param,
    /// Rate random walk K, deg/s/sqrt(s).
    pub k_dpss: Param,
    /// Rate ramp R, deg/s^2.
    pub r_dps2: Param,
}

/// AVAR basis factors of the terms Q, N, B, K, R (`AVAR = sum_k c_k^2 FACTORS[k] tau^POWERS[k]`).
pub const FACTORS: [f64; 5] = [3.0, 1.0, 0.664 * 0.664, 1.0 / 3.0, 0.5];
/// Powers of tau of the AVAR basis of Q, N, B, K, R.
pub const POWERS: [i32; 5] = [-2, -1, 0, 1, 2];

impl Fit {
    /// The five parameters in the order Q, N, B, K, R.
    pub fn params(&self) -> [Param; 5] {
        [
            self.q_deg,
            self.n_dpss,
            self.b_dps,
            self.k_dpss,
            self.r_dps2,
        ]
    }

    /// Mutable access in the order Q, N, B, K, R.
    pub fn params_mut(&mut self) -> [&mut Param; 5] {
        [
            &mut self.q_deg,
            &mut self.n_dpss,
            &mut self.b_dps,
            &mut self.k_dpss,
            &mut self.r_dps2,
        ]
    }

    /// The fitted Allan variance at `tau_s`, (unit of the data)^2.
    pub fn avar(&self, tau_s: f64) -> f64 {
        self.params()
            .iter()
            .enumerate()
            .map(|(k, p)| p.value * p.value * FACTORS[k] * tau_s.powi(POWERS[k]))
            .sum()
    }
}

/// Fits the curve of `n` samples.
pub fn fit(curve: &[AdevPoint], n: usize) -> Fit {
    let mut active = [true; 5];
    let mut coef = [0.0; 5];
    let mut cov = DMatrix::zeros(5, 5);
    for _ in 0..6 {
        let idx: Vec<usize> = (0..5).filter(|&k| active[k]).collect();
        if idx.is_empty() {
            break;
        }
        let rows = curve.len();
        let mut x = DMatrix::zeros(rows, idx.len());
        let mut y = DVector::zeros(rows);
        for (r, p) in curve.iter().enumerate() {
            let avar = p.adev * p.adev;
            let w = (edf_white(n, p.m) / 2.0).sqrt() / avar.max(1e-300);
            for (c, &k) in idx.iter().enumerate() {
                x[(r, c)] = w * FACTORS[k] * p.tau_s.powi(POWERS[k]);
            }
            y[r] = w * avar;
        }
        let xtx = x.transpose() * &x;
        let Some(inv) = xtx.clone().try_inverse() else {
            break;
        };
        let a = &inv * x.transpose() * &y;
        // The edf weights are only right for white noise and the dense curve's points are
        // correlated: scale the covariance by the reduced chi-square of the fit (at least 1),
        // so that the uncertainty follows the scatter actually seen.
        let resid = &y - &x * &a;
        let dof = rows.saturating_sub(idx.len()).max(1) as f64;
        let chi2_red = (resid.norm_squared() / dof).max(1.0);
        let negative: Vec<usize> = (0..idx.len()).filter(|&c| a[c] < 0.0).collect();
        coef = [0.0; 5];
        cov = DMatrix::zeros(5, 5);
        for (c, &k) in idx.iter().enumerate() {
            coef[k] = a[c];
            for (d, &l) in idx.iter().enumerate() {
                cov[(k, l)] = inv[(c, d)] * chi2_red;
            }
        }
        if negative.is_empty() {
            break;
        }
        for c in negative {
            active[idx[c]] = false;
        }
    }
    let param = |k: usize| {
        let a = coef[k].max(0.0);
        let v = a.sqrt();
        let sa = cov[(k, k)].max(0.0).sqrt();
        // sigma of sqrt(a) = sigma_a / (2 sqrt(a)); at a = 0, sqrt(sigma_a) bounds it.
        let sigma = if v > 0.0 { sa / (2.0 * v) } else { sa.sqrt() };
        Param::normal(v, sigma)
    };
    Fit {
        q_deg: param(0),
        n_dpss: param(1),
        b_dps: param(2),
        k_dpss: param(3),
        r_dps2: param(4),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_exact_terms() {
        let (n, b, k) = (0.005f64, 0.001f64, 5e-5f64);
        let curve: Vec<AdevPoint> = (0..30)
            .map(|i| {
                let m = 2usize.pow(i / 2) * if i % 2 == 1 { 3 } else { 2 };
                let tau = m as f64 * 0.01;
                let avar = n * n / tau + (0.664 * b).powi(2) + k * k * tau / 3.0;
                AdevPoint {
                    tau_s: tau,
                    m,
                    adev: avar.sqrt(),
                    terms: 1_000_000,
                }
            })
            .collect();
        let f = fit(&curve, 10_000_000);
        assert!((f.n_dpss.value / n - 1.0).abs() < 1e-6, "{f:?}");
        assert!((f.b_dps.value / b - 1.0).abs() < 1e-6, "{f:?}");
        assert!((f.k_dpss.value / k - 1.0).abs() < 1e-6, "{f:?}");
        assert!(f.q_deg.value < 1e-6 && f.r_dps2.value < 1e-9);
    }
}
