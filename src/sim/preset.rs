//! Gyro grades from docs/estimation.md section 2, as simulator presets.

use crate::noise::GyroNoise;

/// A named gyro grade.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Preset {
    /// No noise at all (quantisation only).
    Ideal,
    /// InvenSense MPU-6000: ARW 0.30 deg/sqrt(h), BI 4.6 deg/h; RRW 10 deg/h/sqrt(h) assumed.
    Mpu6000,
    /// Sensonor STIM300: ARW 0.15 deg/sqrt(h), BI 0.5 deg/h; RRW 0.3 deg/h/sqrt(h) assumed.
    Stim300,
    /// ADIS16448: 0.0135 deg/s/sqrt(Hz) = 0.81 deg/sqrt(h), BI 14.5 deg/h; RRW 5 assumed.
    Adis16448,
    /// gnss-ins-sim low grade: ARW 0.75 deg/sqrt(h), BI 10 deg/h, no RRW.
    Low,
    /// gnss-ins-sim mid grade: ARW 0.25 deg/sqrt(h), BI 3.5 deg/h, no RRW.
    Mid,
    /// gnss-ins-sim high grade: ARW 0.002 deg/sqrt(h), BI 0.1 deg/h, no RRW.
    High,
    /// Single gyros of array papers: ARW 6 deg/sqrt(h), BI 60 deg/h; RRW 60 assumed.
    Array,
    /// The paper's gyros: white noise scaled so that the per-sample standard deviation is
    /// 22.1 deg/h at the simulated sample rate (the paper's "drift").
    Paper,
}

/// The record length whose `allan --model` rule places the presets' Gauss-Markov terms, s
/// (an hour).
pub const PRESET_RECORD_S: f64 = 3600.0;

/// The paper's per-gyro drift (standard deviation of a static output), deg/h.
pub const PAPER_DRIFT_DPH: f64 = 22.1;

impl Preset {
    /// The noise of one gyro of this grade at sample rate `rate_hz`, with the correlation
    /// time at which the filters model its bias instability (`allan --model`'s rule for an
    /// hour's record, [`PRESET_RECORD_S`]; none without B).
    pub fn noise(self, rate_hz: f64) -> GyroNoise {
        let g = |arw_dpsh: f64, bias_instability_dph: f64, rrw_dphsh: f64| GyroNoise {
            arw_dpsh,
            bias_instability_dph,
            rrw_dphsh,
            bias_instability_tau_s: crate::noise::model::gm_tau_rule_s(
                arw_dpsh / 60.0,
                bias_instability_dph / 3600.0,
                rrw_dphsh / 216_000.0,
                1.0 / rate_hz,
                PRESET_RECORD_S / crate::noise::allan::READOFF_MIN_CLUSTERS,
            ),
            ..GyroNoise::default()
        };
        match self {
            Preset::Ideal => g(0.0, 0.0, 0.0),
            Preset::Mpu6000 => g(0.30, 4.6, 10.0),
            Preset::Stim300 => g(0.15, 0.5, 0.3),
            Preset::Adis16448 => g(0.0135 * 60.0, 14.5, 5.0),
            Preset::Low => g(0.75, 10.0, 0.0),
            Preset::Mid => g(0.25, 3.5, 0.0),
            Preset::High => g(0.002, 0.1, 0.0),
            Preset::Array => g(6.0, 60.0, 60.0),
            // sigma_dph = N_dpsh / sqrt(T_h)  =>  N = sigma * sqrt(T / 3600 s).
            Preset::Paper => g(PAPER_DRIFT_DPH * (1.0 / rate_hz / 3600.0).sqrt(), 0.0, 0.0),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The presets' Gauss-Markov correlation times: the rule worked by hand for the
    /// MPU-6000 (N 0.005 deg/sqrt(s), floor 0.664 B = 8.48e-4 deg/s, K 4.63e-5
    /// deg/s/sqrt(s)): tau_1 = 34.7 s, tau_2 = 1006 s held to 360 s, so
    /// sqrt(34.7 x 360) / 1.8926 = 59.1 s; none where there is no B.
    #[test]
    fn presets_place_their_bias_instability_term() {
        let tau = |p: Preset| p.noise(1000.0).bias_instability_tau_s;
        let mpu = tau(Preset::Mpu6000).unwrap();
        assert!((mpu - 59.08).abs() < 0.01, "{mpu}");
        // STIM300's floor reaches the hour's end: tau_1 and tau_2 both 360 s.
        let stim = tau(Preset::Stim300).unwrap();
        assert!((stim - 360.0 / 1.8926).abs() < 1e-9, "{stim}");
        assert_eq!(tau(Preset::Ideal), None);
        assert_eq!(tau(Preset::Paper), None);
    }
}
