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
//! bias_instability_tau_s = 42.0  # optional: the filters' Gauss-Markov model of B, s
//!
//! # one [[gyro]] table per gyro, then the correlations (N x N, unit diagonal; optional,
//! # identity when missing)
//! white_correlation = [[1.0, 0.2, 0.2], [0.2, 1.0, 0.2], [0.2, 0.2, 1.0]]
//! drift_correlation = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
//! ```
//!
//! (In TOML the two matrices must come before the first `[[gyro]]` table, or they would
//! belong to it; [`NoiseModel::to_toml`] writes them there.) A `turn_on_bias_dps` (deg/s,
//! a constant bias the simulator adds) may follow a gyro's parameters.

use crate::input::{key_at, line_of};
use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// One gyro's noise: the IEEE 952 parameters (and a constant turn-on bias, which the
/// simulator adds and files leave out when zero).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct GyroNoise {
    /// Name, optional.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// Angle random walk N, deg/sqrt(h).
    pub arw_dpsh: f64,
    /// Bias instability B, deg/h (flicker floor of the Allan deviation is 0.664 B).
    pub bias_instability_dph: f64,
    /// Rate random walk K, deg/h/sqrt(h).
    pub rrw_dphsh: f64,
    /// Constant turn-on bias, deg/s.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub turn_on_bias_dps: f64,
    /// Correlation time of the first-order Gauss-Markov term with which the joint filters
    /// (`optimal`, `adaptive`) model the bias instability, s: a drift state per gyro with
    /// `b' = -b / tau + w`, its stationary sigma `estimate::gm_sigma_dps` of B (docs/estimation.md
    /// section 2). `None`: the filters leave B out (white noise and RRW only). `allan
    /// --model` writes it; the simulator makes B as flicker whatever it says.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bias_instability_tau_s: Option<f64>,
}

/// The correlation time, s, at which the one Gauss-Markov term of a bias instability is
/// placed (docs/estimation.md section 2): its Allan deviation peaks
/// ([`crate::stats::GM_ADEV_PEAK_TAU_RATIO`] `Tc`) in the middle, in log scale, of the flat
/// region, `sqrt(tau_1 tau_2)`, from where the white noise falls to the floor,
/// `tau_1 = (N / 0.664 B)^2`, to where the rate random walk rises above it,
/// `tau_2 = 3 (0.664 B / K)^2`, both held to `[first_s, last_s]` (the taus a record shows:
/// without K the floor reaches its end). N in deg/sqrt(s), B in deg/s, K in deg/s/sqrt(s);
/// `None` without B.
pub fn gm_tau_rule_s(
    n_dpss: f64,
    b_dps: f64,
    k_dpss: f64,
    first_s: f64,
    last_s: f64,
) -> Option<f64> {
    if b_dps.is_nan() || b_dps <= 0.0 {
        return None;
    }
    let last_s = last_s.max(first_s);
    let floor = 0.664 * b_dps;
    let tau_2 = if k_dpss > 0.0 {
        3.0 * (floor / k_dpss).powi(2)
    } else {
        f64::INFINITY
    }
    .clamp(first_s, last_s);
    let tau_1 = (n_dpss / floor).powi(2).clamp(first_s, tau_2);
    Some((tau_1 * tau_2).sqrt() / crate::stats::GM_ADEV_PEAK_TAU_RATIO)
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

/// The noise model of an array: what `allan --model` writes, what the estimators assume,
/// what the simulator and the bootstrap generate ([`super::process::NoiseState`]).
/// Serialised as the file above (correlations as rows, identity when absent).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "ModelFile", into = "ModelFile")]
pub struct NoiseModel {
    /// Sample rate the model was measured at, Hz (informational).
    pub rate_hz: Option<f64>,
    /// One entry per gyro.
    pub gyros: Vec<GyroNoise>,
    /// Correlation of the white noises (N x N, unit diagonal).
    pub white_correlation: DMatrix<f64>,
    /// Correlation of the drift processes (N x N, unit diagonal).
    pub drift_correlation: DMatrix<f64>,
    /// Correlation times of the Gauss-Markov terms that make the bias instability in a
    /// simulation, s (not in the file: [`super::process::DEFAULT_GM_TAU_S`]).
    pub gm_tau_s: Vec<f64>,
}

/// The file's shape.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ModelFile {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    rate_hz: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    white_correlation: Option<Vec<Vec<f64>>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    drift_correlation: Option<Vec<Vec<f64>>>,
    gyro: Vec<GyroNoise>,
}

/// How far below zero a correlation matrix's smallest eigenvalue may be (rounding in a
/// file's decimals) and still be taken as positive semidefinite.
pub const PSD_TOLERANCE: f64 = 1e-9;

/// The smallest eigenvalue of a symmetric matrix (`-inf` if it has a non-finite entry).
pub fn smallest_eigenvalue(m: &DMatrix<f64>) -> f64 {
    if m.iter().any(|v| !v.is_finite()) {
        return f64::NEG_INFINITY;
    }
    m.clone()
        .symmetric_eigen()
        .eigenvalues
        .iter()
        .fold(f64::INFINITY, |a, &b| a.min(b))
}

/// An equicorrelation matrix: 1 on the diagonal, `rho` elsewhere.
pub fn equicorrelation(n: usize, rho: f64) -> DMatrix<f64> {
    DMatrix::from_fn(n, n, |i, j| if i == j { 1.0 } else { rho })
}

fn rows(m: &DMatrix<f64>) -> Vec<Vec<f64>> {
    (0..m.nrows())
        .map(|i| (0..m.ncols()).map(|j| m[(i, j)]).collect())
        .collect()
}

impl From<NoiseModel> for ModelFile {
    fn from(m: NoiseModel) -> ModelFile {
        ModelFile {
            rate_hz: m.rate_hz,
            white_correlation: Some(rows(&m.white_correlation)),
            drift_correlation: Some(rows(&m.drift_correlation)),
            gyro: m.gyros,
        }
    }
}

impl TryFrom<ModelFile> for NoiseModel {
    type Error = super::NoiseError;
    fn try_from(f: ModelFile) -> Result<NoiseModel, super::NoiseError> {
        let n = f.gyro.len();
        let mat = |key: &str, m: Option<Vec<Vec<f64>>>| match m {
            None => Ok(DMatrix::identity(n, n)),
            Some(m) if m.len() != n || m.iter().any(|r| r.len() != n) => Err(super::NoiseError(
                format!("{key}: not {n} x {n} (one row per [[gyro]])"),
            )),
            Some(m) => Ok(DMatrix::from_fn(n, n, |i, j| m[i][j])),
        };
        Ok(NoiseModel {
            rate_hz: f.rate_hz,
            white_correlation: mat("white_correlation", f.white_correlation)?,
            drift_correlation: mat("drift_correlation", f.drift_correlation)?,
            gyros: f.gyro,
            gm_tau_s: super::process::DEFAULT_GM_TAU_S.to_vec(),
        })
    }
}

impl NoiseModel {
    /// The same noise for every gyro, independent gyros.
    pub fn uniform(n: usize, g: GyroNoise) -> NoiseModel {
        NoiseModel {
            rate_hz: None,
            gyros: vec![g; n],
            white_correlation: DMatrix::identity(n, n),
            drift_correlation: DMatrix::identity(n, n),
            gm_tau_s: super::process::DEFAULT_GM_TAU_S.to_vec(),
        }
    }

    /// Number of gyros.
    pub fn n(&self) -> usize {
        self.gyros.len()
    }

    /// Parses and checks; errors read `PATH:LINE: key `K`: what`.
    pub fn parse(path: &Path, text: &str) -> Result<NoiseModel, super::NoiseError> {
        let f: ModelFile = toml::from_str(text).map_err(|e| {
            let at = e.span().map_or(0, |s| s.start);
            let msg = e.message().trim().to_string();
            let key = msg
                .strip_prefix("unknown field `")
                .and_then(|r| r.split('`').next())
                .map(str::to_string)
                .or_else(|| key_at(text, at))
                .map(|k| format!("key `{k}`: "))
                .unwrap_or_default();
            format!("{}:{}: {key}{msg}", path.display(), line_of(text, at))
        })?;
        let n = f.gyro.len();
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
            if let Some(t) = g.bias_instability_tau_s
                && !(t.is_finite() && t > 0.0)
            {
                return Err(format!(
                    "{}: {t} is not a positive time",
                    place("bias_instability_tau_s")
                )
                .into());
            }
            if !g.turn_on_bias_dps.is_finite() {
                return Err(format!("{}: not a number", place("turn_on_bias_dps")).into());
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
            let least = smallest_eigenvalue(&DMatrix::from_fn(n, n, |i, j| m[i][j]));
            if least < -PSD_TOLERANCE {
                return Err(format!(
                    "{}: not positive semidefinite (smallest eigenvalue {least:.3e}): no gyros can have these correlations",
                    place(key)
                )
                .into());
            }
        }
        NoiseModel::try_from(f)
    }

    /// Reads a model file.
    pub fn load(path: &Path) -> Result<NoiseModel, super::NoiseError> {
        let text = crate::input::config_text(path)
            .map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
        Self::parse(path, &text)
    }

    /// The file's text (matrices before the first `[[gyro]]`).
    pub fn to_toml(&self) -> String {
        toml::to_string(&ModelFile::from(self.clone())).unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> NoiseModel {
        let mut m = NoiseModel::uniform(2, GyroNoise::default());
        m.rate_hz = Some(1000.0);
        m.white_correlation = equicorrelation(2, 0.3);
        m.gyros = vec![
            GyroNoise {
                name: Some("a".into()),
                arw_dpsh: 0.3,
                bias_instability_dph: 4.6,
                rrw_dphsh: 10.0,
                turn_on_bias_dps: 0.0,
                bias_instability_tau_s: Some(42.0),
            },
            GyroNoise {
                name: None,
                arw_dpsh: 0.35,
                bias_instability_dph: 5.0,
                rrw_dphsh: 12.0,
                turn_on_bias_dps: 0.0,
                bias_instability_tau_s: None,
            },
        ];
        m
    }

    #[test]
    fn a_value_of_the_wrong_type_names_its_key() {
        let text = "[[gyro]]\narw_dpsh = \"fast\"\nbias_instability_dph = 8.0\nrrw_dphsh = 30.0\n";
        let e = NoiseModel::parse(Path::new("m.toml"), text)
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("m.toml:2: key `arw_dpsh`"), "{e}");
    }

    #[test]
    fn a_correlation_no_gyros_can_have_is_refused_naming_its_key() {
        let text = "drift_correlation = [[1.0, -0.9, -0.9], [-0.9, 1.0, -0.9], [-0.9, -0.9, 1.0]]\n\n[[gyro]]\narw_dpsh = 0.3\nbias_instability_dph = 8.0\nrrw_dphsh = 30.0\n\n[[gyro]]\narw_dpsh = 0.3\nbias_instability_dph = 8.0\nrrw_dphsh = 30.0\n\n[[gyro]]\narw_dpsh = 0.3\nbias_instability_dph = 8.0\nrrw_dphsh = 30.0\n";
        let e = NoiseModel::parse(Path::new("m.toml"), text)
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("m.toml:1: key `drift_correlation`") && e.contains("semidefinite"),
            "{e}"
        );
        // Two gyros at -1 are a real (if extreme) array: accepted.
        let two = "drift_correlation = [[1.0, -1.0], [-1.0, 1.0]]\n\n[[gyro]]\narw_dpsh = 0.3\nbias_instability_dph = 8.0\nrrw_dphsh = 30.0\n\n[[gyro]]\narw_dpsh = 0.3\nbias_instability_dph = 8.0\nrrw_dphsh = 30.0\n";
        assert!(NoiseModel::parse(Path::new("m.toml"), two).is_ok());
    }

    #[test]
    fn round_trips_through_its_text() {
        let m = sample();
        let text = m.to_toml();
        let back = NoiseModel::parse(Path::new("m.toml"), &text).unwrap();
        assert_eq!(back, m, "{text}");
        assert_eq!(back.drift_correlation[(0, 1)], 0.0);
        // A file without the matrices: independent gyros.
        let bare = text
            .lines()
            .filter(|l| !l.contains("correlation"))
            .collect::<Vec<_>>()
            .join("\n");
        let back = NoiseModel::parse(Path::new("m.toml"), &bare).unwrap();
        assert_eq!(back.white_correlation, DMatrix::identity(2, 2));
    }

    #[test]
    fn errors_name_line_and_key() {
        let text = sample()
            .to_toml()
            .replace("rrw_dphsh = 10.0", "rrw_dphs = 10.0");
        let e = NoiseModel::parse(Path::new("m.toml"), &text).unwrap_err();
        assert!(e.contains("m.toml:") && e.contains("key `rrw_dphs`"), "{e}");
        let text = sample().to_toml().replace("= 42.0", "= -1.0");
        let e = NoiseModel::parse(Path::new("m.toml"), &text).unwrap_err();
        assert!(
            e.contains("key `bias_instability_tau_s`") && e.contains("positive"),
            "{e}"
        );
        let bad = sample().to_toml().replace("0.3]", "0.4]");
        let e = NoiseModel::parse(Path::new("m.toml"), &bad).unwrap_err();
        assert!(
            e.contains("white_correlation") && e.contains("symmetric"),
            "{e}"
        );
    }
}
