//! IEEE 952 fit of the Allan variance: weighted least squares over the basis curves
//! `AVAR(tau) = 3 Q^2 / tau^2 + N^2 / tau + (0.664 B)^2 + K^2 tau / 3 + R^2 tau^2 / 2`
//! (Q quantisation, N angle random walk, B bias instability, K rate random walk, R rate
//! ramp; data in deg/s). Weights are `1 / var(AVAR_i)` with `var = 2 AVAR_i^2 / edf_i`,
//! `AVAR_i` the fitted curve's (iteratively reweighted from the observed one); the
//! coefficients are the exact non-negative least-squares solution (every subset of terms
//! tried); a term the data do not support keeps its value but an interval from 0 ([`fit`]).
//! The parameter uncertainties come from the covariance `(X' W X)^-1` of the coefficients,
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
///
/// - Exact non-negative least squares: every subset of the five terms is fitted and, of
///   the fits whose coefficients are all non-negative, the one of the smallest chi-square is
///   kept (the constrained optimum is the unconstrained one on its own terms, so it is among
///   them). Dropping the negative coefficients and refitting, as before, need not reach it
///   (it can drop two terms where leaving out one was enough).
/// - Weights `sqrt(edf / 2) / AVAR`, first from the observed curve and then, iteratively
///   reweighted, from the fitted one ([`REWEIGHT_ROUNDS`]): weighting each point by its own
///   value favours the points that fall low, as the long-tau end of a rate random walk often
///   does (one-hour records of white noise and a rate random walk lost K altogether in one
///   gyro of five, and K came out 0.57 of the truth on average; reweighted, one in twelve
///   and 0.74).
/// - Whether the data support a term: the rise in chi-square when it is left out (the
///   others refitted, same weights), over the reduced chi-square and over the points per
///   octave of the curve (the dense curve's points are correlated; about one per octave is
///   independent), at least [`ENTRY_CHI2`] (chi-square with one degree of freedom at 5 %).
///   A term fitted but not supported keeps its value, and its interval starts at 0: a
///   bias instability fitted on white noise and rate random walk alone (where the fit gives
///   it a share of their crossing) is not claimed to be there.
pub fn fit(curve: &[AdevPoint], n: usize) -> Fit {
    fit_within(curve, n, ALL_TERMS)
}

/// The fit within the terms `allowed` (bit k for term k: 0 Q, 1 N, 2 B, 3 K, 4 R), the
/// others held at 0 and the allowed ones fitted as [`fit`] fits them (reweighted, exact
/// non-negative): the null model against which the bootstrap tests whether a record could
/// show a fitted term without having it, and the fit that stands once a term is dropped.
pub fn fit_within(curve: &[AdevPoint], n: usize, allowed: u32) -> Fit {
    let (coef, cov, scale) = irls(curve, n, allowed);
    let octaves = match (curve.first(), curve.last()) {
        (Some(a), Some(b)) if b.tau_s > a.tau_s => (b.tau_s / a.tau_s).log2(),
        _ => 1.0,
    };
    let per_octave = (curve.len() as f64 / octaves).max(1.0);
    let here = nnls(curve, n, &scale, allowed);
    let dof = curve
        .len()
        .saturating_sub(here.coef.iter().filter(|c| **c > 0.0).count());
    let inflation = (here.chi2 / dof.max(1) as f64).max(1.0) * per_octave;
    let supported = |k: usize| {
        coef[k] > 0.0
            && (k == ARW_TERM
                || (nnls(curve, n, &scale, allowed & !(1 << k)).chi2 - here.chi2) / inflation
                    >= ENTRY_CHI2)
    };
    let param = |k: usize| {
        let a = coef[k].max(0.0);
        let v = a.sqrt();
        let sa = cov[(k, k)].max(0.0).sqrt();
        // sigma of sqrt(a) = sigma_a / (2 sqrt(a)); at a = 0, sqrt(sigma_a) bounds it.
        let sigma = if v > 0.0 { sa / (2.0 * v) } else { sa.sqrt() };
        let p = Param::normal(v, sigma);
        if supported(k) {
            p
        } else {
            Param { lo: 0.0, ..p }
        }
    };
    Fit {
        q_deg: param(0),
        n_dpss: param(1),
        b_dps: param(2),
        k_dpss: param(3),
        r_dps2: param(4),
    }
}

/// Rounds of reweighting from the fitted curve after the first fit.
pub const REWEIGHT_ROUNDS: usize = 4;

/// Chi-square with one degree of freedom at 5 %: a term whose leaving out raises the
/// scaled chi-square less than this is not supported by the data.
pub const ENTRY_CHI2: f64 = 3.841_458_820_694_124;

/// Every term (bit k for term k: Q, N, B, K, R).
pub const ALL_TERMS: u32 = 0b11111;

/// The angle random walk's index: always supported when fitted.
const ARW_TERM: usize = 1;

/// The Allan variance of squared coefficients `coef` (Q, N, B, K, R) at `tau_s`.
fn avar_of(coef: &[f64; 5], tau_s: f64) -> f64 {
    (0..5)
        .map(|k| coef[k] * FACTORS[k] * tau_s.powi(POWERS[k]))
        .sum()
}

/// The fit within the terms `allowed` (bit k for term k), its weights reweighted from the
/// fitted curve: the squared coefficients, their covariance and the curve the last weights
/// came from.
fn irls(curve: &[AdevPoint], n: usize, allowed: u32) -> ([f64; 5], DMatrix<f64>, Vec<f64>) {
    let mut scale: Vec<f64> = curve.iter().map(|p| p.adev * p.adev).collect();
    let mut fit = nnls(curve, n, &scale, allowed);
    for _ in 0..REWEIGHT_ROUNDS {
        let fitted: Vec<f64> = curve.iter().map(|p| avar_of(&fit.coef, p.tau_s)).collect();
        if fitted.iter().any(|v| v.is_nan() || *v <= 0.0) {
            break;
        }
        scale = fitted;
        fit = nnls(curve, n, &scale, allowed);
    }
    (fit.coef, fit.cov, scale)
}

/// One constrained least-squares fit.
struct Nnls {
    /// Weighted chi-square (infinite when no subset could be fitted).
    chi2: f64,
    /// Squared coefficients of Q, N, B, K, R (0 for a term left out).
    coef: [f64; 5],
    /// Their covariance, scaled by the reduced chi-square when above 1.
    cov: DMatrix<f64>,
}

/// The exact non-negative weighted least-squares fit of the squared coefficients of the
/// terms in `allowed` (bit k for term k), each point weighted by `sqrt(edf / 2) / scale`
/// (`scale`: the point's Allan variance as observed or as fitted).
fn nnls(curve: &[AdevPoint], n: usize, scale: &[f64], allowed: u32) -> Nnls {
    let rows = curve.len();
    // The weighted design of all five terms and the weighted data.
    let mut x_all = DMatrix::zeros(rows, 5);
    let mut y = DVector::zeros(rows);
    for (r, p) in curve.iter().enumerate() {
        let avar = p.adev * p.adev;
        let w = (edf_white(n, p.m) / 2.0).sqrt() / scale[r].max(1e-300);
        for k in 0..5 {
            x_all[(r, k)] = w * FACTORS[k] * p.tau_s.powi(POWERS[k]);
        }
        y[r] = w * avar;
    }
    let mut best = Nnls {
        chi2: f64::INFINITY,
        coef: [0.0; 5],
        cov: DMatrix::zeros(5, 5),
    };
    for set in (1u32..32).filter(|set| set & !allowed == 0) {
        let idx: Vec<usize> = (0..5).filter(|&k| set & (1 << k) != 0).collect();
        let x = x_all.select_columns(&idx);
        let Some(inv) = (x.transpose() * &x).try_inverse() else {
            continue;
        };
        let a = &inv * x.transpose() * &y;
        if a.iter().any(|&v| v < 0.0 || !v.is_finite()) {
            continue;
        }
        let chi2 = (&y - &x * &a).norm_squared();
        if chi2 >= best.chi2 {
            continue;
        }
        // The edf weights are only right for white noise and the dense curve's points are
        // correlated: scale the covariance by the reduced chi-square of the fit (at least
        // 1), so that the uncertainty follows the scatter actually seen.
        let dof = rows.saturating_sub(idx.len()).max(1) as f64;
        let chi2_red = (chi2 / dof).max(1.0);
        best.chi2 = chi2;
        best.coef = [0.0; 5];
        best.cov = DMatrix::zeros(5, 5);
        for (c, &k) in idx.iter().enumerate() {
            best.coef[k] = a[c];
            for (d, &l) in idx.iter().enumerate() {
                best.cov[(k, l)] = inv[(c, d)] * chi2_red;
            }
        }
    }
    best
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
