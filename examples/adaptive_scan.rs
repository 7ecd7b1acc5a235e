//! The adaptive (IMM) filter against the tuned joint filter in every eval scenario: rms error
//! (deg/h, mean over 3 trials) and mean NEES of `adaptive` under the given switch rate and
//! jerk-PSD ladder, beside `optimal` tuned for that scenario alone and under its default.
//!
//! `cargo run --release --example adaptive_scan -- [SWITCH_HZ [PSD,PSD,...]] [SCENARIO]`

use gyrobridge::estimate::{self, Adaptive, AdaptiveConfig, Estimator, Tuning};
use gyrobridge::eval;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let switch: f64 = args.get(1).map_or(estimate::DEFAULT_SWITCH_RATE_HZ, |s| {
        s.parse().expect("switch rate")
    });
    let psds: Vec<f64> = args
        .get(2)
        .map_or(estimate::DEFAULT_JERK_PSDS.to_vec(), |s| {
            s.split(',').map(|v| v.parse().expect("psd")).collect()
        });
    let only = args.get(3).cloned();
    let base = Tuning::default();
    for sc in eval::scenarios(1000.0, 30.0, 0.0, None) {
        if only.as_ref().is_some_and(|o| *o != sc.name) {
            continue;
        }
        let noise = sc.assumed_noise();
        let base = eval::scenario_tuning(&sc, &base);
        let recs: Vec<eval::Record> = (1..=3)
            .map(|s| eval::simulate(&sc, s, true, None))
            .collect();
        let rms = |name: &str, t: &Tuning| -> (f64, f64) {
            let mut r = 0.0;
            let mut nees = 0.0;
            for rec in &recs {
                let out = eval::run(name, &noise, t, rec).expect("runs");
                let m = eval::error_metrics(&out, rec, sc.warmup_s, sc.is_static);
                r += m.rms_error_dph / 3.0;
                nees += m.mean_nees.unwrap_or(f64::NAN) / 3.0;
            }
            (r, nees)
        };
        let q = sc
            .jerk_psd_true
            .unwrap_or_else(|| eval::tune_jerk("optimal", &sc, &base));
        let tuned = rms(
            "optimal",
            &Tuning {
                jerk_psd: q,
                ..base.clone()
            },
        );
        let default = rms("optimal", &base);
        let cfg = AdaptiveConfig {
            jerk_psds: psds.clone(),
            switch_rate_hz: switch,
            ..AdaptiveConfig::from_tuning(&base)
        };
        let t0 = std::time::Instant::now();
        let (mut r, mut nees, mut steps) = (0.0, 0.0, 0usize);
        let mut last_mu = vec![];
        for rec in &recs {
            let mut f = Adaptive::new(&noise, &cfg).expect("builds");
            let n = rec.channels.len();
            let mut out = eval::Output {
                rate_dps: vec![],
                sigma_dps: vec![],
            };
            let mut row = vec![0.0; n];
            for k in 0..rec.truth_dps.len() {
                for (i, v) in row.iter_mut().enumerate() {
                    *v = rec.channels[i][k];
                }
                let e = f.update(k as f64 * rec.dt_s, &row);
                out.rate_dps.push(e.rate_dps);
                out.sigma_dps.push(e.rate_sigma_dps);
            }
            steps += rec.truth_dps.len();
            if std::env::var("TRACE").is_ok() {
                let o = eval::run(
                    "optimal",
                    &noise,
                    &Tuning {
                        jerk_psd: q,
                        ..base.clone()
                    },
                    rec,
                )
                .expect("runs");
                let per = (1.0 / rec.dt_s) as usize;
                for (sec, (a, b)) in out
                    .rate_dps
                    .chunks(per)
                    .zip(o.rate_dps.chunks(per))
                    .enumerate()
                {
                    let t = &rec.truth_dps[sec * per..sec * per + a.len()];
                    let ra = (a.iter().zip(t).map(|(x, y)| (x - y).powi(2)).sum::<f64>()
                        / a.len() as f64)
                        .sqrt()
                        * 3600.0;
                    let rb = (b.iter().zip(t).map(|(x, y)| (x - y).powi(2)).sum::<f64>()
                        / a.len() as f64)
                        .sqrt()
                        * 3600.0;
                    println!("  t {sec:>4} s: adaptive {ra:>9.3} optimal {rb:>9.3}");
                }
            }
            last_mu = f.mode_probabilities();
            let m = eval::error_metrics(&out, rec, sc.warmup_s, sc.is_static);
            r += m.rms_error_dph / 3.0;
            nees += m.mean_nees.unwrap_or(f64::NAN) / 3.0;
        }
        let ns = t0.elapsed().as_nanos() as f64 / steps as f64;
        println!(
            "{:<12} adaptive {:>9.3} (nees {:>5.2}, {:>6.0} ns/sample) | optimal tuned q={:<6.0e} {:>9.3} (nees {:>5.2}) | default {:>9.3} | ratio to tuned {:.3}, default/adaptive {:.2} | mu {:?}",
            sc.name,
            r,
            nees,
            ns,
            q,
            tuned.0,
            tuned.1,
            default.0,
            r / tuned.0,
            default.0 / r,
            last_mu
                .iter()
                .map(|m| format!("{m:.1e}"))
                .collect::<Vec<_>>()
        );
    }
}
