//! `gyrobridge allan INPUT`: Allan deviation, IEEE 952 parameters, correlations, model files.

use crate::noise::analyse::{Analysis, analyse};
use crate::noise::fit::Param;
use anyhow::Context;
use clap::Args;
use std::path::PathBuf;

/// `allan` arguments.
#[derive(Args, Debug)]
pub struct AllanArgs {
    /// Rate record: CSV with header `time_s,<name>,...`, rates in deg/s, one row per sample.
    pub input: PathBuf,
    /// Print everything as one JSON object (units in the key names, with each gyro's curve).
    #[arg(long)]
    pub json: bool,
    /// Write the noise model (read by run, eval and sim with --noise-model) here.
    #[arg(long, value_name = "OUT.toml")]
    pub model: Option<PathBuf>,
    /// Write a Kalibr imu.yaml (gyroscope terms, SI units) here.
    #[arg(long, value_name = "OUT.yaml")]
    pub kalibr: Option<PathBuf>,
}

const DEG: f64 = std::f64::consts::PI / 180.0;

fn both(p: Param, to_hr: f64, to_si: f64, hr: &str, si: &str) -> serde_json::Value {
    serde_json::json!({
        hr: p.value * to_hr,
        format!("{hr}_sigma"): p.sigma * to_hr,
        si: p.value * to_si,
        format!("{si}_sigma"): p.sigma * to_si,
    })
}

fn merge(parts: Vec<serde_json::Value>) -> serde_json::Value {
    let mut out = serde_json::Map::new();
    for p in parts {
        if let serde_json::Value::Object(m) = p {
            out.extend(m);
        }
    }
    serde_json::Value::Object(out)
}

fn json(a: &Analysis) -> serde_json::Value {
    let gyros: Vec<serde_json::Value> = a
        .gyros
        .iter()
        .map(|g| {
            let f = &g.fit;
            let mut v = merge(vec![
                both(
                    f.n_dpss,
                    60.0,
                    DEG,
                    "arw_dpsh",
                    "noise_density_rad_s_sqrthz",
                ),
                both(
                    f.b_dps,
                    3600.0,
                    DEG,
                    "bias_instability_dph",
                    "bias_instability_rad_s",
                ),
                both(f.k_dpss, 216_000.0, DEG, "rrw_dphsh", "rrw_rad_s2_sqrthz"),
                both(f.q_deg, 1.0, DEG, "quantization_deg", "quantization_rad"),
                both(
                    f.r_dps2,
                    3600.0 * 3600.0,
                    DEG,
                    "rate_ramp_dph2",
                    "rate_ramp_rad_s2",
                ),
            ]);
            v["name"] = serde_json::json!(g.name);
            v["readoff_arw_dpsh"] = serde_json::json!(g.readoff_arw_dpsh);
            v["readoff_bias_instability_dph"] = serde_json::json!(g.readoff_bias_instability_dph);
            v["readoff_rrw_dphsh"] = serde_json::json!(g.readoff_rrw_dphsh);
            v["curve"] = serde_json::json!(g.curve);
            v
        })
        .collect();
    serde_json::json!({
        "rate_hz": a.rate_hz,
        "samples": a.samples,
        "gyros": gyros,
        "white_correlation": a.white_correlation,
        "drift_correlation": a.drift_correlation,
        "drift_correlation_tau_s": a.drift_correlation_tau_s,
    })
}

fn kalibr(a: &Analysis, input: &std::path::Path) -> String {
    let n = a.gyros.len() as f64;
    let nd = a.gyros.iter().map(|g| g.fit.n_dpss.value).sum::<f64>() / n * DEG;
    let rw = a.gyros.iter().map(|g| g.fit.k_dpss.value).sum::<f64>() / n * DEG;
    format!(
        "# Kalibr imu.yaml from gyrobridge allan {} (mean over {} gyros)\n\
         # Gyroscope terms only: the accelerometer terms are not measured here; fill them in.\n\
         rostopic: /imu0\n\
         update_rate: {:.6} # Hz\n\
         gyroscope_noise_density: {:e} # rad/s/sqrt(Hz) (ARW)\n\
         gyroscope_random_walk: {:e} # rad/s^2/sqrt(Hz) (RRW)\n",
        input.display(),
        a.gyros.len(),
        a.rate_hz,
        nd,
        rw
    )
}

/// Runs the analysis.
pub fn main(a: AllanArgs) -> anyhow::Result<()> {
    let rec = crate::noise::csv::read(&a.input).map_err(anyhow::Error::msg)?;
    let an = analyse(&rec);
    if let Some(p) = &a.model {
        std::fs::write(p, an.model().to_toml())
            .with_context(|| format!("cannot write {}", p.display()))?;
    }
    if let Some(p) = &a.kalibr {
        std::fs::write(p, kalibr(&an, &a.input))
            .with_context(|| format!("cannot write {}", p.display()))?;
    }
    if a.json {
        println!("{}", serde_json::to_string_pretty(&json(&an))?);
        return Ok(());
    }
    println!(
        "{}: {} samples of {} gyros at {:.3} Hz",
        a.input.display(),
        an.samples,
        an.gyros.len(),
        an.rate_hz
    );
    println!(
        "\n{:<10} {:>22} {:>22} {:>22} {:>14}",
        "gyro", "ARW deg/sqrt(h)", "BI deg/h", "RRW deg/h/sqrt(h)", "Q deg"
    );
    for g in &an.gyros {
        let f = &g.fit;
        let pm = |p: Param, k: f64| format!("{:.4} +- {:.4}", p.value * k, p.sigma * k);
        println!(
            "{:<10} {:>22} {:>22} {:>22} {:>14.3e}",
            g.name,
            pm(f.n_dpss, 60.0),
            pm(f.b_dps, 3600.0),
            pm(f.k_dpss, 216_000.0),
            f.q_deg.value
        );
        let r = |v: Option<f64>| v.map_or("-".into(), |x| format!("{x:.4}"));
        println!(
            "{:<10} {:>22} {:>22} {:>22}   (classic read-offs)",
            "",
            r(g.readoff_arw_dpsh),
            r(g.readoff_bias_instability_dph),
            r(g.readoff_rrw_dphsh)
        );
    }
    for (title, m) in [
        (
            "white-noise correlation (tau = 1 sample)",
            &an.white_correlation,
        ),
        (
            &*format!(
                "drift correlation (tau = {:.1} s)",
                an.drift_correlation_tau_s
            ),
            &an.drift_correlation,
        ),
    ] {
        println!("\n{title}:");
        for row in m {
            println!(
                "  {}",
                row.iter()
                    .map(|v| format!("{v:+.3}"))
                    .collect::<Vec<_>>()
                    .join("  ")
            );
        }
    }
    Ok(())
}
