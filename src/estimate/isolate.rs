//! Failing-gyro detection and isolation from the array's redundancy, and an estimator that
//! leaves isolated gyros out ([`Isolating`]).
//!
//! Every gyro of the array senses the same rate, so each gyro's **residual** against the mean
//! of the other healthy gyros, `r_i = c_i - mean_{j healthy, j != i} c_j` with `c_i = y_i - b_i`,
//! holds only noise once each gyro's slow offset `b_i` (its drift, up to a constant common
//! to all) is tracked window by window. Per window of W samples
//! (0.1 s, at least 20 samples) three tests run on each gyro, each at a false-alarm
//! probability of 1e-9 per window:
//!
//! - `mean`: `|sum r| / sqrt(W var_r)` against the normal quantile (a bias jump, a dead or
//!   railed channel);
//! - `chi2`: the window's centred `sum (r - mean r)^2 / var_r`, chi-square with W - 1 degrees
//!   of freedom (a noise burst);
//! - `stuck`: `sum (y_k - y_{k-1})^2` below 1e-3 of what the white noise alone gives (a frozen
//!   output: the same count again and again).
//!
//! `var_r` is learned from the data (the first [`WARMUP_WINDOWS`] windows, then an average
//! over [`VAR_TAU_S`] s of passing windows), so a noise model that is off by a factor does not
//! raise alarms; the model's white noise sets only the stuck test's scale. The gyro with the
//! largest excess is isolated, one per window, and only while at least three are healthy
//! (with two, a disagreement cannot say which is wrong; the stuck test needs no partner).
//! Offsets are per gyro (its drift up to a constant common to all), so they hold whichever
//! gyros are healthy.
//! An isolated gyro's reference follows its level window by window; it is taken back after
//! [`READMIT_S`] of consecutive windows passing every test. Decisions need time: isolation
//! comes one to two windows after the fault (0.1-0.2 s at 1 kHz).

// The per-gyro state is a set of parallel arrays indexed by gyro.
#![allow(clippy::needless_range_loop)]

use super::{ArrayNoise, Estimate, Estimator, Tuning};
use nalgebra::DMatrix;

/// Windows used to learn each residual's level and variance before any decision.
pub const WARMUP_WINDOWS: u32 = 20;
/// Time constant of the residual variance's running average, s.
pub const VAR_TAU_S: f64 = 30.0;
/// Time constant of a healthy gyro's drift reference, s.
pub const REF_TAU_S: f64 = 2.0;
/// Passing time before an isolated gyro is taken back, s.
pub const READMIT_S: f64 = 1.0;
/// False-alarm probability of each test per window and gyro.
pub const FALSE_ALARM: f64 = 1e-9;
/// A window whose sample-to-sample power is below this fraction of the white noise's is
/// stuck.
pub const STUCK_FRACTION: f64 = 1e-3;

/// Which test fired.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Test {
    /// The residual's mean left its reference (bias jump, dead channel).
    Mean,
    /// The residual's variance grew (noise burst).
    Chi2,
    /// The output stopped changing.
    Stuck,
}

impl Test {
    /// Its name in the output.
    pub fn name(self) -> &'static str {
        match self {
            Test::Mean => "mean",
            Test::Chi2 => "chi2",
            Test::Stuck => "stuck",
        }
    }
}

/// A gyro isolated or taken back.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct IsolationEvent {
    /// Board time of the window's last sample, s.
    pub t_s: f64,
    /// The gyro's index.
    pub gyro: usize,
    /// True: isolated now; false: taken back.
    pub isolated: bool,
    /// The test that fired (isolation), or the one closest to firing (taken back).
    pub test: Test,
    /// That test's statistic over its threshold (above 1 fires).
    pub ratio: f64,
}

/// The detector: pure, per sample; time comes with the samples.
#[derive(Debug, Clone)]
pub struct FaultDetector {
    n: usize,
    window: usize,
    window_s: f64,
    healthy: Vec<bool>,
    /// White-noise variance of each gyro per sample, (deg/s)^2 (the stuck test's scale).
    white_var: Vec<f64>,
    /// Each gyro's offset (its drift up to a constant common to all), deg/s.
    offset_dps: Vec<f64>,
    var_r: Vec<f64>,
    k: usize,
    sum_r: Vec<f64>,
    sum_r2: Vec<f64>,
    sum_d2: Vec<f64>,
    prev: Vec<f64>,
    has_prev: bool,
    windows: u32,
    passing: Vec<u32>,
    z_thr: f64,
    chi2_thr: f64,
    events: Vec<IsolationEvent>,
}

impl FaultDetector {
    /// A detector for `noise` (its gyro count and white noise; windows of 0.1 s of its
    /// sample period, at least 20 samples).
    pub fn new(noise: &ArrayNoise) -> FaultDetector {
        let n = noise.n();
        let window = ((0.1 / noise.dt_s).round() as usize).max(20);
        let dof = (window - 1) as f64;
        FaultDetector {
            n,
            window,
            window_s: window as f64 * noise.dt_s,
            healthy: vec![true; n],
            white_var: (0..n).map(|i| noise.white_cov_dps2[(i, i)]).collect(),
            offset_dps: vec![0.0; n],
            var_r: vec![0.0; n],
            k: 0,
            sum_r: vec![0.0; n],
            sum_r2: vec![0.0; n],
            sum_d2: vec![0.0; n],
            prev: vec![0.0; n],
            has_prev: false,
            windows: 0,
            passing: vec![0; n],
            z_thr: crate::stats::chi2_quantile(1.0, 1.0 - FALSE_ALARM).sqrt(),
            chi2_thr: crate::stats::chi2_quantile(dof, 1.0 - FALSE_ALARM) / dof,
            events: Vec::new(),
        }
    }

    /// Samples per decision window.
    pub fn window(&self) -> usize {
        self.window
    }

    /// Which gyros are healthy now.
    pub fn healthy(&self) -> &[bool] {
        &self.healthy
    }

    /// Isolation events since the last call.
    pub fn take_events(&mut self) -> Vec<IsolationEvent> {
        std::mem::take(&mut self.events)
    }

    /// One sample at board time `t_s`; true when the healthy set changed.
    pub fn update(&mut self, t_s: f64, rates_dps: &[f64]) -> bool {
        let n = self.n;
        let (mut sum, mut m) = (0.0, 0usize);
        for i in 0..n {
            if self.healthy[i] {
                sum += rates_dps[i] - self.offset_dps[i];
                m += 1;
            }
        }
        let (m_less, m_all) = ((m.max(2) - 1) as f64, m.max(1) as f64);
        let has_prev = self.has_prev;
        for ((((((&y, &off), &healthy), sum_r), sum_r2), sum_d2), prev) in rates_dps[..n]
            .iter()
            .zip(&self.offset_dps)
            .zip(&self.healthy)
            .zip(&mut self.sum_r)
            .zip(&mut self.sum_r2)
            .zip(&mut self.sum_d2)
            .zip(&mut self.prev)
        {
            let c = y - off;
            // The mean of the other healthy gyros (of all healthy ones for an isolated gyro).
            let others = if healthy {
                (m > 1).then(|| (sum - c) / m_less)
            } else {
                (m > 0).then(|| sum / m_all)
            };
            if let Some(o) = others {
                let r = c - o;
                *sum_r += r;
                *sum_r2 += r * r;
            }
            if has_prev {
                let d = y - *prev;
                *sum_d2 += d * d;
            }
            *prev = y;
        }
        self.has_prev = true;
        self.k += 1;
        if self.k < self.window {
            return false;
        }
        let changed = self.decide(t_s, m);
        self.k = 0;
        for v in [&mut self.sum_r, &mut self.sum_r2, &mut self.sum_d2] {
            v.iter_mut().for_each(|x| *x = 0.0);
        }
        changed
    }

    /// The tests of gyro `i` over the window just closed: (worst test, its ratio to the
    /// threshold; above 1 fires).
    fn tests(&self, i: usize) -> (Test, f64) {
        let w = self.window as f64;
        let dof = w - 1.0;
        let mean = self.sum_r[i] / w;
        let centred = (self.sum_r2[i] - self.sum_r[i] * mean).max(0.0);
        let var = self.var_r[i].max(f64::MIN_POSITIVE);
        let z = (self.sum_r[i] / (w * var).sqrt()).abs() / self.z_thr;
        // Excess of the variance ratio over its mean, against the threshold's excess.
        let c = (centred / var / dof - 1.0) / (self.chi2_thr - 1.0);
        let d2_expected = 2.0 * self.white_var[i] * (w - 1.0);
        let stuck = if d2_expected > 0.0 && self.sum_d2[i] < STUCK_FRACTION * d2_expected {
            // As far past the threshold as the power is below it (at least 1; at most 1e6,
            // for a frozen output with no change at all).
            (STUCK_FRACTION * d2_expected / self.sum_d2[i].max(f64::MIN_POSITIVE)).clamp(1.0, 1e6)
        } else {
            0.0
        };
        [(Test::Mean, z), (Test::Chi2, c), (Test::Stuck, stuck)]
            .into_iter()
            .fold((Test::Mean, f64::NEG_INFINITY), |a, b| {
                if b.1 > a.1 { b } else { a }
            })
    }

    fn decide(&mut self, t_s: f64, m: usize) -> bool {
        let w = self.window as f64;
        self.windows += 1;
        let has_residual = |i: usize, healthy: &[bool]| if healthy[i] { m > 1 } else { m > 0 };
        // A healthy gyro's residual mean is (m - 1) / m of its own offset error.
        let share = |i: usize, healthy: &[bool]| {
            if healthy[i] {
                (m - 1) as f64 / m as f64
            } else {
                1.0
            }
        };
        if self.windows <= WARMUP_WINDOWS {
            // Learning: the reference and the variance as plain averages over the windows.
            let a = 1.0 / f64::from(self.windows);
            for i in 0..self.n {
                if has_residual(i, &self.healthy) {
                    let mean = self.sum_r[i] / w;
                    let var = (self.sum_r2[i] - self.sum_r[i] * mean).max(0.0) / (w - 1.0);
                    // Residuals were taken against the offsets so far: move each by its
                    // share of the mean (the rest is the others' error).
                    self.offset_dps[i] += a * mean * share(i, &self.healthy);
                    self.var_r[i] += a * (var - self.var_r[i]);
                }
            }
            return false;
        }
        let results: Vec<Option<(Test, f64)>> = (0..self.n)
            .map(|i| {
                let ok = has_residual(i, &self.healthy) || !self.healthy[i];
                ok.then(|| self.tests(i))
            })
            .collect();
        // The worst healthy gyro, if it fails and may be isolated.
        let worst = (0..self.n)
            .filter(|&i| self.healthy[i])
            .filter_map(|i| results[i].map(|r| (i, r)))
            .max_by(|a, b| a.1.1.total_cmp(&b.1.1));
        let mut changed = false;
        if let Some((i, (test, ratio))) = worst
            && ratio > 1.0
        {
            // With two healthy gyros a disagreement cannot say which is wrong: nobody is
            // isolated and the offsets go on adapting (a lasting difference is drift).
            if m >= 3 || test == Test::Stuck {
                self.healthy[i] = false;
                self.passing[i] = 0;
                changed = true;
                self.events.push(IsolationEvent {
                    t_s,
                    gyro: i,
                    isolated: true,
                    test,
                    ratio,
                });
            }
        }
        let a_ref = 1.0 - (-self.window_s / REF_TAU_S).exp();
        let a_var = 1.0 - (-self.window_s / VAR_TAU_S).exp();
        let readmit_windows = (READMIT_S / self.window_s).ceil() as u32;
        for i in 0..self.n {
            let Some((test, ratio)) = results[i] else {
                continue;
            };
            let mean = self.sum_r[i] / w;
            if self.healthy[i] {
                // The window that isolated a gyro holds its fault in everyone's residual.
                if !changed {
                    let var = (self.sum_r2[i] - self.sum_r[i] * mean).max(0.0) / (w - 1.0);
                    self.offset_dps[i] += a_ref * mean * share(i, &self.healthy);
                    self.var_r[i] += a_var * (var - self.var_r[i]);
                }
            } else if !(changed && worst.is_some_and(|(j, _)| j == i)) {
                // Isolated: the reference follows the gyro's level; it comes back after
                // READMIT_S of windows passing every test.
                self.offset_dps[i] += mean;
                if ratio <= 1.0 {
                    self.passing[i] += 1;
                } else {
                    self.passing[i] = 0;
                }
                if self.passing[i] >= readmit_windows && !changed {
                    self.healthy[i] = true;
                    self.passing[i] = 0;
                    changed = true;
                    self.events.push(IsolationEvent {
                        t_s,
                        gyro: i,
                        isolated: false,
                        test,
                        ratio,
                    });
                }
            }
        }
        if changed {
            // A healthy gyro's residual variance is about var (1 + 1 / (m - 1)) for m
            // healthy gyros of similar noise: rescale to the new set.
            let m_new = self.healthy.iter().filter(|&&h| h).count();
            let f = |m: usize| 1.0 + 1.0 / (m.max(2) - 1) as f64;
            for i in 0..self.n {
                let (before, after) = match (results[i].is_some(), self.healthy[i]) {
                    (_, true) if m_new >= 2 => (f(m), f(m_new)),
                    _ => continue,
                };
                self.var_r[i] *= after / before;
            }
        }
        changed
    }
}

/// An estimator over the healthy gyros only: a [`FaultDetector`] watches every sample, and
/// when the healthy set changes the inner estimator is built again for the gyros left (its
/// noise model's rows and columns for them), so nothing of a failed gyro reaches the fused
/// rate. An isolated gyro's drift and sigma are NaN (null in the output), and
/// [`Estimate::isolated_mask`] names it.
pub struct Isolating {
    name: &'static str,
    kind: super::EstimatorKind,
    noise: ArrayNoise,
    tuning: Tuning,
    detector: FaultDetector,
    inner: Box<dyn Estimator>,
    /// Indices of the gyros the inner estimator sees.
    members: Vec<usize>,
    sub: Vec<f64>,
    out: Estimate,
}

impl Isolating {
    /// The estimator `kind` (see [`super::build`]) behind a fault detector.
    pub fn new(
        kind: super::EstimatorKind,
        noise: &ArrayNoise,
        tuning: &Tuning,
    ) -> Result<Isolating, super::EstimateError> {
        let inner = super::build(kind, noise, tuning)?;
        let n = noise.n();
        Ok(Isolating {
            name: inner.name(),
            kind,
            noise: noise.clone(),
            tuning: tuning.clone(),
            detector: FaultDetector::new(noise),
            inner,
            members: (0..n).collect(),
            sub: Vec::with_capacity(n),
            out: Estimate {
                drift_dps: vec![0.0; n],
                drift_sigma_dps: vec![0.0; n],
                ..Estimate::default()
            },
        })
    }

    fn rebuild(&mut self) {
        let members: Vec<usize> = (0..self.noise.n())
            .filter(|&i| self.detector.healthy()[i])
            .collect();
        let pick = |m: &DMatrix<f64>| {
            DMatrix::from_fn(members.len(), members.len(), |a, b| {
                m[(members[a], members[b])]
            })
        };
        let noise = ArrayNoise {
            dt_s: self.noise.dt_s,
            white_cov_dps2: pick(&self.noise.white_cov_dps2),
            drift_rw_dps2_per_s: pick(&self.noise.drift_rw_dps2_per_s),
            gauss_markov: self
                .noise
                .gauss_markov
                .as_ref()
                .map(|gm| super::GaussMarkov {
                    tau_s: members.iter().map(|&i| gm.tau_s[i]).collect(),
                    cov_dps2: pick(&gm.cov_dps2),
                }),
        };
        // The same estimator over fewer gyros cannot fail where the full one was built,
        // except for a singular subset: then the plain mean of the healthy gyros.
        self.inner = super::build(self.kind, &noise, &self.tuning)
            .unwrap_or_else(|_| Box::new(super::Mean::new(&noise)));
        self.members = members;
    }
}

impl Estimator for Isolating {
    fn name(&self) -> &'static str {
        self.name
    }

    fn zero_rate_until(&mut self, until_s: f64) -> Result<(), String> {
        self.inner.zero_rate_until(until_s)?;
        // Kept for the filters rebuilt over the healthy gyros.
        self.tuning.static_until_s = Some(until_s);
        Ok(())
    }

    fn update(&mut self, t_s: f64, rates_dps: &[f64]) -> &Estimate {
        if self.detector.update(t_s, rates_dps) {
            self.rebuild();
            self.out.isolated_mask = 0;
            for (i, h) in self.detector.healthy().iter().enumerate() {
                if !h {
                    self.out.isolated_mask |= 1 << i;
                }
            }
        }
        let all = self.members.len() == rates_dps.len();
        let e = if all {
            self.inner.update(t_s, rates_dps)
        } else {
            self.sub.clear();
            self.sub.extend(self.members.iter().map(|&i| rates_dps[i]));
            self.inner.update(t_s, &self.sub)
        };
        self.out.rate_dps = e.rate_dps;
        self.out.rate_sigma_dps = e.rate_sigma_dps;
        self.out.nis = e.nis;
        if all {
            self.out.drift_dps.copy_from_slice(&e.drift_dps);
            self.out.drift_sigma_dps.copy_from_slice(&e.drift_sigma_dps);
        } else {
            self.out.drift_dps.iter_mut().for_each(|d| *d = f64::NAN);
            self.out
                .drift_sigma_dps
                .iter_mut()
                .for_each(|d| *d = f64::NAN);
            for (k, &i) in self.members.iter().enumerate() {
                self.out.drift_dps[i] = e.drift_dps[k];
                self.out.drift_sigma_dps[i] = e.drift_sigma_dps[k];
            }
        }
        &self.out
    }

    fn take_isolation_events(&mut self) -> Vec<IsolationEvent> {
        self.detector.take_events()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    fn noise(n: usize) -> ArrayNoise {
        let eye = DMatrix::identity(n, n);
        ArrayNoise::from_ieee952(&vec![0.3; n], &vec![30.0; n], &eye, &eye, 1000.0)
    }

    /// Feeds `seconds` of white noise (sigma from the model times `scale`) on a sine table
    /// rate, with `fault(i, t, y) -> y` applied; returns the events.
    fn run(
        n: usize,
        seconds: f64,
        scale: f64,
        seed: u64,
        fault: &dyn Fn(usize, f64, f64, &mut rand_chacha::ChaCha8Rng) -> f64,
    ) -> (FaultDetector, Vec<IsolationEvent>) {
        let nz = noise(n);
        let sigma = nz.white_cov_dps2[(0, 0)].sqrt() * scale;
        let mut d = FaultDetector::new(&nz);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let g = Normal::new(0.0, sigma).unwrap();
        let mut y = vec![0.0; n];
        let mut events = Vec::new();
        for k in 0..(seconds * 1000.0) as usize {
            let t = k as f64 * 1e-3;
            let omega = 20.0 * (2.0 * std::f64::consts::PI * 0.5 * t).sin();
            for (i, v) in y.iter_mut().enumerate() {
                let clean = omega + 0.1 * i as f64 + g.sample(&mut rng);
                *v = fault(i, t, clean, &mut rng);
            }
            d.update(t, &y);
            events.extend(d.take_events());
        }
        (d, events)
    }

    #[test]
    fn no_false_alarm_on_a_healthy_array_even_with_a_wrong_noise_model() {
        for (n, scale) in [(3, 1.0), (4, 3.0), (16, 0.5)] {
            let (d, ev) = run(n, 60.0, scale, n as u64, &|_, _, y, _| y);
            assert!(ev.is_empty(), "N={n} x{scale}: {ev:?}");
            assert_eq!(d.windows, 600, "N={n}: every window decided");
            assert!(d.healthy().iter().all(|&h| h));
        }
    }

    #[test]
    fn each_fault_is_isolated_within_a_second_and_taken_back_after() {
        type Fault = Box<dyn Fn(usize, f64, f64, &mut rand_chacha::ChaCha8Rng) -> f64>;
        let in_fault = |t: f64| (5.0..8.0).contains(&t);
        let faults: Vec<(&str, Test, Fault)> = vec![
            (
                "bias jump",
                Test::Mean,
                Box::new(move |i, t, y, _| if i == 1 && t >= 5.0 { y + 0.5 } else { y }),
            ),
            (
                "noise burst",
                Test::Chi2,
                Box::new(move |i, t, y, r| {
                    if i == 1 && in_fault(t) {
                        y + Normal::new(0.0, 0.3).unwrap().sample(r)
                    } else {
                        y
                    }
                }),
            ),
            (
                "stuck",
                Test::Stuck,
                Box::new(move |i, t, y, _| if i == 1 && in_fault(t) { 1.25 } else { y }),
            ),
            (
                "dead",
                Test::Mean,
                Box::new(move |i, t, y, _| if i == 1 && in_fault(t) { -571.0 } else { y }),
            ),
        ];
        for (what, test, f) in faults {
            let (d, ev) = run(4, 12.0, 1.0, 7, &f);
            let first = ev.first().unwrap_or_else(|| panic!("{what}: not isolated"));
            assert_eq!((first.gyro, first.isolated), (1, true), "{what}: {ev:?}");
            if matches!(what, "bias jump" | "noise burst") {
                assert_eq!(first.test, test, "{what}: {ev:?}");
            }
            assert!(
                (5.0..6.0).contains(&first.t_s),
                "{what}: isolated at {}",
                first.t_s
            );
            let back = ev.iter().find(|e| !e.isolated);
            let back = back.unwrap_or_else(|| panic!("{what}: never taken back: {ev:?}"));
            assert_eq!(back.gyro, 1);
            assert!(back.t_s > 5.0 + READMIT_S, "{what}: back at {}", back.t_s);
            assert!(d.healthy().iter().all(|&h| h), "{what}: {ev:?}");
            assert!(
                ev.iter().all(|e| e.gyro == 1),
                "{what}: another gyro blamed: {ev:?}"
            );
        }
    }

    #[test]
    fn the_fused_rate_leaves_an_isolated_gyro_out() {
        let nz = noise(3);
        let mut est = Isolating::new(
            crate::estimate::EstimatorKind::Blue,
            &nz,
            &Tuning::default(),
        )
        .unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let g = Normal::new(0.0, nz.white_cov_dps2[(0, 0)].sqrt()).unwrap();
        let mut last = Estimate::default();
        let mut fused_err = Vec::new();
        for k in 0..5000 {
            let t = k as f64 * 1e-3;
            let y: Vec<f64> = (0..3).map(|_| g.sample(&mut rng)).collect();
            let dead = if t > 3.0 { -571.0 } else { y[1] };
            last = est.update(t, &[y[0], dead, y[2]]).clone();
            if t > 3.3 {
                fused_err.push(last.rate_dps - (y[0] + y[2]) / 2.0);
            }
        }
        assert_eq!(last.isolated_mask, 0b010);
        // The fused rate is the BLUE of the two gyros left: their mean.
        assert!(
            fused_err.iter().all(|e| e.abs() < 1e-9),
            "{:?}",
            &fused_err[..3]
        );
        assert!(last.drift_dps[1].is_nan() && !last.drift_dps[0].is_nan());
    }
}
