//! Seeded Monte-Carlo experiments: the simulator's noise model in-process, every
//! estimator, the metrics of docs/estimation.md section 5 under its names, and the bounds.
//!
//! Each scenario is simulated from the noise model of `noise::process` (quantised like a 24-bit,
//! 5 V ADC at 4.3759 mV/(deg/s)), the estimators assume that same model, and every metric
//! is computed against the simulated truth. Tunable knobs (the motion model's jerk PSD of
//! `optimal` and of the paper's smoother) are chosen on a separate tuning seed, never on the
//! evaluation seeds.

pub mod thermal;

message_error!(
    /// An experiment that cannot run (an estimator that cannot be built for the scenario).
    EvalError
);

use crate::board::Thermal;
use crate::estimate::{
    self, ArrayNoise, Estimator, OptimalConfig, Tuning, rts_smooth, wavelet::wavelet_mean,
};
use crate::noise::allan;
use crate::noise::{GyroNoise, NoiseModel, NoiseState, equicorrelation};
use crate::sim::Profile;
use crate::sim::preset::PAPER_DRIFT_DPH;
use crate::sim::thermal::TemperatureProfile;
use rand::SeedableRng;
use serde::Serialize;

/// Every estimator the evaluation runs (live ones first, then the offline ones).
pub const ESTIMATORS: [&str; 8] = [
    "mean",
    "blue",
    "paper-static",
    "paper-dynamic",
    "optimal",
    "adaptive",
    "rts",
    "wavelet",
];

/// The row of `optimal` under the default tuning (`Tuning::default().jerk_psd`), not tuned to
/// the scenario (error metrics only).
pub const DEFAULT_TUNED: &str = "optimal-default";

/// LSB of the simulated ADC in deg/s: 5 V / 2^24 at 4.3759 mV/(deg/s).
pub const LSB_DPS: f64 = 5.0 / 16_777_216.0 / 0.004_375_9;

/// One experiment.
#[derive(Debug, Clone, Serialize)]
pub struct Scenario {
    /// Name (`paper-static`, `sine`, `step`, `ramp`).
    pub name: String,
    /// What it is, in words.
    pub description: String,
    /// Number of gyros.
    pub gyros: usize,
    /// Sample rate, Hz.
    pub rate_hz: f64,
    /// Length of each trial, s.
    pub seconds: f64,
    /// Warm-up excluded from the error metrics, s.
    pub warmup_s: f64,
    /// True correlation of the gyros' white noise.
    pub true_rho: f64,
    /// Static: the true rate is constant (paper_drift_dph is the output's spread).
    pub is_static: bool,
    /// True rate profile.
    #[serde(skip)]
    pub profile: Profile,
    /// True noise model.
    #[serde(skip)]
    pub noise: NoiseModel,
    /// Jerk PSD of the true motion, (deg/s^3)^2/Hz, when it is the filters' own white-jerk
    /// model: `optimal` and `rts` then use it instead of a tuned value.
    pub jerk_psd_true: Option<f64>,
}

impl Scenario {
    /// The noise every estimator assumes: the true model (its bias instability as the
    /// Gauss-Markov terms of its `bias_instability_tau_s`, where it has them).
    pub fn assumed_noise(&self) -> ArrayNoise {
        let g = &self.noise.gyros;
        ArrayNoise::from_ieee952(
            &g.iter().map(|g| g.arw_dpsh).collect::<Vec<_>>(),
            &g.iter().map(|g| g.rrw_dphsh).collect::<Vec<_>>(),
            &self.noise.white_correlation,
            &self.noise.drift_correlation,
            self.rate_hz,
        )
        .with_bias_instability(
            &g.iter().map(|g| g.bias_instability_dph).collect::<Vec<_>>(),
            &g.iter()
                .map(|g| g.bias_instability_tau_s)
                .collect::<Vec<_>>(),
            &self.noise.drift_correlation,
        )
    }
}

/// The paper's gyros: white noise with a per-sample standard deviation of 22.1 deg/h at
/// `rate_hz` (ARW N = 22.1 deg/h x sqrt(T / 3600 s)), no drift process, true white-noise
/// correlation `true_rho` between the three gyros.
pub fn paper_noise(rate_hz: f64, true_rho: f64) -> NoiseModel {
    let g = GyroNoise {
        arw_dpsh: PAPER_DRIFT_DPH * (1.0 / rate_hz / 3600.0).sqrt(),
        ..GyroNoise::default()
    };
    let mut m = NoiseModel::uniform(3, g);
    m.white_correlation = equicorrelation(3, true_rho);
    m.gm_tau_s.clear();
    m
}

/// The scenarios: the paper's static run, its 120 Hz sinusoid (0.5 V at the scale
/// factor = 114.3 deg/s), rest then a 10 deg/s step, a 1 deg/s^2 ramp, rest - motion - rest
/// cycles, [`matched`] and the hour-long [`drift`] run.
/// With `model`, every scenario uses that noise model (and its gyro count) instead of the
/// paper's gyros.
pub fn scenarios(
    rate_hz: f64,
    seconds: f64,
    true_rho: f64,
    model: Option<&NoiseModel>,
) -> Vec<Scenario> {
    let noise = model
        .cloned()
        .unwrap_or_else(|| paper_noise(rate_hz, true_rho));
    let gyros = noise.gyros.len();
    let what = if model.is_some() {
        format!("N = {gyros}, noise from the model file")
    } else {
        format!(
            "N = 3, each gyro 22.1 deg/h white (per sample at {rate_hz} Hz), true rho {true_rho}"
        )
    };
    let amp = 0.5 / 0.004_375_9;
    let sc = |name: &str, description: String, profile: Profile, is_static: bool| Scenario {
        name: name.into(),
        description,
        gyros,
        rate_hz,
        seconds,
        warmup_s: (seconds * 0.1).min(5.0),
        true_rho,
        is_static,
        profile,
        noise: noise.clone(),
        jerk_psd_true: None,
    };
    vec![
        sc(
            "paper-static",
            format!("at rest, {what}"),
            Profile::Static(0.0),
            true,
        ),
        sc(
            "sine",
            format!(
                "the paper's dynamic signal: {amp:.1} deg/s (0.5 V at 4.3759 mV/(deg/s)) at 120 Hz, sampled at {rate_hz} Hz"
            ),
            Profile::Sine {
                amp_dps: amp,
                freq_hz: 120.0,
            },
            false,
        ),
        sc(
            "rest-step",
            "at rest for half the run, then a 10 deg/s step".into(),
            Profile::Steps {
                period_s: seconds / 2.0,
                rates_dps: vec![0.0, 10.0],
            },
            false,
        ),
        sc("ramp", "a 1 deg/s^2 ramp".into(), Profile::Ramp(1.0), false),
        sc(
            "cycle",
            format!(
                "rest - motion - rest cycles of {CYCLE_S} s: {CYCLE_REST_S} s at rest, then one and \
                 a half periods of a {CYCLE_AMP_DPS} deg/s, {CYCLE_FREQ_HZ} Hz sinusoid, then rest"
            ),
            cycle_profile(seconds),
            false,
        ),
        matched(rate_hz, seconds, &noise),
        drift(&noise, true_rho),
    ]
}

/// Length of one `cycle` period, s.
pub const CYCLE_S: f64 = 10.0;
/// Rest at the start of each cycle, s.
pub const CYCLE_REST_S: f64 = 5.0;
/// Amplitude of the cycle's motion, deg/s.
pub const CYCLE_AMP_DPS: f64 = 30.0;
/// Frequency of the cycle's motion, Hz (1.5 periods: 3 s of motion at 0.5 Hz).
pub const CYCLE_FREQ_HZ: f64 = 0.5;

/// The `cycle` scenario's true rate over `seconds`, as a table at 1 ms: each
/// [`CYCLE_S`] s, [`CYCLE_REST_S`] s at rest, then `CYCLE_AMP_DPS sin(2 pi CYCLE_FREQ_HZ t)`
/// for 1.5 periods (it ends at rest), then rest again.
pub fn cycle_profile(seconds: f64) -> Profile {
    let motion_s = 1.5 / CYCLE_FREQ_HZ;
    let steps = (seconds * 1000.0).round() as usize + 1;
    Profile::Table(
        (0..steps)
            .map(|k| {
                let t = k as f64 * 1e-3;
                let u = t % CYCLE_S - CYCLE_REST_S;
                let r = if (0.0..motion_s).contains(&u) {
                    CYCLE_AMP_DPS * (2.0 * std::f64::consts::PI * CYCLE_FREQ_HZ * u).sin()
                } else {
                    0.0
                };
                (t, r)
            })
            .collect(),
    )
}

/// Sample rate of the `drift` scenario, Hz.
pub const DRIFT_RATE_HZ: f64 = 100.0;
/// Length of the `drift` scenario, s.
pub const DRIFT_SECONDS: f64 = 3600.0;
/// RRW of each gyro in the `drift` scenario, deg/h/sqrt(h) (the MPU-6000 preset's).
pub const DRIFT_RRW_DPHSH: f64 = 10.0;

/// The long drift-dominated run: one hour at [`DRIFT_RATE_HZ`] at rest, each gyro the white
/// noise of `noise` rescaled to that rate (the same ARW) and an RRW of at least
/// [`DRIFT_RRW_DPHSH`], the drift correlation of `noise`; no bias instability and no turn-on
/// bias (the filters model white noise and RRW; the drift starts at zero). The
/// figure beside it is [`drift_bound_dph`].
pub fn drift(noise: &NoiseModel, true_rho: f64) -> Scenario {
    let mut noise = noise.clone();
    for g in &mut noise.gyros {
        g.bias_instability_dph = 0.0;
        g.turn_on_bias_dps = 0.0;
        g.rrw_dphsh = g.rrw_dphsh.max(DRIFT_RRW_DPHSH);
    }
    noise.gm_tau_s.clear();
    let gyros = noise.gyros.len();
    Scenario {
        name: "drift".into(),
        description: format!(
            "one hour at rest at {DRIFT_RATE_HZ} Hz, N = {gyros}, the white noise above (same ARW) \
             plus RRW {DRIFT_RRW_DPHSH} deg/h/sqrt(h), no bias instability, drift from zero"
        ),
        gyros,
        rate_hz: DRIFT_RATE_HZ,
        seconds: DRIFT_SECONDS,
        warmup_s: 5.0,
        true_rho,
        is_static: true,
        profile: Profile::Static(0.0),
        noise,
        jerk_psd_true: None,
    }
}

/// The drift bound of the best fixed linear combination of the gyros (Vaccaro and Zaki's
/// virtual gyro): the weights `Q^-1 1 / (1' Q^-1 1)` give the combined rate the smallest
/// rate random walk, of intensity `1 / (1' Q^-1 1)` ((deg/s)^2/s, Q the drift's
/// [`ArrayNoise::drift_rw_dps2_per_s`]); this is the rms over the evaluated part of the run
/// (after `warmup_s`) of that random walk started from zero, deg/h. A filter that also knows
/// that the rate is constant (at rest) can do better than any fixed combination.
pub fn drift_bound_dph(sc: &Scenario) -> Option<f64> {
    let noise = sc.assumed_noise();
    let n = noise.n();
    let qinv = noise.drift_rw_dps2_per_s.clone().try_inverse()?;
    let ones = nalgebra::DVector::from_element(n, 1.0);
    let k2 = 1.0 / (ones.transpose() * qinv * ones)[(0, 0)];
    // Mean of t over [warmup, seconds] is the mean variance of the walk.
    let mean_t = 0.5 * (sc.warmup_s + sc.seconds);
    (k2.is_finite() && k2 > 0.0).then(|| (k2 * mean_t).sqrt() * 3600.0)
}

/// Jerk PSD of the `matched` scenario's motion, (deg/s^3)^2/Hz: the rate wanders by about
/// 30 deg/s over 30 s.
pub const MATCHED_JERK_PSD: f64 = 0.1;
/// Rate random walk added to the gyros of the `matched` scenario, deg/h/sqrt(h).
pub const MATCHED_RRW_DPHSH: f64 = 5.0;

/// The scenario whose truth is the optimal filter's own model: white-jerk motion (PSD
/// [`MATCHED_JERK_PSD`], one realisation, seed 7), the white noise of `noise` and a rate
/// random walk of at least [`MATCHED_RRW_DPHSH`] per gyro (no bias instability: the filter does
/// not model flicker). Here the filter's sigma must tell the truth: mean NEES near 1.
pub fn matched(rate_hz: f64, seconds: f64, noise: &NoiseModel) -> Scenario {
    let mut noise = noise.clone();
    for g in &mut noise.gyros {
        g.bias_instability_dph = 0.0;
        g.turn_on_bias_dps = 0.0;
        g.rrw_dphsh = g.rrw_dphsh.max(MATCHED_RRW_DPHSH);
    }
    noise.gm_tau_s.clear();
    let gyros = noise.gyros.len();
    Scenario {
        name: "matched".into(),
        description: format!(
            "the optimal filter's own model: white-jerk motion (PSD {MATCHED_JERK_PSD} \
             (deg/s^3)^2/Hz), N = {gyros}, the white noise above plus RRW {MATCHED_RRW_DPHSH} \
             deg/h/sqrt(h), no bias instability"
        ),
        gyros,
        rate_hz,
        seconds,
        warmup_s: (seconds * 0.1).min(5.0),
        true_rho: noise.white_correlation[(0, gyros.min(2) - 1)],
        is_static: false,
        profile: white_jerk_profile(MATCHED_JERK_PSD, rate_hz, seconds, 7),
        noise,
        jerk_psd_true: Some(MATCHED_JERK_PSD),
    }
}

/// One realisation of white-jerk motion with PSD `q` ((deg/s^3)^2/Hz), sampled exactly (the
/// discrete model of docs/estimation.md section 3) at `rate_hz` for `seconds`, as a rate table, deg/s.
pub fn white_jerk_profile(q: f64, rate_hz: f64, seconds: f64, seed: u64) -> Profile {
    use nalgebra::{Matrix3, Vector3};
    use rand_distr::{Distribution, StandardNormal};
    let t = 1.0 / rate_hz;
    let f = Matrix3::new(1.0, t, t * t / 2.0, 0.0, 1.0, t, 0.0, 0.0, 1.0);
    let (t2, t3, t4, t5) = (t * t, t.powi(3), t.powi(4), t.powi(5));
    let qm = Matrix3::new(
        t5 / 20.0,
        t4 / 8.0,
        t3 / 6.0,
        t4 / 8.0,
        t3 / 3.0,
        t2 / 2.0,
        t3 / 6.0,
        t2 / 2.0,
        t,
    ) * q;
    let l = qm
        .cholesky()
        .expect("white-jerk Q is positive definite")
        .l();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let steps = (seconds * rate_hz).round() as usize + 1;
    let mut x = Vector3::zeros();
    let mut points = Vec::with_capacity(steps);
    for k in 0..steps {
        points.push((k as f64 * t, x[1]));
        let z = Vector3::from_fn(|_, _| StandardNormal.sample(&mut rng));
        x = f * x + l * z;
    }
    Profile::Table(points)
}

/// One simulated trial: truth and each gyro's calibrated rate.
pub struct Record {
    /// Sample period, s.
    pub dt_s: f64,
    /// True rate per sample, deg/s.
    pub truth_dps: Vec<f64>,
    /// `channels[i][k]`: gyro i at sample k, deg/s.
    pub channels: Vec<Vec<f64>>,
    /// The board's temperature per sample as it reports it (steps of 0.01 deg C), deg C;
    /// empty when the record has no temperature ([`simulate_thermal`]).
    pub temperature_c: Vec<f64>,
}

/// Simulates `sc` with `seed`; `signal` false leaves the true rate at zero (noise only).
pub fn simulate(sc: &Scenario, seed: u64, signal: bool, profile: Option<&Profile>) -> Record {
    simulate_thermal(sc, seed, signal, profile, None)
}

/// [`simulate`], and with `thermal` = (the board's temperature over time, each gyro's
/// temperature model) each gyro's output goes through its model
/// ([`Thermal::apply`](crate::board::Thermal::apply)) before the ADC quantises it.
pub fn simulate_thermal(
    sc: &Scenario,
    seed: u64,
    signal: bool,
    profile: Option<&Profile>,
    thermal: Option<(&TemperatureProfile, &[Thermal])>,
) -> Record {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut noise = NoiseState::new(sc.noise.clone(), &mut rng).expect("valid noise model");
    let dt = 1.0 / sc.rate_hz;
    let steps = (sc.seconds * sc.rate_hz).round() as usize;
    let n = sc.gyros;
    let (mut bias, mut white) = (vec![0.0; n], vec![0.0; n]);
    let mut rec = Record {
        dt_s: dt,
        truth_dps: Vec::with_capacity(steps),
        channels: vec![Vec::with_capacity(steps); n],
        temperature_c: Vec::with_capacity(if thermal.is_some() { steps } else { 0 }),
    };
    let profile = profile.unwrap_or(&sc.profile);
    for k in 0..steps {
        let t = k as f64 * dt;
        let omega = if signal { profile.rate_dps(t) } else { 0.0 };
        noise.step(dt, &mut rng, &mut bias, &mut white);
        rec.truth_dps.push(omega);
        let temp_c = thermal.map(|(p, _)| p.temperature_c(t));
        if let Some(temp_c) = temp_c {
            rec.temperature_c.push((temp_c * 100.0).round() / 100.0);
        }
        for i in 0..n {
            let mut y = omega + bias[i] + white[i];
            if let (Some(temp_c), Some((_, models))) = (temp_c, thermal) {
                y = models[i].apply(y, temp_c);
            }
            rec.channels[i].push((y / LSB_DPS).round() * LSB_DPS);
        }
    }
    rec
}

/// An estimator's output over a record.
pub struct Output {
    /// Fused rate, deg/s.
    pub rate_dps: Vec<f64>,
    /// Its one-sigma, deg/s (NaN where the estimator has none).
    pub sigma_dps: Vec<f64>,
}

/// Runs estimator `name` over `rec`.
pub fn run(
    name: &str,
    noise: &ArrayNoise,
    tuning: &Tuning,
    rec: &Record,
) -> Result<Output, EvalError> {
    let steps = rec.truth_dps.len();
    let n = rec.channels.len();
    match name {
        "wavelet" => Ok(Output {
            rate_dps: wavelet_mean(&rec.channels),
            sigma_dps: vec![f64::NAN; steps],
        }),
        "rts" => {
            let times: Vec<f64> = (0..steps).map(|k| k as f64 * rec.dt_s).collect();
            let rows: Vec<Vec<f64>> = (0..steps)
                .map(|k| (0..n).map(|i| rec.channels[i][k]).collect())
                .collect();
            let s = rts_smooth(noise, &OptimalConfig::from_tuning(tuning), &times, &rows)
                .map_err(|e| e.to_string())?;
            Ok(Output {
                rate_dps: s.iter().map(|p| p.0).collect(),
                sigma_dps: s.iter().map(|p| p.1).collect(),
            })
        }
        _ => {
            let kind: estimate::EstimatorKind = name
                .parse()
                .map_err(|e: estimate::EstimateError| e.to_string())?;
            let mut e: Box<dyn Estimator> =
                estimate::build(kind, noise, tuning).map_err(|e| e.to_string())?;
            let mut row = vec![0.0; n];
            let mut out = Output {
                rate_dps: Vec::with_capacity(steps),
                sigma_dps: Vec::with_capacity(steps),
            };
            for k in 0..steps {
                for (i, r) in row.iter_mut().enumerate() {
                    *r = rec.channels[i][k];
                }
                let est = e.update(k as f64 * rec.dt_s, &row);
                out.rate_dps.push(est.rate_dps);
                out.sigma_dps.push(est.rate_sigma_dps);
            }
            Ok(out)
        }
    }
}

/// The metrics of docs/estimation.md section 5 (all against the truth; deg/h unless named otherwise).
#[derive(Debug, Clone, Default, Serialize)]
pub struct Metrics {
    /// RMS of (estimate - truth) after the warm-up, deg/h.
    pub rms_error_dph: f64,
    /// Standard deviation of non-overlapping 1 s means of the error, deg/h.
    pub bias_stability_1s_dph: Option<f64>,
    /// Standard deviation of non-overlapping 10 s means of the error, deg/h.
    pub bias_stability_10s_dph: Option<f64>,
    /// The paper's figure: standard deviation of the output (static) or of output - truth
    /// (dynamic), deg/h.
    pub paper_drift_dph: f64,
    /// ARW of the error from its Allan deviation at 1 s, deg/sqrt(h).
    pub arw_dpsh: Option<f64>,
    /// Bias instability of the error (min ADEV / 0.664), deg/h.
    pub bias_instability_dph: Option<f64>,
    /// RRW of the error from its Allan deviation at 3 s, deg/h/sqrt(h).
    pub rrw_dphsh: Option<f64>,
    /// Mean NEES of the rate (dimension 1: honest filters give 1), where the estimator has
    /// a sigma.
    pub mean_nees: Option<f64>,
    /// -3 dB frequency of the response to a true rate, Hz (`None`: below the lowest tested).
    pub bandwidth_hz: Option<f64>,
    /// Time to 63 % of a 1 deg/s step, s (`None`: not reached).
    pub step_lag_s: Option<f64>,
    /// Steady response to a constant 1 deg/s (must be 1).
    pub dc_gain: Option<f64>,
}

fn std(v: &[f64]) -> f64 {
    let m = v.iter().sum::<f64>() / v.len() as f64;
    (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() as f64 - 1.0).max(1.0)).sqrt()
}

/// Error metrics of `out` against `rec` after `warmup_s`.
pub fn error_metrics(out: &Output, rec: &Record, warmup_s: f64, is_static: bool) -> Metrics {
    let start = ((warmup_s / rec.dt_s) as usize).min(rec.truth_dps.len().saturating_sub(2));
    let err: Vec<f64> = out.rate_dps[start..]
        .iter()
        .zip(&rec.truth_dps[start..])
        .map(|(e, t)| (e - t) * 3600.0)
        .collect();
    let rms_error_dph = (err.iter().map(|e| e * e).sum::<f64>() / err.len() as f64).sqrt();
    let block_std = |tau: f64| {
        let m = (tau / rec.dt_s).round() as usize;
        let means: Vec<f64> = err
            .chunks_exact(m.max(1))
            .map(|c| c.iter().sum::<f64>() / c.len() as f64)
            .collect();
        (means.len() >= 3).then(|| std(&means))
    };
    let paper_drift_dph = if is_static {
        std(&out.rate_dps[start..]
            .iter()
            .map(|v| v * 3600.0)
            .collect::<Vec<_>>())
    } else {
        std(&err)
    };
    let finite = err.iter().all(|e| e.is_finite());
    let curve = if finite {
        allan::oadev_octave(&err, rec.dt_s)
    } else {
        vec![]
    };
    let (arw_dpsh, bias_instability_dph, rrw_dphsh) = allan::readoffs_dph(&curve);
    let nees: Vec<f64> = out.rate_dps[start..]
        .iter()
        .zip(&out.sigma_dps[start..])
        .zip(&rec.truth_dps[start..])
        .filter(|((_, s), _)| s.is_finite() && **s > 0.0)
        .map(|((e, s), t)| ((e - t) / s).powi(2))
        .collect();
    Metrics {
        rms_error_dph,
        bias_stability_1s_dph: block_std(1.0),
        bias_stability_10s_dph: block_std(10.0),
        paper_drift_dph,
        arw_dpsh,
        bias_instability_dph,
        rrw_dphsh,
        mean_nees: (!nees.is_empty()).then(|| nees.iter().sum::<f64>() / nees.len() as f64),
        ..Metrics::default()
    }
}

/// Response of an estimator to true-rate profiles: the output with the profile minus the
/// output without it, same noise (exactly the noiseless response for linear estimators;
/// the response in the presence of noise for the wavelet). The noise-only output depends
/// only on the length of the run, so it is computed once per length.
struct Responder<'a> {
    name: &'a str,
    noise: &'a ArrayNoise,
    tuning: &'a Tuning,
    sc: &'a Scenario,
    noise_only: std::collections::HashMap<u64, Vec<f64>>,
}

impl Responder<'_> {
    fn response(&mut self, profile: &Profile, seconds: f64) -> Result<Vec<f64>, EvalError> {
        let mut s = self.sc.clone();
        s.seconds = seconds;
        let b = match self.noise_only.entry(seconds.to_bits()) {
            std::collections::hash_map::Entry::Occupied(e) => e.into_mut(),
            std::collections::hash_map::Entry::Vacant(e) => {
                let without = simulate(&s, 77, false, None);
                e.insert(run(self.name, self.noise, self.tuning, &without)?.rate_dps)
            }
        };
        let with = simulate(&s, 77, true, Some(profile));
        let a = run(self.name, self.noise, self.tuning, &with)?;
        Ok(a.rate_dps
            .iter()
            .zip(b.iter())
            .map(|(x, y)| x - y)
            .collect())
    }
}

/// (dc gain, step lag s, bandwidth Hz) of an estimator.
pub type ResponseMetrics = (Option<f64>, Option<f64>, Option<f64>);

/// dc gain, step lag and bandwidth of `name`.
pub fn response_metrics(
    name: &str,
    noise: &ArrayNoise,
    tuning: &Tuning,
    sc: &Scenario,
) -> Result<ResponseMetrics, EvalError> {
    let dt = 1.0 / sc.rate_hz;
    let mut resp = Responder {
        name,
        noise,
        tuning,
        sc,
        noise_only: std::collections::HashMap::new(),
    };
    // dc gain: constant 1 deg/s, mean of the last 10 %.
    let r = resp.response(&Profile::Static(1.0), sc.seconds)?;
    let tail = &r[r.len() * 9 / 10..];
    let dc_gain = Some(tail.iter().sum::<f64>() / tail.len() as f64);
    // Step at half the run.
    let half = sc.seconds / 2.0;
    let r = resp.response(
        &Profile::Steps {
            period_s: half,
            rates_dps: vec![0.0, 1.0],
        },
        sc.seconds,
    )?;
    let k0 = (half / dt) as usize;
    let step_lag_s = r[k0..]
        .iter()
        .position(|&v| v >= 0.632)
        .map(|k| k as f64 * dt);
    // Bandwidth: sine gain on a log grid, the first -3 dB crossing interpolated.
    let nyq = sc.rate_hz / 2.0;
    let freqs: Vec<f64> = (0..12)
        .map(|i| 0.01 * (nyq * 0.8 / 0.01f64).powf(i as f64 / 11.0))
        .collect();
    let mut prev: Option<(f64, f64)> = None;
    let mut bandwidth = None;
    for &f in &freqs {
        let secs = (6.0 / f).clamp(1.0, sc.seconds.max(10.0));
        let r = resp.response(
            &Profile::Sine {
                amp_dps: 1.0,
                freq_hz: f,
            },
            secs,
        )?;
        let g = sine_gain(&r, f, dt);
        if g < std::f64::consts::FRAC_1_SQRT_2 {
            bandwidth = prev.map(|(f0, g0)| {
                let target = std::f64::consts::FRAC_1_SQRT_2;
                let a = (target.ln() - g0.ln()) / (g.ln() - g0.ln());
                (f0.ln() + a * (f.ln() - f0.ln())).exp()
            });
            break;
        }
        prev = Some((f, g));
        if f == *freqs.last().expect("grid") {
            bandwidth = Some(f);
        }
    }
    Ok((dc_gain, step_lag_s, bandwidth))
}

/// Amplitude ratio of `out` to a unit sine at `f`, least squares over the second half.
fn sine_gain(out: &[f64], f: f64, dt: f64) -> f64 {
    let start = out.len() / 2;
    let (mut ss, mut cc, mut sc, mut ys, mut yc) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for (k, &y) in out.iter().enumerate().skip(start) {
        let ph = 2.0 * std::f64::consts::PI * f * k as f64 * dt;
        let (s, c) = ph.sin_cos();
        ss += s * s;
        cc += c * c;
        sc += s * c;
        ys += y * s;
        yc += y * c;
    }
    let det = ss * cc - sc * sc;
    if det.abs() < 1e-12 {
        return f64::NAN;
    }
    let a = (ys * cc - yc * sc) / det;
    let b = (yc * ss - ys * sc) / det;
    (a * a + b * b).sqrt()
}

/// The jerk PSDs [`tune_jerk`] tries, (deg/s^3)^2/Hz: zero (no motion noise at all: the
/// exact model of a rate at rest or on a ramp, which have no jerk, so nothing lower exists),
/// then every second decade from 10^-8 to 10^16.
pub fn jerk_grid() -> impl Iterator<Item = f64> {
    std::iter::once(0.0).chain((-8..=16).step_by(2).map(|e| 10f64.powi(e)))
}

/// Picks the jerk PSD of [`jerk_grid`] that minimises the rms error of `name` on a tuning
/// seed of `sc` (never an evaluation seed).
pub fn tune_jerk(name: &str, sc: &Scenario, base: &Tuning) -> f64 {
    let noise = sc.assumed_noise();
    let mut s = sc.clone();
    s.seconds = sc.seconds.min(20.0);
    s.warmup_s = sc.warmup_s.min(2.0);
    let rec = simulate(&s, 999_999, true, None);
    let mut best = (f64::INFINITY, base.jerk_psd);
    for q in jerk_grid() {
        let t = Tuning {
            jerk_psd: q,
            ..base.clone()
        };
        if let Ok(out) = run(name, &noise, &t, &rec) {
            let m = error_metrics(&out, &rec, s.warmup_s, s.is_static);
            if m.rms_error_dph.is_finite() && m.rms_error_dph < best.0 {
                best = (m.rms_error_dph, q);
            }
        }
    }
    best.1
}

/// The tuning every estimator gets in `sc`: the base tuning with the drift prior the
/// scenario's truth warrants (its largest turn-on bias, at least 1e-6 deg/s: the paper's gyros
/// have none), so that a filter's sigma can be honest.
pub fn scenario_tuning(sc: &Scenario, base: &Tuning) -> Tuning {
    // The simulated drift starts from its stationary distribution: turn-on bias plus the
    // Gauss-Markov terms (each with the variance that makes the bias instability).
    let taus = &sc.noise.gm_tau_s;
    let b = sc
        .noise
        .gyros
        .iter()
        .map(|g| {
            let gm = crate::noise::process::gm_term_variance(g.bias_instability_dph / 3600.0, taus)
                * taus.len() as f64;
            g.turn_on_bias_dps.abs() + gm.sqrt()
        })
        .fold(1e-6, f64::max);
    Tuning {
        drift_prior_dps: b,
        ..base.clone()
    }
}

/// One estimator's result in one scenario.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// Estimator.
    pub estimator: String,
    /// Jerk PSD used, (deg/s^3)^2/Hz, where the estimator has one.
    pub jerk_psd: Option<f64>,
    /// Metrics, averaged over the trials (response metrics from one noise seed).
    pub metrics: Metrics,
}

/// Bounds of a scenario.
#[derive(Debug, Clone, Serialize)]
pub struct Bounds {
    /// One-sample BLUE standard deviation, deg/h: no combination of one sample does better.
    pub blue_sigma_dph: f64,
    /// The optimal filter's own predicted sigma at the end of the first trial, deg/h.
    pub optimal_sigma_dph: f64,
    /// In the `drift` run: [`drift_bound_dph`], the rms drift of the best fixed linear
    /// combination, deg/h.
    pub drift_bound_dph: Option<f64>,
}

/// Everything about one scenario.
#[derive(Debug, Clone, Serialize)]
pub struct ScenarioResult {
    /// The scenario.
    pub scenario: Scenario,
    /// Trials (seeds 1 ..= trials).
    pub trials: u64,
    /// One row per estimator.
    pub rows: Vec<Row>,
    /// Bounds.
    pub bounds: Bounds,
    /// Error traces of the first trial, deg/h, from the end of the warm-up (at most 2 s):
    /// (estimator, time s, error).
    #[serde(skip)]
    pub traces: Vec<(String, Vec<f64>, Vec<f64>)>,
}

/// Runs every estimator on `sc` over `trials` seeds.
pub fn evaluate(
    sc: &Scenario,
    trials: u64,
    base: &Tuning,
    progress: &(dyn Fn(&str) + Sync),
) -> Result<ScenarioResult, EvalError> {
    let noise = sc.assumed_noise();
    let base = &scenario_tuning(sc, base);
    let records: Vec<Record> = (1..=trials).map(|s| simulate(sc, s, true, None)).collect();
    // Every estimator on its own core (each runs the same seeded records).
    type One = (Row, (String, Vec<f64>, Vec<f64>), Option<f64>);
    let one = |name: &str| -> Result<One, EvalError> {
        progress(&format!("{}: {name}", sc.name));
        let jerk = matches!(name, "optimal" | "rts" | "paper-dynamic").then(|| {
            let who = if name == "rts" { "optimal" } else { name };
            match sc.jerk_psd_true {
                Some(q) if who == "optimal" => q,
                _ => tune_jerk(who, sc, base),
            }
        });
        let tuning = Tuning {
            jerk_psd: jerk.unwrap_or(base.jerk_psd),
            ..base.clone()
        };
        let mut all = Vec::new();
        let mut trace = None;
        let mut sigma_end_dph = None;
        for rec in &records {
            let out = run(name, &noise, &tuning, rec)?;
            if trace.is_none() {
                sigma_end_dph = out.sigma_dps.last().map(|s| s * 3600.0);
                let start = (sc.warmup_s / rec.dt_s) as usize;
                let end = (start + (2.0 / rec.dt_s) as usize).min(rec.truth_dps.len());
                let (t, e): (Vec<f64>, Vec<f64>) = (start..end)
                    .map(|k| {
                        (
                            k as f64 * rec.dt_s,
                            (out.rate_dps[k] - rec.truth_dps[k]) * 3600.0,
                        )
                    })
                    .unzip();
                trace = Some((name.to_string(), t, e));
            }
            all.push(error_metrics(&out, rec, sc.warmup_s, sc.is_static));
        }
        let mut m = average(&all);
        let (dc, lag, bw) = response_metrics(name, &noise, &tuning, sc)?;
        m.dc_gain = dc;
        m.step_lag_s = lag;
        m.bandwidth_hz = bw;
        let row = Row {
            estimator: name.into(),
            jerk_psd: jerk,
            metrics: m,
        };
        Ok((row, trace.unwrap_or_default(), sigma_end_dph))
    };
    use rayon::prelude::*;
    let done: Vec<One> = ESTIMATORS
        .par_iter()
        .map(|name| one(name))
        .collect::<Result<_, _>>()?;
    let mut rows = Vec::new();
    let mut traces = Vec::new();
    let mut optimal_sigma_dph = f64::NAN;
    for (row, trace, sigma) in done {
        if row.estimator == "optimal" {
            optimal_sigma_dph = sigma.unwrap_or(f64::NAN);
        }
        rows.push(row);
        traces.push(trace);
    }
    // The joint filter under its one default tuning (what `run` uses unless told), the
    // figure `adaptive` is measured against where no single tuning fits.
    progress(&format!("{}: {DEFAULT_TUNED}", sc.name));
    let all: Vec<Metrics> = records
        .iter()
        .map(|rec| {
            run("optimal", &noise, base, rec)
                .map(|out| error_metrics(&out, rec, sc.warmup_s, sc.is_static))
        })
        .collect::<Result<_, _>>()?;
    let mut m = average(&all);
    (m.dc_gain, m.step_lag_s, m.bandwidth_hz) = response_metrics("optimal", &noise, base, sc)?;
    rows.push(Row {
        estimator: DEFAULT_TUNED.into(),
        jerk_psd: Some(base.jerk_psd),
        metrics: m,
    });
    Ok(ScenarioResult {
        scenario: sc.clone(),
        trials,
        rows,
        bounds: Bounds {
            blue_sigma_dph: noise.blue_variance_dps2().sqrt() * 3600.0,
            optimal_sigma_dph,
            drift_bound_dph: (sc.name == "drift").then(|| drift_bound_dph(sc)).flatten(),
        },
        traces,
    })
}

fn average(ms: &[Metrics]) -> Metrics {
    let n = ms.len() as f64;
    let avg = |f: &dyn Fn(&Metrics) -> f64| ms.iter().map(f).sum::<f64>() / n;
    let avg_opt = |f: &dyn Fn(&Metrics) -> Option<f64>| {
        let v: Vec<f64> = ms.iter().filter_map(f).collect();
        (v.len() == ms.len()).then(|| v.iter().sum::<f64>() / n)
    };
    Metrics {
        rms_error_dph: avg(&|m| m.rms_error_dph),
        bias_stability_1s_dph: avg_opt(&|m| m.bias_stability_1s_dph),
        bias_stability_10s_dph: avg_opt(&|m| m.bias_stability_10s_dph),
        paper_drift_dph: avg(&|m| m.paper_drift_dph),
        arw_dpsh: avg_opt(&|m| m.arw_dpsh),
        bias_instability_dph: avg_opt(&|m| m.bias_instability_dph),
        rrw_dphsh: avg_opt(&|m| m.rrw_dphsh),
        mean_nees: avg_opt(&|m| m.mean_nees),
        ..Metrics::default()
    }
}

/// One point of the paper's Figure 1.
#[derive(Debug, Clone, Serialize)]
pub struct RhoPoint {
    /// The filter's assumed rho.
    pub rho: f64,
    /// Standard deviation of paper-static's output, deg/h.
    pub paper_drift_dph: f64,
    /// Its rms error against the truth, deg/h.
    pub rms_error_dph: f64,
    /// The paper's "times of drift reduction": 22.1 / paper_drift_dph.
    pub reduction: f64,
}

/// The paper's Figure 1: paper-static over its assumed rho from -1 to 1 in steps of 0.05,
/// on the first trial of `sc`.
pub fn rho_sweep(sc: &Scenario, base: &Tuning) -> Vec<RhoPoint> {
    let noise = sc.assumed_noise();
    let base = &scenario_tuning(sc, base);
    let rec = simulate(sc, 1, true, None);
    (0..=40)
        .map(|i| {
            let rho = -1.0 + 0.05 * i as f64;
            let t = Tuning {
                paper_rho: rho,
                ..base.clone()
            };
            let (drift, rms) = match run("paper-static", &noise, &t, &rec) {
                Ok(out) => {
                    let m = error_metrics(&out, &rec, sc.warmup_s, true);
                    (m.paper_drift_dph, m.rms_error_dph)
                }
                Err(_) => (f64::NAN, f64::NAN),
            };
            RhoPoint {
                rho,
                paper_drift_dph: drift,
                rms_error_dph: rms,
                reduction: PAPER_DRIFT_DPH / drift,
            }
        })
        .collect()
}
