//! eval's temperature row: the fused rate over a chamber ramp at rest, as the bridge gives it
//! without a temperature model and with the one `calibrate --temperature` fits.
//!
//! Each trial draws every gyro's temperature coefficients from the MPU-6000's datasheet
//! envelope ([`preset_thermal`]), records a calibration ramp on a noise seed of its own, fits
//! each gyro there with [`thermal_fit`] (as `calibrate --temperature` does, 10 s blocks,
//! reference [`DEFAULT_T_REF_C`]), then simulates the evaluation ramp and runs the estimators
//! on it three ways: uncompensated, compensated with the fitted coefficients (what a user
//! gets), and with the true ones (the floor). Compensation is the bridge's own
//! ([`Thermal::compensate`] with the temperature as the board reports it).

use super::{EvalError, Record, Scenario, error_metrics, run, simulate_thermal};
use crate::board::Thermal;
use crate::board::thermal::DEFAULT_T_REF_C;
use crate::calibrate::thermal_fit;
use crate::estimate::Tuning;
use crate::noise::NoiseModel;
use crate::sim::Profile;
use crate::sim::preset::Preset;
use crate::sim::thermal::{TemperatureProfile, preset_thermal};
use serde::Serialize;

/// Sample rate of the temperature row, Hz (a chamber ramp is slow).
pub const THERMAL_RATE_HZ: f64 = 100.0;
/// The chamber ramp: 5 to 45 deg C over 40 minutes.
pub const THERMAL_RAMP: TemperatureProfile = TemperatureProfile::Ramp {
    from_c: 5.0,
    to_c: 45.0,
    minutes: 40.0,
};
/// Block length of the fit, s (`calibrate --block`'s default).
pub const THERMAL_BLOCK_S: f64 = 10.0;
/// The estimators of the row: the plain mean and `run`'s default.
pub const THERMAL_ESTIMATORS: [&str; 2] = ["mean", "adaptive"];

/// The temperature scenario: [`THERMAL_RAMP`] at rest at [`THERMAL_RATE_HZ`], the gyros'
/// noise of `noise` (the same ARW; drift terms as given).
pub fn thermal_scenario(noise: &NoiseModel, true_rho: f64) -> Scenario {
    let gyros = noise.gyros.len();
    let TemperatureProfile::Ramp {
        from_c,
        to_c,
        minutes,
    } = THERMAL_RAMP
    else {
        unreachable!("THERMAL_RAMP is a ramp")
    };
    Scenario {
        name: "thermal".into(),
        description: format!(
            "at rest in a chamber ramping {from_c} to {to_c} degC over {minutes} min at \
             {THERMAL_RATE_HZ} Hz, N = {gyros}, the other scenarios' gyros (the same ARW); each \
             gyro's bias and scale factor move with temperature within the MPU-6000 datasheet's \
             envelope"
        ),
        gyros,
        rate_hz: THERMAL_RATE_HZ,
        seconds: 60.0 * minutes,
        warmup_s: 5.0,
        true_rho,
        is_static: true,
        profile: Profile::Static(0.0),
        noise: noise.clone(),
        jerk_psd_true: None,
    }
}

/// One estimator over the ramp, rms error after the warm-up averaged over the trials, deg/h.
#[derive(Debug, Clone, Serialize)]
pub struct ThermalRow {
    /// Estimator.
    pub estimator: String,
    /// No temperature model in the board file, deg/h.
    pub rms_uncompensated_dph: f64,
    /// The coefficients fitted on the calibration ramp, deg/h.
    pub rms_compensated_dph: f64,
    /// The true coefficients (the best compensation can do), deg/h.
    pub rms_true_coefficients_dph: f64,
    /// `rms_compensated_dph / rms_uncompensated_dph`.
    pub ratio: f64,
}

/// The temperature row.
#[derive(Debug, Clone, Serialize)]
pub struct ThermalResult {
    /// The scenario.
    pub scenario: Scenario,
    /// The ramp as `sim --temperature` writes it.
    pub temperature: String,
    /// Trials (seeds 1 ..= trials).
    pub trials: u64,
    /// One row per estimator of [`THERMAL_ESTIMATORS`].
    pub rows: Vec<ThermalRow>,
    /// Rms over the trials and gyros of the true temperature bias at the ramp's ends, deg/h
    /// (the size of what is compensated).
    pub rms_true_bias_at_ends_dph: f64,
    /// Fitted bias slopes whose 95 % interval holds the truth, of `coefficients_fitted`.
    pub bias_slopes_covered: usize,
    /// Fitted bias slopes (trials x gyros).
    pub coefficients_fitted: usize,
}

/// Runs the temperature row over `trials` seeds with `run`'s default tuning `base`.
pub fn evaluate_thermal(
    sc: &Scenario,
    trials: u64,
    base: &Tuning,
    progress: &(dyn Fn(&str) + Sync),
) -> Result<ThermalResult, EvalError> {
    let noise = sc.assumed_noise();
    let n = sc.gyros;
    type Trial = (Vec<[f64; 3]>, usize, f64);
    let one = |seed: u64| -> Result<Trial, EvalError> {
        progress(&format!("thermal: trial {seed}"));
        let truth: Vec<Thermal> = (0..n)
            .map(|i| preset_thermal(Preset::Mpu6000, i, seed))
            .collect();
        let chamber = Some((&THERMAL_RAMP, truth.as_slice()));
        // The calibration ramp: a noise seed of its own.
        let cal = simulate_thermal(sc, seed + 1_000_000, true, None, chamber);
        let mut fitted = Vec::with_capacity(n);
        let mut covered = 0;
        for (i, t) in truth.iter().enumerate() {
            let samples: Vec<(f64, f64, f64, f64, usize)> = (0..cal.truth_dps.len())
                .map(|k| {
                    (
                        k as f64 * cal.dt_s,
                        cal.temperature_c[k],
                        cal.channels[i][k],
                        0.0,
                        0,
                    )
                })
                .collect();
            let f = thermal_fit::fit(
                &thermal_fit::blocks(&samples, THERMAL_BLOCK_S),
                DEFAULT_T_REF_C,
            )
            .map_err(|e| format!("thermal: gyro {i}: {e}"))?;
            covered += usize::from(f.bias_dph_per_c.covers(t.bias_dph_per_c));
            fitted.push(f.model());
        }
        let rec = simulate_thermal(sc, seed, true, None, chamber);
        let compensated = |models: &[Thermal]| Record {
            dt_s: rec.dt_s,
            truth_dps: rec.truth_dps.clone(),
            channels: rec
                .channels
                .iter()
                .zip(models)
                .map(|(ch, m)| {
                    ch.iter()
                        .zip(&rec.temperature_c)
                        .map(|(&y, &t)| m.compensate(y, t))
                        .collect()
                })
                .collect(),
            temperature_c: rec.temperature_c.clone(),
        };
        let with_fit = compensated(&fitted);
        let with_truth = compensated(&truth);
        let mut rms = Vec::new();
        for name in THERMAL_ESTIMATORS {
            let mut r = [0.0; 3];
            for (slot, record) in r.iter_mut().zip([&rec, &with_fit, &with_truth]) {
                let out = run(name, &noise, base, record)?;
                *slot = error_metrics(&out, record, sc.warmup_s, true).rms_error_dph;
            }
            rms.push(r);
        }
        let ends: f64 = truth
            .iter()
            .map(|t| {
                let a = t.bias_dps(THERMAL_RAMP.temperature_c(0.0)) * 3600.0;
                let b = t.bias_dps(THERMAL_RAMP.temperature_c(sc.seconds)) * 3600.0;
                a * a + b * b
            })
            .sum();
        Ok((rms, covered, ends))
    };
    use rayon::prelude::*;
    let done: Vec<Trial> = (1..=trials)
        .into_par_iter()
        .map(one)
        .collect::<Result<_, _>>()?;
    let t = done.len() as f64;
    let rows = THERMAL_ESTIMATORS
        .iter()
        .enumerate()
        .map(|(e, name)| {
            let avg = |j: usize| done.iter().map(|d| d.0[e][j]).sum::<f64>() / t;
            ThermalRow {
                estimator: (*name).into(),
                rms_uncompensated_dph: avg(0),
                rms_compensated_dph: avg(1),
                rms_true_coefficients_dph: avg(2),
                ratio: avg(1) / avg(0),
            }
        })
        .collect();
    Ok(ThermalResult {
        scenario: sc.clone(),
        temperature: THERMAL_RAMP.to_string(),
        trials,
        rows,
        rms_true_bias_at_ends_dph: (done.iter().map(|d| d.2).sum::<f64>() / (2.0 * t * n as f64))
            .sqrt(),
        bias_slopes_covered: done.iter().map(|d| d.1).sum(),
        coefficients_fitted: done.len() * n,
    })
}
