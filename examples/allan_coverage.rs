//! Coverage of the Allan analysis' reported intervals: simulate a known noise model (with
//! correlation) over seeded trials, analyse each, count how often each true parameter lies
//! inside its reported 95 % interval. Usage: allan_coverage [TRIALS] [SECONDS] [RATE_HZ] [RRW]
//! [FRESH]: with FRESH 1 each trial's bootstrap copies have seeds of their own (`allan`'s
//! default seed 1 draws the same 20 copy streams in every trial, so the trials' intervals are
//! not independent, and copy `s - 1` of trial `s` can draw the record's own stream).

use gyrobridge::noise::analyse::{Options, analyse_with};
use gyrobridge::noise::csv::RateRecord;
use gyrobridge::noise::{GyroNoise, NoiseModel};
use gyrobridge::sim::Profile;

fn main() {
    let arg = |i: usize, d: f64| std::env::args().nth(i).map_or(d, |s| s.parse().unwrap());
    let trials = arg(1, 20.0) as u64;
    let seconds = arg(2, 3600.0);
    let rate_hz = arg(3, 100.0);
    let truth = [0.3, 4.6, arg(4, 30.0), 0.3, 0.5];
    let fresh = arg(5, 0.0) != 0.0;
    let g = GyroNoise {
        arw_dpsh: truth[0],
        bias_instability_dph: truth[1],
        rrw_dphsh: truth[2],
        ..Default::default()
    };
    let mut model = NoiseModel::uniform(3, g);
    model.white_correlation = gyrobridge::noise::equicorrelation(3, 0.3);
    model.drift_correlation = gyrobridge::noise::equicorrelation(3, 0.5);
    let sc = gyrobridge::eval::Scenario {
        name: "coverage".into(),
        description: String::new(),
        gyros: 3,
        rate_hz,
        seconds,
        warmup_s: 0.0,
        true_rho: 0.3,
        is_static: true,
        profile: Profile::Static(0.0),
        noise: model,
        jerk_psd_true: None,
    };
    let mut hits = [0u64; 5];
    let names = ["N", "B", "K", "rho_white", "rho_drift"];
    for seed in 1..=trials {
        let rec = gyrobridge::eval::simulate(&sc, seed, false, None);
        let rr = RateRecord {
            names: vec!["a".into(), "b".into(), "c".into()],
            dt_s: rec.dt_s,
            channels: rec.channels,
        };
        let opts = Options {
            seed: if fresh { 1_000_003 * seed } else { 1 },
            ..Options::default()
        };
        let a = analyse_with(&rr, &opts, &|| {});
        let f = &a.gyros[0].fit;
        let (pw, pd) = (a.pairs[0].white, a.pairs[0].drift);
        let c = [
            f.n_dpss.covers(truth[0] / 60.0),
            f.b_dps.covers(truth[1] / 3600.0),
            f.k_dpss.covers(truth[2] / 216_000.0),
            pw.covers(truth[3]),
            pd.covers(truth[4]),
        ];
        println!(
            "seed {seed}: N {:.4} [{:.4} {:.4}] B {:.3} [{:.3} {:.3}] K {:.2} [{:.2} {:.2}] rho_w {:.3} [{:.3} {:.3}] rho_d {:.3} [{:.3} {:.3}]",
            f.n_dpss.value * 60.0,
            f.n_dpss.lo * 60.0,
            f.n_dpss.hi * 60.0,
            f.b_dps.value * 3600.0,
            f.b_dps.lo * 3600.0,
            f.b_dps.hi * 3600.0,
            f.k_dpss.value * 216_000.0,
            f.k_dpss.lo * 216_000.0,
            f.k_dpss.hi * 216_000.0,
            pw.value,
            pw.lo,
            pw.hi,
            pd.value,
            pd.lo,
            pd.hi,
        );
        for (h, ok) in hits.iter_mut().zip(c) {
            *h += u64::from(ok);
        }
    }
    for (n, h) in names.iter().zip(hits) {
        println!("{n}: {h}/{trials} inside");
    }
}
