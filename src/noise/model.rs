//! The noise-model file: one format that `allan --model` writes and `run`, `eval` and `sim`
//! read. TOML, units in the key names:
//!
//! ```toml
//! rate_hz = 1000.0               # optional: the sample rate the model was measured at
//!
//! [[gyro]]
//! name = "g0"                    # optional
//! arw_dpsh = 0.30                # angle random walk N, deg/sqrt(h)
//! bias_instability_dph = 4.6     # bias instability B, deg/h
//! rrw_dphsh = 10.0               # rate random walk K, deg/h/sqrt(h)
//!
//! # one [[gyro]] table per gyro, then the correlations (N x N, unit diagonal; optional,
//! # identity when missing)
//! white_correlation = [[1.0, 0.2, 0.2], [0.2, 1.0, 0.2], [0.2, 0.2, 1.0]]
//! drift_correlation = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
//! ```
//!
//! (In TOML the two matrices must come before the first `[[gyro]]` table, or they would
//! belong to it; [`NoiseModelFile::to_toml`] writes them there.)

use serde::{Deserialize, Serialize};
use std::path::Path;

/// One gyro's IEEE 952 parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GyroParams {
    /// Name, optional.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// Angle random walk N, deg/sqrt(h).
    pub arw_dpsh: f64,
    /// Bias instability B, deg/h.
    pub bias_instability_dph: f64,
    /// Rate random walk K, deg/h/sqrt(h).
    pub rrw_dphsh: f64,
}

/// The noise model of an array.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseModelFile {
    /// Sample rate the model was measured at, Hz (informational).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rate_hz: Option<f64>,
    /// Correlation of the white noises (N x N).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub white_correlation: Option<Vec<Vec<f64>>>,
    /// Correlation of the drifts (N x N).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub drift_correlation: Option<Vec<Vec<f64>>>,
    /// One entry per gyro.
    pub gyro: Vec<GyroParams>,
}

fn line_of(text: &str, at: usize) -> usize {
    text[..at.min(text.len())].matches('\n').count() + 1
}

impl NoiseModelFile {
    /// Number of gyros.
    pub fn n(&self) -> usize {
        self.gyro.len()
    }

    /// A correlation matrix, identity when absent.
    fn corr(m: &Option<Vec<Vec<f64>>>, n: usize) -> Vec<Vec<f64>> {
        m.clone().unwrap_or_else(|| {
            (0..n)
                .map(|i| (0..n).map(|j| f64::from(u8::from(i == j))).collect())
                .collect()
        })
    }

    /// White-noise correlation (identity when the file has none).
    pub fn white(&self) -> Vec<Vec<f64>> {
        Self::corr(&self.white_correlation, self.n())
    }

    /// Drift correlation (identity when the file has none).
    pub fn drift(&self) -> Vec<Vec<f64>> {
        Self::corr(&self.drift_correlation, self.n())
    }

    /// Parses and checks; errors read `PATH:LINE: key `K`: what`.
    pub fn parse(path: &Path, text: &str) -> Result<NoiseModelFile, super::NoiseError> {
        let f: NoiseModelFile = toml::from_str(text).map_err(|e| {
            let at = e.span().map_or(0, |s| s.start);
            let msg = e.message().trim().to_string();
            let key = msg
                .strip_prefix("unknown field `")
                .and_then(|r| r.split('`').next())
                .map(|k| format!("key `{k}`: "))
                .unwrap_or_default();
            format!("{}:{}: {key}{msg}", path.display(), line_of(text, at))
        })?;
        let n = f.n();
        let place = |key: &str| {
            let line = text.find(key).map_or(1, |at| line_of(text, at));
            format!("{}:{line}: key `{key}`", path.display())
        };
        if n == 0 {
            return Err(format!("{}: no [[gyro]] tables", path.display()).into());
        }
        for g in &f.gyro {
            for (k, v) in [
                ("arw_dpsh", g.arw_dpsh),
                ("bias_instability_dph", g.bias_instability_dph),
                ("rrw_dphsh", g.rrw_dphsh),
            ] {
                if !(v.is_finite() && v >= 0.0) {
                    return Err(format!("{}: {v} is not a non-negative number", place(k)).into());
                }
            }
        }
        for (key, m) in [
            ("white_correlation", &f.white_correlation),
            ("drift_correlation", &f.drift_correlation),
        ] {
            let Some(m) = m else { continue };
            if m.len() != n || m.iter().any(|r| r.len() != n) {
                return Err(format!("{}: not {n} x {n} (one row per [[gyro]])", place(key)).into());
            }
            for (i, row) in m.iter().enumerate() {
                if (row[i] - 1.0).abs() > 1e-9 {
                    return Err(format!(
                        "{}: diagonal entry {i} is {} (must be 1)",
                        place(key),
                        row[i]
                    )
                    .into());
                }
                for (j, v) in row.iter().enumerate() {
                    if (v - m[j][i]).abs() > 1e-9 || v.abs() > 1.0 {
                        return Err(format!(
                            "{}: entry ({i}, {j}) is not a symmetric correlation",
                            place(key)
                        )
                        .into());
                    }
                }
            }
        }
        Ok(f)
    }

    /// Reads a model file.
    pub fn load(path: &Path) -> Result<NoiseModelFile, super::NoiseError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
        Self::parse(path, &text)
    }

    /// The file's text (matrices before the first `[[gyro]]`).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> NoiseModelFile {
        NoiseModelFile {
            rate_hz: Some(1000.0),
            white_correlation: Some(vec![vec![1.0, 0.3], vec![0.3, 1.0]]),
            drift_correlation: None,
            gyro: vec![
                GyroParams {
                    name: Some("a".into()),
                    arw_dpsh: 0.3,
                    bias_instability_dph: 4.6,
                    rrw_dphsh: 10.0,
                },
                GyroParams {
                    name: None,
                    arw_dpsh: 0.35,
                    bias_instability_dph: 5.0,
                    rrw_dphsh: 12.0,
                },
            ],
        }
    }

    #[test]
    fn round_trips_through_its_text() {
        let m = sample();
        let text = m.to_toml();
        let back = NoiseModelFile::parse(Path::new("m.toml"), &text).unwrap();
        assert_eq!(back, m, "{text}");
        assert_eq!(back.drift()[0][1], 0.0);
    }

    #[test]
    fn errors_name_line_and_key() {
        let text = sample()
            .to_toml()
            .replace("rrw_dphsh = 10.0", "rrw_dphs = 10.0");
        let e = NoiseModelFile::parse(Path::new("m.toml"), &text).unwrap_err();
        assert!(e.contains("m.toml:") && e.contains("key `rrw_dphs`"), "{e}");
        let bad = sample().to_toml().replace("0.3]", "0.4]");
        let e = NoiseModelFile::parse(Path::new("m.toml"), &bad).unwrap_err();
        assert!(
            e.contains("white_correlation") && e.contains("symmetric"),
            "{e}"
        );
    }
}
