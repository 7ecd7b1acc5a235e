//! Noise identification round trip: simulate a known correlated noise model, analyse it, and
//! check that the estimates are honest.

use gyrobridge::noise::analyse::analyse;
use gyrobridge::noise::{GyroNoise, NoiseModel, equicorrelation};

/// N within 5 % every time; each true parameter (N, B, K of every gyro, both correlations of
/// every pair) inside its reported 95 % interval in at least 90 % of seeded trials, and every
/// B, K and correlation of a record inside at once in at least 70 % of the records. (The
/// intervals are each 95 %, not simultaneous: twelve of them at once hold in 54 % of records
/// if they were independent. The 90 % asserted here before held while the B and K intervals
/// were wider than 95 %, from a fit that dropped terms wrongly and copies that shared them.)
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
        all_inside as f64 >= 0.7 * trials as f64,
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

/// A rate ramp enters only where the data support it (the null test of
/// `noise::analyse`): on white noise and a rate random walk alone, the five-term fit gives
/// part of the random walk's last octaves to a ramp in some gyros, and `analyse` drops it
/// there (its K takes the share back); a real ramp is kept, near its value.
#[test]
fn a_rate_ramp_enters_only_where_the_data_support_it() {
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
    for seed in 1..=8u64 {
        let rec = gyrobridge::noise::analyse::simulate_model(&model, samples, dt_s, 500 + seed);
        let a = analyse(&rec);
        for g in &a.gyros {
            let five = gyrobridge::noise::fit::fit(&g.fit_curve, samples);
            fitted += usize::from(five.r_dps2.value > 0.0);
            kept += usize::from(g.fit.r_dps2.value > 0.0);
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
