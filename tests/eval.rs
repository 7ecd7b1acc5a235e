//! The evaluation on a short run: the metric names, and the claims the README makes.

mod common;

#[test]
fn eval_json_has_every_metric_and_the_bounds() {
    let out = common::bin()
        .args([
            "eval",
            "--scenario",
            "ramp",
            "--seconds",
            "6",
            "--trials",
            "1",
            "--json",
        ])
        .output()
        .unwrap();
    common::assert_ok(&out);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let sc = &v["scenarios"][0];
    assert_eq!(sc["scenario"]["name"], "ramp");
    let rows = sc["rows"].as_array().unwrap();
    let names: Vec<&str> = rows
        .iter()
        .map(|r| r["estimator"].as_str().unwrap())
        .collect();
    assert_eq!(
        names,
        [
            "mean",
            "blue",
            "paper-static",
            "paper-dynamic",
            "optimal",
            "adaptive",
            "rts",
            "wavelet",
            "optimal-default"
        ]
    );
    for key in [
        "rms_error_dph",
        "bias_stability_1s_dph",
        "bias_stability_10s_dph",
        "paper_drift_dph",
        "arw_dpsh",
        "bias_instability_dph",
        "rrw_dphsh",
        "bandwidth_hz",
        "step_lag_s",
        "dc_gain",
        "mean_nees",
    ] {
        assert!(rows[0]["metrics"].get(key).is_some(), "missing {key}");
    }
    assert!(sc["bounds"]["blue_sigma_dph"].as_f64().unwrap() > 0.0);
    assert!(sc["bounds"]["optimal_sigma_dph"].as_f64().unwrap() > 0.0);
    let metric = |est: &str, key: &str| {
        rows.iter().find(|r| r["estimator"] == est).unwrap()["metrics"][key]
            .as_f64()
            .unwrap()
    };
    // On the ramp the optimal filter beats the plain mean (it can average over time).
    assert!(metric("optimal", "rms_error_dph") < 0.5 * metric("mean", "rms_error_dph"));
    // Every estimator but the paper's static filter has a dc gain of 1 within 1 %.
    for est in [
        "mean",
        "blue",
        "paper-dynamic",
        "optimal",
        "adaptive",
        "rts",
        "wavelet",
    ] {
        let g = metric(est, "dc_gain");
        assert!((g - 1.0).abs() < 0.01, "{est}: dc gain {g}");
    }
    assert!(metric("paper-static", "dc_gain") < 0.5);
    // The tuned jerk PSD is in the JSON and the table; on a ramp (no jerk) the tuning reaches
    // zero, the exact model, rather than stopping at the grid's lowest non-zero value.
    let jerk =
        |est: &str| rows.iter().find(|r| r["estimator"] == est).unwrap()["jerk_psd"].as_f64();
    for est in ["paper-dynamic", "optimal", "rts"] {
        assert_eq!(jerk(est), Some(0.0), "{est}");
    }
    assert_eq!(jerk("mean"), None);
    let table = common::bin()
        .args([
            "eval",
            "--scenario",
            "ramp",
            "--seconds",
            "6",
            "--trials",
            "1",
        ])
        .output()
        .unwrap();
    common::assert_ok(&table);
    let text = String::from_utf8_lossy(&table.stdout);
    let optimal = text.lines().find(|l| l.starts_with("optimal ")).unwrap();
    assert_eq!(optimal.split_whitespace().nth(1), Some("0"), "{optimal}");
}

/// Where the truth is the optimal filter's own model, its sigma tells the truth (mean NEES of
/// the rate within 20 % of 1) and it beats the plain mean.
#[test]
fn optimal_is_consistent_where_the_truth_is_its_model() {
    let out = common::bin()
        .args([
            "eval",
            "--scenario",
            "matched",
            "--seconds",
            "20",
            "--trials",
            "2",
            "--json",
        ])
        .output()
        .unwrap();
    common::assert_ok(&out);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let rows = v["scenarios"][0]["rows"].as_array().unwrap();
    let metric = |est: &str, key: &str| {
        rows.iter().find(|r| r["estimator"] == est).unwrap()["metrics"][key]
            .as_f64()
            .unwrap()
    };
    for est in ["optimal", "rts"] {
        let nees = metric(est, "mean_nees");
        assert!((0.8..=1.2).contains(&nees), "{est}: mean NEES {nees}");
    }
    assert!(metric("optimal", "rms_error_dph") < 0.5 * metric("mean", "rms_error_dph"));
    assert!(metric("rts", "rms_error_dph") < metric("optimal", "rms_error_dph"));
    // The adaptive filter, untuned, within 10 % of the joint filter given the true PSD; its
    // sigma honest too.
    assert!(metric("adaptive", "rms_error_dph") < 1.1 * metric("optimal", "rms_error_dph"));
    let nees = metric("adaptive", "mean_nees");
    assert!((0.8..=1.2).contains(&nees), "adaptive: mean NEES {nees}");
}

/// `eval --json` for one scenario: estimator -> its metrics.
fn scenario_rows(
    scenario: &str,
    seconds: &str,
    trials: &str,
) -> std::collections::HashMap<String, serde_json::Value> {
    let out = common::bin()
        .args([
            "eval",
            "--scenario",
            scenario,
            "--seconds",
            seconds,
            "--trials",
            trials,
            "--json",
        ])
        .output()
        .unwrap();
    common::assert_ok(&out);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    v["scenarios"][0]["rows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            (
                r["estimator"].as_str().unwrap().to_string(),
                r["metrics"].clone(),
            )
        })
        .collect()
}

/// Issue 19's bar for `adaptive`, under its one default tuning: within 10 % of the best live
/// filter tuned for each scenario alone (`optimal`, `paper-dynamic`), and at least 2x better
/// than `optimal` under its default tuning where the motion changes (rest-step, ramp, cycle).
#[test]
fn adaptive_follows_rest_and_motion_with_one_tuning() {
    for (scenario, beats_default) in [
        ("rest-step", true),
        ("ramp", true),
        ("cycle", true),
        ("sine", false),
    ] {
        let rows = scenario_rows(scenario, "20", "2");
        let rms = |est: &str| rows[est]["rms_error_dph"].as_f64().unwrap();
        let best = rms("optimal").min(rms("paper-dynamic"));
        let a = rms("adaptive");
        assert!(a <= 1.1 * best, "{scenario}: adaptive {a} vs tuned {best}");
        if beats_default {
            let d = rms("optimal-default");
            assert!(
                d >= 2.0 * a,
                "{scenario}: adaptive {a} vs optimal-default {d}"
            );
        }
    }
}

/// The adaptive filter's sigma is honest at rest and across a step: mean NEES of the rate
/// within 20 % of 1 over 30 short trials (with few trials the slowly wandering error at rest
/// scatters this figure).
#[test]
fn adaptive_sigma_is_honest_over_many_trials() {
    for scenario in ["rest-step", "cycle"] {
        let rows = scenario_rows(scenario, "10", "30");
        let nees = rows["adaptive"]["mean_nees"].as_f64().unwrap();
        assert!((0.8..=1.2).contains(&nees), "{scenario}: mean NEES {nees}");
    }
}

/// Issue 19's bar for temperature: over a 40 degC chamber ramp at rest, the fused rate
/// compensated with the coefficients `calibrate --temperature`'s fit finds on a ramp of its
/// own has at most a fifth of the uncompensated rms error, for the mean and for `run`'s
/// default estimator; the fitted slopes' intervals hold the truth.
#[test]
fn temperature_compensation_cuts_the_ramp_error_at_least_fivefold() {
    let out = common::bin()
        .args(["eval", "--scenario", "thermal", "--trials", "3", "--json"])
        .output()
        .unwrap();
    common::assert_ok(&out);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["scenarios"].as_array().unwrap().len(), 0);
    let t = &v["thermal"];
    assert_eq!(t["temperature"], "ramp:5,45,40");
    let rows = t["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 2);
    for r in rows {
        let f = |k: &str| r[k].as_f64().unwrap();
        let (un, comp, best) = (
            f("rms_uncompensated_dph"),
            f("rms_compensated_dph"),
            f("rms_true_coefficients_dph"),
        );
        assert!(comp <= un / 5.0, "{}: {comp} vs {un} deg/h", r["estimator"]);
        assert!(best <= comp * 1.01, "{}: {best} vs {comp}", r["estimator"]);
    }
    let fitted = t["coefficients_fitted"].as_u64().unwrap();
    assert_eq!(fitted, 9);
    assert!(t["bias_slopes_covered"].as_u64().unwrap() >= 7, "{t}");
}
