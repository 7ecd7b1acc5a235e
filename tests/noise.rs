//! Noise identification round trip: simulate a known correlated noise model, analyse it, and
//! check that the estimates are honest.

use gyrobridge::noise::analyse::analyse;
use gyrobridge::noise::{GyroNoise, NoiseModel, equicorrelation};
use rand::{Rng, SeedableRng};

/// N within 5 % every time; each true parameter (N, B, K of every gyro, both correlations of
/// every pair) inside its reported 95 % interval in at least 90 % of seeded trials, and every
/// B, K and correlation of a record inside at once in at least 60 % of the records. (The
/// intervals are each 95 %, not simultaneous: twelve of them at once hold in 54 % of records
/// if they were independent, 67 % at the 3.3 % miss rate per interval seen here. The 90 %
/// asserted here once held while the B and K intervals were wider than 95 %, from a fit that
/// dropped terms wrongly and copies that shared them; 70 % held until quantisation entered
/// only where its interval excludes 0, which reads 13 of 20.)
#[test]
fn allan_round_trip_intervals_cover_the_truth() {
    let (arw, bi, rrw, rho_w, rho_d) = (0.3, 4.6, 30.0, 0.3, 0.5);
    let mut model = NoiseModel::uniform(
        3,
        GyroNoise {
            arw_dpsh: arw,
            bias_instability_dph: bi,
            rrw_dphsh: rrw,
            ..Default::default()
        },
    );
    model.white_correlation = equicorrelation(3, rho_w);
    model.drift_correlation = equicorrelation(3, rho_d);
    let trials = 20u64;
    // One hour at 20 Hz per trial.
    let (samples, dt_s) = (72_000, 0.05);
    let mut inside = [0usize; 5];
    let mut counted = [0usize; 5];
    // Trials in which every B, K and correlation is inside its interval.
    let mut all_inside = 0;
    let mut taus = vec![];
    for seed in 1..=trials {
        let before = (
            inside[1] + inside[2] + inside[3] + inside[4],
            counted[1] + counted[2] + counted[3] + counted[4],
        );
        let rec = gyrobridge::noise::analyse::simulate_model(&model, samples, dt_s, 1000 + seed);
        let a = analyse(&rec);
        assert_eq!(a.bootstrap, 20);
        // The file's Gauss-Markov correlation time of B: the middle (log scale) of the
        // fitted curve's flat region, from white noise meeting the floor to the RRW rising
        // above it (or a tenth of the record), over 1.8926.
        for (g, f) in a.gyros.iter().zip(&a.model().gyros) {
            assert_eq!(
                f.bias_instability_tau_s.is_some(),
                f.bias_instability_dph > 0.0,
                "a correlation time exactly where B is fitted"
            );
            let Some(tau) = f.bias_instability_tau_s else {
                continue;
            };
            let (n, floor, k) = (
                g.fit.n_dpss.value,
                0.664 * g.fit.b_dps.value,
                g.fit.k_dpss.value,
            );
            let end = samples as f64 * dt_s / 10.0;
            let tau_2 = if k > 0.0 {
                3.0 * (floor / k).powi(2)
            } else {
                end
            }
            .min(end);
            let tau_1 = (n / floor).powi(2).min(tau_2);
            let want = (tau_1 * tau_2).sqrt() / 1.8926;
            assert!((tau / want - 1.0).abs() < 1e-12, "{tau} vs {want}");
            if k > 0.0 {
                taus.push(tau);
            }
        }
        for g in &a.gyros {
            let n = g.fit.n_dpss.value * 60.0;
            assert!((n / arw - 1.0).abs() < 0.05, "seed {seed}: N {n}");
            for (k, (p, truth)) in [
                (g.fit.n_dpss, arw / 60.0),
                (g.fit.b_dps, bi / 3600.0),
                (g.fit.k_dpss, rrw / 216_000.0),
            ]
            .into_iter()
            .enumerate()
            {
                counted[k] += 1;
                inside[k] += usize::from(p.covers(truth));
            }
        }
        for p in &a.pairs {
            for (k, (c, truth)) in [(p.white, rho_w), (p.drift, rho_d)].into_iter().enumerate() {
                counted[3 + k] += 1;
                inside[3 + k] += usize::from(c.covers(truth));
            }
        }
        let after = (
            inside[1] + inside[2] + inside[3] + inside[4],
            counted[1] + counted[2] + counted[3] + counted[4],
        );
        all_inside += usize::from(after.0 - before.0 == after.1 - before.1);
    }
    eprintln!("trials with every B, K and correlation inside: {all_inside}/{trials}");
    // The truth's: sqrt(tau_1 tau_2) = sqrt(3) N / K (N in deg/sqrt(s), K in deg/s/sqrt(s)):
    // 62 s, over 1.8926.
    let true_tau_s = 3f64.sqrt() * (arw / 60.0) / (rrw / 216_000.0) / 1.8926;
    taus.sort_by(f64::total_cmp);
    let median = taus[taus.len() / 2];
    eprintln!(
        "Gauss-Markov correlation time where K is fitted ({} gyros): median {median:.1} s, \
         the truth's {true_tau_s:.1} s (the fitted K's low bias moves it up)",
        taus.len()
    );
    assert!(
        (0.67..1.5).contains(&(median / true_tau_s)),
        "median {median} s vs {true_tau_s} s: {taus:?}"
    );
    for (k, name) in ["N", "B", "K", "white rho", "drift rho"].iter().enumerate() {
        eprintln!(
            "{name}: {}/{} inside their 95 % intervals",
            inside[k], counted[k]
        );
    }
    assert!(
        all_inside as f64 >= 0.6 * trials as f64,
        "every B, K and correlation inside in only {all_inside} of {trials} trials"
    );
    for (k, name) in ["N", "B", "K", "white rho", "drift rho"].iter().enumerate() {
        let share = inside[k] as f64 / counted[k] as f64;
        assert!(
            share >= 0.9,
            "{name}: only {share:.2} of the intervals cover the truth"
        );
    }
}

/// A rate ramp and quantisation enter only where the data support them (`noise::analyse`:
/// the ramp by the null test, Q where its interval excludes 0): on white noise and a rate
/// random walk alone, the five-term fit gives part of the random walk's last octaves to a
/// ramp in some gyros, and `analyse` drops it there (its K takes the share back); a real
/// ramp, and a real quantisation, are kept near their values.
#[test]
fn a_ramp_and_quantisation_enter_only_where_the_data_support_them() {
    let model = NoiseModel::uniform(
        3,
        GyroNoise {
            arw_dpsh: 0.3,
            rrw_dphsh: 30.0,
            ..Default::default()
        },
    );
    let (samples, dt_s) = (72_000, 0.05);
    let (mut fitted, mut kept) = (0, 0);
    let (mut q_fitted, mut q_kept) = (0, 0);
    for seed in 1..=8u64 {
        let rec = gyrobridge::noise::analyse::simulate_model(&model, samples, dt_s, 500 + seed);
        let a = analyse(&rec);
        for g in &a.gyros {
            let five = gyrobridge::noise::fit::fit(&g.fit_curve, samples);
            fitted += usize::from(five.r_dps2.value > 0.0);
            kept += usize::from(g.fit.r_dps2.value > 0.0);
            q_fitted += usize::from(five.q_deg.value > 0.0);
            q_kept += usize::from(g.fit.q_deg.value > 0.0);
        }
    }
    eprintln!("no ramp: the five-term fit has one in {fitted} of 24 gyros, the analysis in {kept}");
    assert!(
        fitted >= 3,
        "the five-term fit found a ramp in only {fitted} gyros"
    );
    assert!(
        kept * 4 <= fitted,
        "{kept} of the {fitted} unsupported ramps kept"
    );
    eprintln!(
        "no quantisation: the five-term fit has it in {q_fitted} of 24 gyros, the analysis in {q_kept}"
    );
    assert!(
        q_kept * 4 <= q_fitted.max(1),
        "{q_kept} of {q_fitted} unsupported Q kept"
    );
    // Quantisation of the angle in steps of 0.01 deg (Q = 0.01 / sqrt(12) deg): the rate
    // is the quantised angle's difference over the period. The angle moves less than a step
    // per sample here, so a uniform dither is added before the rounding and taken off after
    // (subtractive dither: the errors are then independent and uniform, the white
    // quantisation noise of IEEE 952). Kept, near its value.
    let (step_deg, q_true) = (0.01, 0.01 / 12f64.sqrt());
    let mut dither = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    for seed in 1..=2u64 {
        let mut rec = gyrobridge::noise::analyse::simulate_model(&model, samples, dt_s, 700 + seed);
        for c in &mut rec.channels {
            let (mut angle, mut shown) = (0.0f64, 0.0f64);
            for v in c.iter_mut() {
                angle += *v * dt_s;
                let u = dither.random_range(-0.5..0.5) * step_deg;
                let q = ((angle + u) / step_deg).round() * step_deg - u;
                *v = (q - shown) / dt_s;
                shown = q;
            }
        }
        for g in &analyse(&rec).gyros {
            let q = g.fit.q_deg.value;
            eprintln!("seed {seed}: Q {q:.3e} deg");
            assert!(
                (q / q_true - 1.0).abs() < 0.05,
                "seed {seed}: Q {q} deg for {q_true}"
            );
        }
    }
    // A ramp of 3e-5 deg/s^2 (0.11 deg/s over the hour): above the random walk from about
    // 20 s on.
    let ramp_dps2 = 3e-5;
    for seed in 1..=3u64 {
        let mut rec = gyrobridge::noise::analyse::simulate_model(&model, samples, dt_s, 600 + seed);
        for c in &mut rec.channels {
            for (k, v) in c.iter_mut().enumerate() {
                *v += ramp_dps2 * k as f64 * dt_s;
            }
        }
        let a = analyse(&rec);
        for g in &a.gyros {
            let r = g.fit.r_dps2.value;
            eprintln!("seed {seed}: ramp {r:.3e} deg/s^2");
            assert!(
                (r / ramp_dps2 - 1.0).abs() < 0.3,
                "seed {seed}: ramp {r} deg/s^2 for {ramp_dps2}"
            );
        }
    }
}
