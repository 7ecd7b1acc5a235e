//! `gyrobridge eval`: the paper's experiments, every estimator, honest metrics.

use crate::estimate::Tuning;
use crate::eval::thermal::ThermalResult;
use crate::eval::{self, RhoPoint, ScenarioResult};
use anyhow::Context;
use clap::Args;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// `eval` arguments.
#[derive(Args, Debug)]
pub struct EvalArgs {
    /// Scenario: paper-static, sine, rest-step, ramp, cycle, matched, drift, thermal (the
    /// temperature row: a chamber ramp without and with compensation), or all.
    #[arg(long, default_value = "all")]
    pub scenario: String,
    /// Sample rate of the simulated gyros, Hz.
    #[arg(long, default_value_t = 1000.0, value_parser = super::values::positive)]
    pub rate: f64,
    /// Length of each trial, s.
    #[arg(long, default_value_t = 30.0, value_parser = super::values::seconds)]
    pub seconds: f64,
    /// Monte-Carlo trials (seeds 1 ..= N).
    #[arg(long, default_value_t = 3)]
    pub trials: u64,
    /// True correlation of the gyros' white noise (the paper's gyros were separate devices: 0).
    #[arg(long, default_value_t = 0.0, value_parser = super::values::correlation)]
    pub true_rho: f64,
    /// The paper's assumed rho for paper-static and paper-dynamic (its best: 0.5).
    #[arg(long, default_value_t = 0.5, value_parser = super::values::correlation)]
    pub paper_rho: f64,
    /// Noise-model file (as `allan --model` writes it) for every scenario instead of the
    /// paper's gyros.
    #[arg(long, value_name = "FILE")]
    pub noise_model: Option<PathBuf>,
    /// Print everything as one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Also write CSV files and SVG plots into this folder.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

fn num(x: f64, digits: usize) -> String {
    if x != 0.0 && x.abs() < 0.5 * 10f64.powi(-(digits as i32)) {
        format!("{x:.2e}")
    } else {
        format!("{x:.digits$}")
    }
}

fn opt(v: Option<f64>, digits: usize) -> String {
    match v {
        Some(x) if x.is_finite() => num(x, digits),
        Some(_) => "nan".into(),
        None => "-".into(),
    }
}

fn table(r: &ScenarioResult) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "\n== {} ({} trials of {} s): {}",
        r.scenario.name, r.trials, r.scenario.seconds, r.scenario.description
    );
    let _ = writeln!(
        s,
        "{:<15} {:>9} {:>13} {:>15} {:>12} {:>12} {:>9} {:>9} {:>10} {:>12} {:>10} {:>8} {:>9}",
        "estimator",
        "jerk_psd",
        "rms_error_dph",
        "paper_drift_dph",
        "bias_stab_1s",
        "bias_stab_10s",
        "arw_dpsh",
        "bi_dph",
        "rrw_dphsh",
        "bandwidth_hz",
        "step_lag_s",
        "dc_gain",
        "mean_nees"
    );
    for row in &r.rows {
        let m = &row.metrics;
        let _ = writeln!(
            s,
            "{:<15} {:>9} {:>13} {:>15} {:>12} {:>12} {:>9} {:>9} {:>10} {:>12} {:>10} {:>8} {:>9}",
            row.estimator,
            row.jerk_psd.map_or("-".into(), |q| if q == 0.0 {
                "0".into()
            } else {
                format!("{q:.0e}")
            }),
            num(m.rms_error_dph, 3),
            num(m.paper_drift_dph, 3),
            opt(m.bias_stability_1s_dph, 3),
            opt(m.bias_stability_10s_dph, 3),
            opt(m.arw_dpsh, 4),
            opt(m.bias_instability_dph, 3),
            opt(m.rrw_dphsh, 2),
            m.bandwidth_hz.map_or("<0.01".into(), |b| format!("{b:.3}")),
            opt(m.step_lag_s, 3),
            opt(m.dc_gain, 4),
            opt(m.mean_nees, 2)
        );
    }
    if r.rows.iter().any(|row| row.jerk_psd == Some(0.0)) {
        let _ = writeln!(
            s,
            "jerk_psd (deg/s^3)^2/Hz, tuned on a seed of its own from 0 and 1e-8..1e16; 0: a rate with no jerk (at rest, a ramp) is best followed with no motion noise at all"
        );
    }
    let _ = writeln!(
        s,
        "bounds: one-sample BLUE sigma {:.3} deg/h; optimal filter's own sigma at the end {:.3} deg/h",
        r.bounds.blue_sigma_dph, r.bounds.optimal_sigma_dph
    );
    if let Some(b) = r.bounds.drift_bound_dph {
        let _ = writeln!(
            s,
            "drift bound (Vaccaro and Zaki): the best fixed linear combination's own rate random \
             walk, rms over the run {b:.3} deg/h (a filter that also uses the rate being constant \
             at rest can go below it)"
        );
    }
    s
}

fn thermal_table(r: &ThermalResult) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "\n== {} ({} trials of {} s): {}",
        r.scenario.name, r.trials, r.scenario.seconds, r.scenario.description
    );
    let _ = writeln!(
        s,
        "{:<15} {:>21} {:>19} {:>25} {:>7}",
        "estimator",
        "rms_uncompensated_dph",
        "rms_compensated_dph",
        "rms_true_coefficients_dph",
        "ratio"
    );
    for row in &r.rows {
        let _ = writeln!(
            s,
            "{:<15} {:>21} {:>19} {:>25} {:>7}",
            row.estimator,
            num(row.rms_uncompensated_dph, 1),
            num(row.rms_compensated_dph, 3),
            num(row.rms_true_coefficients_dph, 3),
            num(row.ratio, 4)
        );
    }
    let _ = writeln!(
        s,
        "compensated: with the coefficients calibrate --temperature fits on a ramp of its own \
         (--temperature {}, {} s blocks), applied as the bridge applies them; the true \
         temperature bias at the ramp's ends {} deg/h rms; the fitted bias slopes' 95 % \
         intervals held the truth for {} of {} gyros",
        r.temperature,
        eval::thermal::THERMAL_BLOCK_S,
        num(r.rms_true_bias_at_ends_dph, 0),
        r.bias_slopes_covered,
        r.coefficients_fitted
    );
    s
}

fn verdict(results: &[ScenarioResult], sweep: &[RhoPoint]) -> String {
    let mut s = String::from("\n== what the paper's numbers mean here\n");
    // Every scenario that ran, in eval's order.
    let names: Vec<&str> = results.iter().map(|r| r.scenario.name.as_str()).collect();
    let row = |sc: &str, est: &str| {
        results
            .iter()
            .find(|r| r.scenario.name == sc)
            .and_then(|r| r.rows.iter().find(|x| x.estimator == est))
    };
    if let Some(r) = row("paper-static", "paper-static") {
        let m = &r.metrics;
        let _ = writeln!(
            s,
            "paper-static, as written (rho = 0.5): output spread (paper_drift_dph) {} deg/h \
             (paper: 0.184), rms_error_dph {} deg/h at rest; but its bandwidth is {} Hz and its \
             dc gain {}: a very slow low-pass filter that barely leaves its initial value, which \
             at rest happens to be the truth.",
            num(m.paper_drift_dph, 4),
            num(m.rms_error_dph, 3),
            m.bandwidth_hz.map_or("<0.01".into(), |b| format!("{b:.4}")),
            opt(m.dc_gain, 4)
        );
        for sc in ["sine", "rest-step", "ramp", "cycle"] {
            if let Some(r) = row(sc, "paper-static") {
                let _ = writeln!(
                    s,
                    "  the same filter when the rate moves ({sc}): rms_error_dph {} deg/h.",
                    num(r.metrics.rms_error_dph, 1)
                );
            }
        }
    }
    if let Some(best) = sweep
        .iter()
        .filter(|p| p.paper_drift_dph.is_finite())
        .min_by(|a, b| a.paper_drift_dph.total_cmp(&b.paper_drift_dph))
    {
        let _ = writeln!(
            s,
            "Figure 1 sweep: smallest output spread {} deg/h at rho = {:.2} (paper: 0.5; rms error there {} deg/h).",
            num(best.paper_drift_dph, 4),
            best.rho,
            num(best.rms_error_dph, 3)
        );
    }
    if let Some(r) = row("sine", "paper-dynamic") {
        let _ = writeln!(
            s,
            "paper-dynamic on the 120 Hz sinusoid: paper_drift_dph {:.3} deg/h (paper: 8.89 in its body, 8.98 in its abstract), \
             rms_error_dph {:.3}, bandwidth {} Hz.",
            r.metrics.paper_drift_dph,
            r.metrics.rms_error_dph,
            opt(r.metrics.bandwidth_hz, 2)
        );
    }
    for (sc, est, paper) in [("paper-static", "wavelet", 5.1), ("sine", "wavelet", 15.1)] {
        if let Some(r) = row(sc, est) {
            let _ = writeln!(
                s,
                "wavelet (db4, 6 levels) in {sc}: paper_drift_dph {:.3} deg/h (paper: {paper}).",
                r.metrics.paper_drift_dph
            );
        }
    }
    for sc in names.iter().copied() {
        if let (Some(o), Some(m)) = (row(sc, "optimal"), row(sc, "mean")) {
            let _ = writeln!(
                s,
                "optimal vs mean in {sc}: rms_error_dph {:.3} vs {:.3}{}.",
                o.metrics.rms_error_dph,
                m.metrics.rms_error_dph,
                if o.metrics.rms_error_dph < 0.95 * m.metrics.rms_error_dph {
                    ""
                } else {
                    " (the best white-jerk tuning here is no smoothing at all)"
                }
            );
        }
    }
    for sc in names.iter().copied() {
        let Some(a) = row(sc, "adaptive") else {
            continue;
        };
        // The live filters with a tuning, each tuned for this scenario alone.
        let best = ["optimal", "paper-dynamic"]
            .iter()
            .filter_map(|e| row(sc, e))
            .min_by(|x, y| x.metrics.rms_error_dph.total_cmp(&y.metrics.rms_error_dph));
        let (Some(b), Some(d)) = (best, row(sc, eval::DEFAULT_TUNED)) else {
            continue;
        };
        let _ = writeln!(
            s,
            "adaptive in {sc} (one tuning everywhere): rms_error_dph {:.3}, {:.2}x the best \
             tuned live filter's ({} tuned here alone: {:.3}); {:.2}x better than optimal under \
             its default tuning ({:.3}); mean NEES {}.",
            a.metrics.rms_error_dph,
            a.metrics.rms_error_dph / b.metrics.rms_error_dph,
            b.estimator,
            b.metrics.rms_error_dph,
            d.metrics.rms_error_dph / a.metrics.rms_error_dph,
            d.metrics.rms_error_dph,
            opt(a.metrics.mean_nees, 2)
        );
    }
    if let Some(o) = row("matched", "optimal") {
        let others: Vec<String> = [
            "paper-static",
            "sine",
            "rest-step",
            "ramp",
            "cycle",
            "drift",
        ]
        .iter()
        .filter_map(|sc| row(sc, "optimal").map(|r| (sc, r)))
        .map(|(sc, r)| format!("{sc} {}", opt(r.metrics.mean_nees, 2)))
        .collect();
        let _ = writeln!(
            s,
            "optimal's mean NEES (of the rate, dimension 1) where the truth is its own model \
             (matched): {}; where the motion is not white jerk: {} (1 is honest; where the \
             error wanders slowly, as at rest with jerk_psd 0, a few trials hold few \
             independent errors and this figure scatters: --trials 30 for a firm one).",
            opt(o.metrics.mean_nees, 2),
            others.join(", ")
        );
    }
    s
}

/// The temperature row's lines of the verdict (they follow [`verdict`]'s).
fn thermal_verdict(t: &ThermalResult) -> String {
    let mut s = String::new();
    for row in &t.rows {
        let _ = writeln!(
            s,
            "{} over the temperature ramp: rms_error_dph {} compensated vs {} without: {}x \
             (the fitted coefficients; the true ones give {}).",
            row.estimator,
            num(row.rms_compensated_dph, 3),
            num(row.rms_uncompensated_dph, 1),
            num(row.ratio, 4),
            num(row.rms_true_coefficients_dph, 3)
        );
    }
    s
}

fn svg_line(
    title: &str,
    xs: &[f64],
    series: &[(&str, Vec<f64>)],
    xlabel: &str,
    ylabel: &str,
) -> String {
    let (w, h, l, b) = (640.0, 400.0, 70.0, 50.0);
    let ys: Vec<f64> = series
        .iter()
        .flat_map(|(_, v)| v.iter().copied())
        .filter(|v| v.is_finite() && *v > 0.0)
        .collect();
    let (ymin, ymax) = (
        ys.iter()
            .cloned()
            .fold(f64::INFINITY, f64::min)
            .log10()
            .floor(),
        ys.iter().cloned().fold(0.0, f64::max).log10().ceil(),
    );
    let (xmin, xmax) = (xs[0], xs[xs.len() - 1]);
    let px = |x: f64| l + (x - xmin) / (xmax - xmin) * (w - l - 20.0);
    let py = |y: f64| h - b - (y.log10() - ymin) / (ymax - ymin).max(1e-9) * (h - b - 30.0);
    let colors = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd"];
    let mut s = super::svg::open(w, h, w / 2.0, title);
    let _ = writeln!(
        s,
        "<line x1=\"{l}\" y1=\"{}\" x2=\"{}\" y2=\"{}\" stroke=\"black\"/>",
        h - b,
        w - 20.0,
        h - b
    );
    let _ = writeln!(
        s,
        "<line x1=\"{l}\" y1=\"30\" x2=\"{l}\" y2=\"{}\" stroke=\"black\"/>",
        h - b
    );
    for e in ymin as i32..=ymax as i32 {
        let y = py(10f64.powi(e));
        let _ = writeln!(
            s,
            "<text x=\"{}\" y=\"{}\" text-anchor=\"end\">1e{e}</text>",
            l - 5.0,
            y + 4.0
        );
        let _ = writeln!(
            s,
            "<line x1=\"{l}\" y1=\"{y}\" x2=\"{}\" y2=\"{y}\" stroke=\"#ddd\"/>",
            w - 20.0
        );
    }
    for i in 0..=4 {
        let x = xmin + (xmax - xmin) * i as f64 / 4.0;
        super::svg::xlabel(&mut s, px(x), h - b + 18.0, &format!("{x:.2}"));
    }
    super::svg::xlabel(&mut s, w / 2.0, h - 8.0, xlabel);
    super::svg::ylabel(&mut s, h, ylabel);
    for (k, (name, v)) in series.iter().enumerate() {
        let pts: Vec<String> = xs
            .iter()
            .zip(v)
            .filter(|(_, y)| y.is_finite() && **y > 0.0)
            .map(|(x, y)| format!("{:.1},{:.1}", px(*x), py(*y)))
            .collect();
        let c = colors[k % colors.len()];
        let _ = writeln!(
            s,
            "<polyline fill=\"none\" stroke=\"{c}\" stroke-width=\"2\" points=\"{}\"/>",
            pts.join(" ")
        );
        let _ = writeln!(
            s,
            "<text x=\"{}\" y=\"{}\" fill=\"{c}\">{name}</text>",
            w - 200.0,
            45.0 + 16.0 * k as f64
        );
    }
    super::svg::close(&mut s);
    s
}

fn svg_bars(title: &str, labels: &[String], values: &[f64], ylabel: &str) -> String {
    let xs: Vec<f64> = (0..labels.len()).map(|i| i as f64).collect();
    let (w, h, l, b) = (640.0, 400.0, 70.0, 80.0);
    let vmax = values
        .iter()
        .cloned()
        .filter(|v| v.is_finite())
        .fold(0.0, f64::max)
        .max(1e-12);
    let bw = (w - l - 20.0) / labels.len() as f64;
    let mut s = super::svg::open(w, h, w / 2.0, title);
    for (i, (lab, v)) in labels.iter().zip(values).enumerate() {
        let v = if v.is_finite() { *v } else { 0.0 };
        let bh = v / vmax * (h - b - 40.0);
        let x = l + xs[i] * bw + 4.0;
        let _ = writeln!(
            s,
            "<rect x=\"{x:.1}\" y=\"{:.1}\" width=\"{:.1}\" height=\"{bh:.1}\" fill=\"#1f77b4\"/>",
            h - b - bh,
            bw - 8.0
        );
        let _ = writeln!(
            s,
            "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\">{v:.3}</text>",
            x + bw / 2.0 - 4.0,
            h - b - bh - 4.0
        );
        let _ = writeln!(
            s,
            "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"end\" transform=\"rotate(-35 {:.1} {:.1})\">{lab}</text>",
            x + bw / 2.0,
            h - b + 14.0,
            x + bw / 2.0,
            h - b + 14.0
        );
    }
    super::svg::ylabel(&mut s, h, ylabel);
    super::svg::close(&mut s);
    s
}

/// Error traces on linear axes (errors are signed).
fn svg_traces(title: &str, traces: &[(String, Vec<f64>, Vec<f64>)], keep: &[&str]) -> String {
    let (w, h, l, r, t, b) = (760.0, 420.0, 80.0, 150.0, 40.0, 50.0);
    let chosen: Vec<&(String, Vec<f64>, Vec<f64>)> = traces
        .iter()
        .filter(|x| keep.contains(&x.0.as_str()))
        .collect();
    let all: Vec<f64> = chosen
        .iter()
        .flat_map(|x| x.2.iter().copied())
        .filter(|v| v.is_finite())
        .collect();
    if all.is_empty() || chosen[0].1.is_empty() {
        return String::new();
    }
    let lim = all.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1e-12);
    let (x0, x1) = (chosen[0].1[0], *chosen[0].1.last().expect("non-empty"));
    let px = |x: f64| l + (x - x0) / (x1 - x0).max(1e-12) * (w - l - r);
    let py = |y: f64| t + (lim - y) / (2.0 * lim) * (h - t - b);
    let mut s = super::svg::open(w, h, (w - r + l) / 2.0, title);
    for k in -2..=2 {
        let y = lim * f64::from(k) / 2.0;
        let _ = writeln!(
            s,
            "<line x1=\"{l}\" y1=\"{:.1}\" x2=\"{}\" y2=\"{:.1}\" stroke=\"#ddd\"/><text x=\"{}\" y=\"{:.1}\" text-anchor=\"end\">{}</text>",
            py(y),
            w - r,
            py(y),
            l - 6.0,
            py(y) + 4.0,
            num(y, 2)
        );
    }
    super::svg::xlabel(
        &mut s,
        (w - r + l) / 2.0,
        h - 12.0,
        &format!("time, s ({x0:.1} .. {x1:.1})"),
    );
    super::svg::ylabel(&mut s, h, "error, deg/h");
    let colors = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e"];
    for (k, (name, ts, es)) in chosen.iter().enumerate() {
        let c = colors[k % colors.len()];
        let step = (ts.len() / 800).max(1);
        let pts: Vec<String> = ts
            .iter()
            .zip(es)
            .step_by(step)
            .filter(|(_, e)| e.is_finite())
            .map(|(x, e)| format!("{:.1},{:.1}", px(*x), py(*e)))
            .collect();
        let _ = writeln!(
            s,
            "<polyline fill=\"none\" stroke=\"{c}\" stroke-width=\"1\" points=\"{}\"/>",
            pts.join(" ")
        );
        let _ = writeln!(
            s,
            "<text x=\"{}\" y=\"{}\" fill=\"{c}\">{name}</text>",
            w - r + 10.0,
            t + 16.0 * k as f64 + 10.0
        );
    }
    super::svg::close(&mut s);
    s
}

fn write_files(dir: &Path, results: &[ScenarioResult], sweep: &[RhoPoint]) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let mut csv = String::from(
        "scenario,estimator,jerk_psd,rms_error_dph,paper_drift_dph,bias_stability_1s_dph,bias_stability_10s_dph,arw_dpsh,bias_instability_dph,rrw_dphsh,bandwidth_hz,step_lag_s,dc_gain,mean_nees\n",
    );
    let o = |v: Option<f64>| v.map_or(String::new(), |x| x.to_string());
    for r in results {
        for row in &r.rows {
            let m = &row.metrics;
            let _ = writeln!(
                csv,
                "{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
                r.scenario.name,
                row.estimator,
                o(row.jerk_psd),
                m.rms_error_dph,
                m.paper_drift_dph,
                o(m.bias_stability_1s_dph),
                o(m.bias_stability_10s_dph),
                o(m.arw_dpsh),
                o(m.bias_instability_dph),
                o(m.rrw_dphsh),
                o(m.bandwidth_hz),
                o(m.step_lag_s),
                o(m.dc_gain),
                o(m.mean_nees)
            );
        }
        let labels: Vec<String> = r.rows.iter().map(|x| x.estimator.clone()).collect();
        let values: Vec<f64> = r.rows.iter().map(|x| x.metrics.rms_error_dph).collect();
        let tr = svg_traces(
            &format!("error traces, {} (first trial)", r.scenario.name),
            &r.traces,
            &["mean", "optimal", "paper-dynamic", "wavelet"],
        );
        if !tr.is_empty() {
            std::fs::write(dir.join(format!("errors-{}.svg", r.scenario.name)), tr)?;
        }
        std::fs::write(
            dir.join(format!("rms-{}.svg", r.scenario.name)),
            svg_bars(
                &format!("rms_error_dph, {}", r.scenario.name),
                &labels,
                &values,
                "rms error, deg/h",
            ),
        )?;
    }
    std::fs::write(dir.join("metrics.csv"), csv)?;
    if !sweep.is_empty() {
        let mut c = String::from("rho,paper_drift_dph,rms_error_dph,reduction\n");
        for p in sweep {
            let _ = writeln!(
                c,
                "{},{},{},{}",
                p.rho, p.paper_drift_dph, p.rms_error_dph, p.reduction
            );
        }
        std::fs::write(dir.join("rho-sweep.csv"), c)?;
        let xs: Vec<f64> = sweep.iter().map(|p| p.rho).collect();
        std::fs::write(
            dir.join("rho-sweep.svg"),
            svg_line(
                "paper-static over its assumed rho (the paper's Figure 1)",
                &xs,
                &[
                    (
                        "paper_drift_dph (output spread)",
                        sweep.iter().map(|p| p.paper_drift_dph).collect(),
                    ),
                    (
                        "rms_error_dph (against truth)",
                        sweep.iter().map(|p| p.rms_error_dph).collect(),
                    ),
                ],
                "assumed rho",
                "deg/h",
            ),
        )?;
    }
    Ok(())
}

/// Runs the evaluation.
pub async fn main(a: EvalArgs) -> anyhow::Result<()> {
    let model = a
        .noise_model
        .as_deref()
        .map(crate::noise::NoiseModel::load)
        .transpose()
        .map_err(anyhow::Error::msg)?;
    let all = eval::scenarios(a.rate, a.seconds, a.true_rho, model.as_ref());
    let chosen: Vec<_> = all
        .into_iter()
        .filter(|s| a.scenario == "all" || s.name == a.scenario)
        .collect();
    let thermal = (a.scenario == "all" || a.scenario == "thermal").then(|| {
        let noise = model
            .clone()
            .unwrap_or_else(|| eval::paper_noise(a.rate, a.true_rho));
        eval::thermal::thermal_scenario(&noise, a.true_rho)
    });
    anyhow::ensure!(
        !chosen.is_empty() || thermal.is_some(),
        "unknown scenario {:?} (paper-static, sine, rest-step, ramp, cycle, matched, drift, thermal, all)",
        a.scenario
    );
    anyhow::ensure!(a.trials >= 1, "--trials must be at least 1");
    let base = Tuning {
        paper_rho: a.paper_rho,
        ..Tuning::default()
    };
    // One step per estimator and scenario, plus the sweep; indicatif hides the bar when
    // stderr is not a terminal.
    let steps = chosen.len() * eval::ESTIMATORS.len()
        + 1
        + if thermal.is_some() {
            a.trials as usize
        } else {
            0
        };
    let bar = indicatif::ProgressBar::new(steps as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("eval [{bar:30}] {pos}/{len} {msg} {elapsed}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let progress = |what: &str| {
        bar.inc(1);
        bar.set_message(what.to_string());
    };
    // Pure computation, the scenarios in parallel on every core (each is seeded on its own,
    // so the results do not depend on the order).
    let (results, sweep, thermal) = (|| -> anyhow::Result<_> {
        use rayon::prelude::*;
        let results = chosen
            .par_iter()
            .map(|sc| eval::evaluate(sc, a.trials, &base, &progress).map_err(anyhow::Error::msg))
            .collect::<anyhow::Result<Vec<_>>>()?;
        // run's defaults (the paper's rho is not used by the row's estimators).
        let thermal = thermal
            .map(|sc| {
                eval::thermal::evaluate_thermal(&sc, a.trials, &Tuning::default(), &progress)
                    .map_err(anyhow::Error::msg)
            })
            .transpose()?;
        let sweep = match chosen.iter().find(|s| s.name == "paper-static") {
            Some(sc) => {
                progress("paper-static: rho sweep");
                eval::rho_sweep(sc, &base)
            }
            None => Vec::new(),
        };
        Ok((results, sweep, thermal))
    })()?;
    bar.finish_and_clear();
    if let Some(dir) = &a.out {
        write_files(dir, &results, &sweep)?;
    }
    if a.json {
        super::outln!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "rate_hz": a.rate,
                "seconds": a.seconds,
                "trials": a.trials,
                "true_rho": a.true_rho,
                "paper_rho": a.paper_rho,
                "scenarios": results,
                "rho_sweep": sweep,
                "thermal": thermal,
            }))?
        );
    } else {
        for r in &results {
            super::out!("{}", table(r));
        }
        if let Some(t) = &thermal {
            super::out!("{}", thermal_table(t));
        }
        super::out!("{}", verdict(&results, &sweep));
        if let Some(t) = &thermal {
            super::out!("{}", thermal_verdict(t));
        }
    }
    Ok(())
}
