//! From a rate record to the noise model: Allan deviation with confidence bounds, the IEEE
//! 952 fit with uncertainties, the classic read-offs, and the gyros' correlations from the
//! Allan covariance.

use super::allan::{self, AdevPoint};
use super::csv::RateRecord;
use super::fit::{self, Fit};
use super::model::{GyroParams, NoiseModelFile};
use serde::Serialize;

/// One point of a curve, deg/s, with its 95 % confidence bounds.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct CurvePoint {
    /// Averaging time, s.
    pub tau_s: f64,
    /// Overlapping Allan deviation, deg/s.
    pub adev_dps: f64,
    /// Lower 95 % bound, deg/s.
    pub adev_lo_dps: f64,
    /// Upper 95 % bound, deg/s.
    pub adev_hi_dps: f64,
}

/// Everything about one gyro.
#[derive(Debug, Clone, Serialize)]
pub struct GyroAnalysis {
    /// Channel name.
    pub name: String,
    /// The weighted fit in base units.
    pub fit: Fit,
    /// Classic read-off N at 1 s, deg/sqrt(h).
    pub readoff_arw_dpsh: Option<f64>,
    /// Classic read-off B = min ADEV / 0.664, deg/h.
    pub readoff_bias_instability_dph: Option<f64>,
    /// Classic read-off K at 3 s, deg/h/sqrt(h).
    pub readoff_rrw_dphsh: Option<f64>,
    /// The dense curve.
    pub curve: Vec<CurvePoint>,
}

/// The whole array.
#[derive(Debug, Clone, Serialize)]
pub struct Analysis {
    /// Sample rate, Hz.
    pub rate_hz: f64,
    /// Samples per channel.
    pub samples: usize,
    /// Per gyro.
    pub gyros: Vec<GyroAnalysis>,
    /// Correlation of the white noise (cross Allan variance at the shortest tau).
    pub white_correlation: Vec<Vec<f64>>,
    /// Correlation of the drift (cross Allan variance at the longest tau with at least 16
    /// clusters).
    pub drift_correlation: Vec<Vec<f64>>,
    /// Tau at which the drift correlation was read, s.
    pub drift_correlation_tau_s: f64,
}

/// Analyses `rec` (dense curve: 20 cluster sizes per decade).
pub fn analyse(rec: &RateRecord) -> Analysis {
    let n = rec.channels[0].len();
    let sizes = allan::dense_sizes(n, 20);
    let gyros = rec
        .channels
        .iter()
        .zip(&rec.names)
        .map(|(y, name)| {
            let pts: Vec<AdevPoint> = allan::oadev_at_sizes(y, rec.dt_s, &sizes);
            let dph: Vec<AdevPoint> = pts
                .iter()
                .map(|p| AdevPoint {
                    adev: p.adev * 3600.0,
                    ..*p
                })
                .collect();
            let (a, b, k) = allan::readoffs_dph(&dph);
            GyroAnalysis {
                name: name.clone(),
                fit: fit::fit(&pts, n),
                readoff_arw_dpsh: a,
                readoff_bias_instability_dph: b,
                readoff_rrw_dphsh: k,
                curve: pts
                    .iter()
                    .map(|p| {
                        let (lo, hi) = allan::ci95(p, n);
                        CurvePoint {
                            tau_s: p.tau_s,
                            adev_dps: p.adev,
                            adev_lo_dps: lo,
                            adev_hi_dps: hi,
                        }
                    })
                    .collect(),
            }
        })
        .collect();
    let m_drift = allan::octave_sizes(n)
        .into_iter()
        .filter(|m| n / m >= 16)
        .max()
        .unwrap_or(1);
    let corr_at = |m: usize| {
        let c = rec.channels.len();
        let avar: Vec<f64> = rec
            .channels
            .iter()
            .map(|y| {
                allan::oadev_at_sizes(y, rec.dt_s, &[m])
                    .first()
                    .map_or(0.0, |p| p.adev * p.adev)
            })
            .collect();
        let mut out = vec![vec![0.0; c]; c];
        for i in 0..c {
            out[i][i] = 1.0;
            for j in i + 1..c {
                let x = allan::cross_avar(&rec.channels[i], &rec.channels[j], rec.dt_s, &[m]);
                let r = x.first().map_or(0.0, |v| v.1) / (avar[i] * avar[j]).sqrt().max(1e-300);
                out[i][j] = r.clamp(-1.0, 1.0);
                out[j][i] = out[i][j];
            }
        }
        out
    };
    Analysis {
        rate_hz: 1.0 / rec.dt_s,
        samples: n,
        gyros,
        white_correlation: corr_at(1),
        drift_correlation: corr_at(m_drift),
        drift_correlation_tau_s: m_drift as f64 * rec.dt_s,
    }
}

impl Analysis {
    /// The noise-model file this analysis gives (fitted N, B, K; both correlations).
    pub fn model(&self) -> NoiseModelFile {
        NoiseModelFile {
            rate_hz: Some(self.rate_hz),
            white_correlation: Some(self.white_correlation.clone()),
            drift_correlation: Some(self.drift_correlation.clone()),
            gyro: self
                .gyros
                .iter()
                .map(|g| GyroParams {
                    name: Some(g.name.clone()),
                    arw_dpsh: g.fit.n_dpss.value * 60.0,
                    bias_instability_dph: g.fit.b_dps.value * 3600.0,
                    rrw_dphsh: g.fit.k_dpss.value * 216_000.0,
                })
                .collect(),
        }
    }
}
