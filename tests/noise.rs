//! Noise identification round trip: simulate a known correlated noise model, analyse it, and
//! check that the estimates are honest.

use gyrobridge::noise::analyse::analyse;
use gyrobridge::noise::{GyroNoise, NoiseModel, equicorrelation};

/// N within 5 % every time; each true parameter (N, B, K of every gyro, both correlations of
/// every pair) inside its reported 95 % interval in at least 90 % of seeded trials, and every
/// B, K and correlation of a record inside at once in at least 90 % of the records.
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
    for seed in 1..=trials {
        let before = (
            inside[1] + inside[2] + inside[3] + inside[4],
            counted[1] + counted[2] + counted[3] + counted[4],
        );
        let rec = gyrobridge::noise::analyse::simulate_model(&model, samples, dt_s, 1000 + seed);
        let a = analyse(&rec);
        assert_eq!(a.bootstrap, 20);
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
    for (k, name) in ["N", "B", "K", "white rho", "drift rho"].iter().enumerate() {
        eprintln!(
            "{name}: {}/{} inside their 95 % intervals",
            inside[k], counted[k]
        );
    }
    assert!(
        all_inside as f64 >= 0.9 * trials as f64,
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
