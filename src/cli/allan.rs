//! `gyrobridge allan INPUT`: Allan deviation, IEEE 952 parameters, correlations, model files.

use crate::noise::analyse::Analysis;
use crate::noise::fit::Param;
use anyhow::Context;
use clap::Args;
use std::path::PathBuf;

/// `allan` arguments.
#[derive(Args, Debug)]
pub struct AllanArgs {
    /// Rate record: CSV with header `time_s,<name>,...`, rates in deg/s, one row per sample,
    /// or the CSV `run --out csv` writes (header `seq,board_time_ns,...`); or a recorded
    /// session (.mcap), whose samples are calibrated again, and the further parts of a
    /// rotated session after it, in order (`allan sessions/gyro-*.mcap`).
    pub input: PathBuf,
    /// The later parts of a rotated session (.mcap), in order.
    #[arg(value_name = "PART.mcap")]
    pub parts: Vec<PathBuf>,
    /// Print everything as one JSON object (units in the key names, with each gyro's curve).
    #[arg(long)]
    pub json: bool,
    /// Write the noise model (read by run, eval and sim with --noise-model) here.
    #[arg(long, value_name = "OUT.toml")]
    pub model: Option<PathBuf>,
    /// Write a Kalibr imu.yaml (gyroscope terms, SI units) here.
    #[arg(long, value_name = "OUT.yaml")]
    pub kalibr: Option<PathBuf>,
    /// Draw the log-log curves with their 95 % band and the fitted terms (.svg or .png).
    #[arg(long, value_name = "OUT.svg|OUT.png")]
    pub plot: Option<PathBuf>,
    /// Simulated copies of the fitted model behind the 95 % intervals (parametric bootstrap;
    /// 0: the fit's own covariance, which understates the uncertainty).
    #[arg(long, default_value_t = 20, value_name = "COPIES")]
    pub bootstrap: usize,
    /// Seed of the bootstrap copies.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Cluster sizes of the printed curves (`--json`, `--plot`); the fit always uses the
    /// dense grid.
    #[arg(long, value_enum, default_value = "dense")]
    pub taus: crate::noise::analyse::Taus,
}

/// A log-log SVG of every gyro's ADEV (deg/h) with its 95 % band and the fitted model.
fn plot(a: &Analysis, title: &str) -> String {
    use std::fmt::Write as _;
    let (w, h, l, r, t, b) = (820.0, 480.0, 80.0, 230.0, 40.0, 50.0);
    let pts: Vec<(f64, f64)> = a
        .gyros
        .iter()
        .flat_map(|g| g.curve.iter().map(|p| (p.tau_s, p.adev_dps * 3600.0)))
        .chain(a.gyros.iter().flat_map(|g| {
            g.curve
                .iter()
                .map(|p| (p.tau_s, p.adev_lo_dps.max(1e-300) * 3600.0))
        }))
        .filter(|(x, y)| *x > 0.0 && *y > 0.0 && y.is_finite())
        .collect();
    let lx = |v: f64| v.log10();
    let (x0, x1) = pts
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a0, a1), p| {
            (a0.min(lx(p.0)), a1.max(lx(p.0)))
        });
    let (y0, y1) = pts
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a0, a1), p| {
            (a0.min(lx(p.1)), a1.max(lx(p.1)))
        });
    let (x0, x1, y0, y1) = (x0.floor(), x1.ceil(), y0.floor(), y1.ceil());
    let px = |x: f64| l + (lx(x) - x0) / (x1 - x0).max(1e-9) * (w - l - r);
    let py = |y: f64| h - b - (lx(y.max(1e-300)) - y0) / (y1 - y0).max(1e-9) * (h - b - t);
    let mut s = super::svg::open(w, h, (w - r + l) / 2.0, title);
    for e in x0 as i32..=x1 as i32 {
        let x = px(10f64.powi(e));
        let _ = writeln!(
            s,
            "<line x1=\"{x}\" y1=\"{t}\" x2=\"{x}\" y2=\"{}\" stroke=\"#ddd\"/><text x=\"{x}\" y=\"{}\" text-anchor=\"middle\">1e{e}</text>",
            h - b,
            h - b + 16.0
        );
    }
    for e in y0 as i32..=y1 as i32 {
        let y = py(10f64.powi(e));
        let _ = writeln!(
            s,
            "<line x1=\"{l}\" y1=\"{y}\" x2=\"{}\" y2=\"{y}\" stroke=\"#ddd\"/><text x=\"{}\" y=\"{}\" text-anchor=\"end\">1e{e}</text>",
            w - r,
            l - 6.0,
            y + 4.0
        );
    }
    super::svg::xlabel(&mut s, (w - r + l) / 2.0, h - 10.0, "tau, s");
    // Outside the plot area's clip (inside it, the label was cut away).
    super::svg::ylabel(&mut s, h, "Allan deviation, deg/h");
    let _ = writeln!(
        s,
        "<clipPath id=\"area\"><rect x=\"{l}\" y=\"{t}\" width=\"{}\" height=\"{}\"/></clipPath><g clip-path=\"url(#area)\">",
        w - r - l,
        h - b - t
    );
    let colors = [
        "#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b",
    ];
    let mut legend = Vec::new();
    for (k, g) in a.gyros.iter().enumerate() {
        let c = colors[k % colors.len()];
        let upper: Vec<String> = g
            .curve
            .iter()
            .map(|p| format!("{:.1},{:.1}", px(p.tau_s), py(p.adev_hi_dps * 3600.0)))
            .collect();
        let lower: Vec<String> = g
            .curve
            .iter()
            .rev()
            .map(|p| format!("{:.1},{:.1}", px(p.tau_s), py(p.adev_lo_dps * 3600.0)))
            .collect();
        let _ = writeln!(
            s,
            "<polygon fill=\"{c}\" fill-opacity=\"0.15\" stroke=\"none\" points=\"{} {}\"/>",
            upper.join(" "),
            lower.join(" ")
        );
        let line: Vec<String> = g
            .curve
            .iter()
            .map(|p| format!("{:.1},{:.1}", px(p.tau_s), py(p.adev_dps * 3600.0)))
            .collect();
        let _ = writeln!(
            s,
            "<polyline fill=\"none\" stroke=\"{c}\" stroke-width=\"2\" points=\"{}\"/>",
            line.join(" ")
        );
        let f = &g.fit;
        let model: Vec<String> = g
            .curve
            .iter()
            .map(|p| {
                let tau = p.tau_s;
                let avar = 3.0 * f.q_deg.value.powi(2) / (tau * tau)
                    + f.n_dpss.value.powi(2) / tau
                    + (0.664 * f.b_dps.value).powi(2)
                    + f.k_dpss.value.powi(2) * tau / 3.0
                    + f.r_dps2.value.powi(2) * tau * tau / 2.0;
                format!("{:.1},{:.1}", px(tau), py(avar.sqrt() * 3600.0))
            })
            .collect();
        let _ = writeln!(
            s,
            "<polyline fill=\"none\" stroke=\"black\" stroke-dasharray=\"4 3\" stroke-width=\"1\" points=\"{}\"/>",
            model.join(" ")
        );
        legend.push((
            c,
            g.name.clone(),
            f.n_dpss.value * 60.0,
            f.b_dps.value * 3600.0,
            f.k_dpss.value * 216_000.0,
        ));
    }
    s.push_str("</g>\n");
    for (k, (c, name, nn, bb, kk)) in legend.iter().enumerate() {
        let ly = t + 10.0 + 48.0 * k as f64;
        let _ = writeln!(
            s,
            "<text x=\"{}\" y=\"{ly}\" fill=\"{c}\">{}</text><text x=\"{}\" y=\"{}\" font-size=\"10\">N {:.3} deg/sqrt(h)</text><text x=\"{}\" y=\"{}\" font-size=\"10\">B {:.3} deg/h, K {:.3} deg/h/sqrt(h)</text>",
            w - r + 10.0,
            name,
            w - r + 10.0,
            ly + 14.0,
            nn,
            w - r + 10.0,
            ly + 28.0,
            bb,
            kk
        );
    }
    let _ = writeln!(
        s,
        "<text x=\"{}\" y=\"{}\" font-size=\"10\">dashed: fitted terms; band: 95 %</text>",
        w - r + 10.0,
        h - b
    );
    super::svg::close(&mut s);
    s
}

const DEG: f64 = std::f64::consts::PI / 180.0;

fn both(p: Param, to_hr: f64, to_si: f64, hr: &str, si: &str) -> serde_json::Value {
    serde_json::json!({
        hr: p.value * to_hr,
        format!("{hr}_sigma"): p.sigma * to_hr,
        format!("{hr}_ci95"): [p.lo * to_hr, p.hi * to_hr],
        si: p.value * to_si,
        format!("{si}_sigma"): p.sigma * to_si,
        format!("{si}_ci95"): [p.lo * to_si, p.hi * to_si],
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
            v["bias_instability_tau_s"] = serde_json::json!(a.gm_tau_s(g));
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
        "correlations": a.pairs.iter().map(|p| serde_json::json!({
            "gyros": [a.gyros[p.i].name, a.gyros[p.j].name],
            "white": p.white.value,
            "white_sigma": p.white.sigma,
            "white_ci95": [p.white.lo, p.white.hi],
            "drift": p.drift.value,
            "drift_sigma": p.drift.sigma,
            "drift_ci95": [p.drift.lo, p.drift.hi],
        })).collect::<Vec<_>>(),
        "bootstrap_copies": a.bootstrap,
    })
}

/// A number as YAML 1.1 (PyYAML, Kalibr's reader) reads a float: a mantissa with a point and
/// a signed exponent (`1.5e-4` and `0e0` read as strings there).
fn yaml_float(v: f64) -> String {
    let s = format!("{v:.6e}");
    match s.split_once('e') {
        Some((m, e)) if !e.starts_with('-') => format!("{m}e+{e}"),
        _ => s,
    }
}

/// Accelerometer terms Kalibr requires and `allan` does not measure: the values of Kalibr's
/// own example imu.yaml (an ADIS16448), m/s^2/sqrt(Hz) and m/s^3/sqrt(Hz), to be replaced.
const KALIBR_ACCEL_PLACEHOLDER: (f64, f64) = (1.86e-3, 4.33e-4);

/// One gyroscope term for Kalibr over the array, rad-based: the largest identified value
/// (fitted, its 95 % interval excluding 0) over the gyros (Kalibr wants the noisiest), or,
/// where no gyro's fit identified it, the largest
/// detection limit (an upper bound), flagged. `k`: the term's index (1 = N, 3 = K).
fn kalibr_term(a: &Analysis, k: usize) -> (f64, bool) {
    let param = |g: &crate::noise::analyse::GyroAnalysis| match k {
        1 => g.fit.n_dpss,
        _ => g.fit.k_dpss,
    };
    // Identified: fitted and its interval excludes 0 (a rate random walk fitted on pure
    // white noise, where the null test has dropped the floor that took its share before,
    // is small and its interval starts at 0).
    let identified = a
        .gyros
        .iter()
        .map(param)
        .filter(|p| p.value > 0.0 && p.lo > 0.0)
        .map(|p| p.value)
        .fold(0.0, f64::max);
    if identified > 0.0 {
        return (identified * DEG, true);
    }
    let bound = a
        .gyros
        .iter()
        .map(|g| {
            crate::noise::analyse::detection_limit(&g.fit_curve, k, a.samples).max(param(g).hi)
        })
        .filter(|v| v.is_finite())
        .fold(0.0, f64::max);
    (bound * DEG, false)
}

/// A complete Kalibr imu.yaml (every key Kalibr's ImuParameters reads, each a positive
/// float), and the names of the values in it that were not identified from the data.
fn kalibr(a: &Analysis, input: &std::path::Path) -> (String, Vec<&'static str>) {
    let (nd, nd_ok) = kalibr_term(a, 1);
    let (rw, rw_ok) = kalibr_term(a, 3);
    let mut unknown = vec!["accelerometer_noise_density", "accelerometer_random_walk"];
    let note = |ok: bool| {
        if ok {
            "the largest over the gyros"
        } else {
            "NOT IDENTIFIED (no gyro's fit resolved it): the upper 95 % bound the curve allows"
        }
    };
    if !nd_ok {
        unknown.push("gyroscope_noise_density");
    }
    if !rw_ok {
        unknown.push("gyroscope_random_walk");
    }
    let (an, ar) = KALIBR_ACCEL_PLACEHOLDER;
    let text = format!(
        "# Kalibr imu.yaml from gyrobridge allan {input} ({gyros} gyros)\n\
         # NOT MEASURED: gyrobridge measures no accelerometer. The two accelerometer values are\n\
         # Kalibr's own example (ADIS16448), only so that the file loads: replace them.\n\
         accelerometer_noise_density: {an} # m/s^2/sqrt(Hz), placeholder\n\
         accelerometer_random_walk: {ar} # m/s^3/sqrt(Hz), placeholder\n\
         gyroscope_noise_density: {nd} # rad/s/sqrt(Hz) (ARW N), {ndn}\n\
         gyroscope_random_walk: {rw} # rad/s^2/sqrt(Hz) (RRW K), {rwn}\n\
         rostopic: /imu0\n\
         update_rate: {rate} # Hz\n",
        input = input.display(),
        gyros = a.gyros.len(),
        an = yaml_float(an),
        ar = yaml_float(ar),
        nd = yaml_float(nd),
        ndn = note(nd_ok),
        rw = yaml_float(rw),
        rwn = note(rw_ok),
        rate = yaml_float(a.rate_hz),
    );
    (text, unknown)
}

/// Whether `p` names a recorded session.
fn is_mcap(p: &std::path::Path) -> bool {
    p.extension().is_some_and(|e| e == "mcap")
}

/// INPUT and its further parts: one CSV, or the .mcap parts of one session in order.
fn inputs(a: &AllanArgs) -> anyhow::Result<Vec<PathBuf>> {
    anyhow::ensure!(
        a.parts.is_empty() || (is_mcap(&a.input) && a.parts.iter().all(|p| is_mcap(p))),
        "several inputs are the parts of one rotated session (.mcap files, in order); give one CSV"
    );
    Ok(std::iter::once(a.input.clone())
        .chain(a.parts.iter().cloned())
        .collect())
}

/// The table `allan` prints without `--json`: the fitted parameters with their intervals
/// and the classic read-offs per gyro, the Gauss-Markov times, both correlation matrices,
/// the pairs' intervals and how the intervals were made.
fn text_report(an: &Analysis, input: &std::path::Path) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{}: {} samples of {} gyros at {:.3} Hz",
        input.display(),
        an.samples,
        an.gyros.len(),
        an.rate_hz
    );
    let _ = writeln!(
        s,
        "\n{:<10} {:>22} {:>22} {:>22} {:>14}",
        "gyro", "ARW deg/sqrt(h)", "BI deg/h", "RRW deg/h/sqrt(h)", "Q deg"
    );
    for g in &an.gyros {
        let f = &g.fit;
        let pm =
            |p: Param, k: f64| format!("{:.4} [{:.4}, {:.4}]", p.value * k, p.lo * k, p.hi * k);
        let _ = writeln!(
            s,
            "{:<10} {:>22} {:>22} {:>22} {:>14.3e}",
            g.name,
            pm(f.n_dpss, 60.0),
            pm(f.b_dps, 3600.0),
            pm(f.k_dpss, 216_000.0),
            f.q_deg.value
        );
        let r = |v: Option<f64>| v.map_or("-".into(), |x| format!("{x:.4}"));
        let _ = writeln!(
            s,
            "{:<10} {:>22} {:>22} {:>22}   (classic read-offs)",
            "",
            r(g.readoff_arw_dpsh),
            r(g.readoff_bias_instability_dph),
            r(g.readoff_rrw_dphsh)
        );
    }
    let taus: Vec<String> = an
        .gyros
        .iter()
        .filter_map(|g| an.gm_tau_s(g).map(|t| format!("{} {t:.3} s", g.name)))
        .collect();
    if !taus.is_empty() {
        let _ = writeln!(
            s,
            "\nbias instability as the filters model it (one Gauss-Markov term per gyro, in \
             --model's file): correlation time {}",
            taus.join(", ")
        );
    }
    for (title, m) in [
        ("white-noise correlation", &an.white_correlation),
        ("drift correlation", &an.drift_correlation),
    ] {
        let _ = writeln!(s, "\n{title}:");
        for row in m {
            let _ = writeln!(
                s,
                "  {}",
                row.iter()
                    .map(|v| format!("{v:+.3}"))
                    .collect::<Vec<_>>()
                    .join("  ")
            );
        }
    }
    let _ = writeln!(s, "\npairs (95 % intervals):");
    for p in &an.pairs {
        let _ = writeln!(
            s,
            "  {} - {}: white {:+.3} [{:+.3}, {:+.3}], drift {:+.3} [{:+.3}, {:+.3}]",
            an.gyros[p.i].name,
            an.gyros[p.j].name,
            p.white.value,
            p.white.lo,
            p.white.hi,
            p.drift.value,
            p.drift.lo,
            p.drift.hi
        );
    }
    let _ = writeln!(
        s,
        "\nintervals: {}",
        if an.bootstrap > 0 {
            format!(
                "parametric bootstrap, {} simulated copies of the fitted model",
                an.bootstrap
            )
        } else {
            "the fit's own covariance (--bootstrap 0; understates the uncertainty)".into()
        }
    );
    s
}

/// Runs the analysis.
pub fn main(a: AllanArgs) -> anyhow::Result<()> {
    let outputs = super::files::given(&[
        ("--model", a.model.as_deref()),
        ("--kalibr", a.kalibr.as_deref()),
        ("--plot", a.plot.as_deref()),
    ]);
    let parts = inputs(&a)?;
    let inputs: Vec<(&str, &std::path::Path)> =
        parts.iter().map(|p| ("INPUT", p.as_path())).collect();
    super::files::distinct(&inputs, &outputs)?;
    // A progress bar on stderr for long inputs (indicatif hides it when stderr is not a
    // terminal).
    let bar = indicatif::ProgressBar::new(0);
    let (rec, skipped) = if is_mcap(&a.input) {
        super::replay::rate_record(&parts)?
    } else {
        let size = std::fs::metadata(&a.input)
            .with_context(|| format!("cannot read {}", a.input.display()))?
            .len();
        bar.set_length(size);
        bar.set_style(
            indicatif::ProgressStyle::with_template("{msg} [{bar:40}] {bytes}/{total_bytes} {eta}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        bar.set_message("reading");
        let rec = crate::noise::csv::read_with_progress(&a.input, &mut |b| bar.set_position(b))
            .map_err(anyhow::Error::msg)?;
        (rec, Vec::new())
    };
    bar.set_message("bootstrap");
    bar.set_style(
        indicatif::ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} copies {eta}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar.set_length(a.bootstrap as u64);
    bar.set_position(0);
    let opts = crate::noise::analyse::Options {
        bootstrap: a.bootstrap,
        seed: a.seed,
        taus: a.taus,
    };
    let an = crate::noise::analyse::analyse_with(&rec, &opts, &|| bar.inc(1));
    bar.finish_and_clear();
    if let Some(p) = &a.model {
        super::files::write_whole(p, an.model().to_toml().as_bytes())?;
    }
    if let Some(p) = &a.kalibr {
        let (text, unknown) = kalibr(&an, &a.input);
        super::files::write_whole(p, text.as_bytes())?;
        eprintln!(
            "gyrobridge allan: {}: not identified from the data (marked in the file): {}",
            p.display(),
            unknown.join(", ")
        );
    }
    if let Some(p) = &a.plot {
        let svg = plot(&an, &format!("Allan deviation of {}", a.input.display()));
        if let Some(w) = super::svg::write(p, &svg)? {
            eprintln!("gyrobridge allan: {w}");
        }
    }
    if a.json {
        super::outln!("{}", serde_json::to_string_pretty(&json(&an))?);
        return super::replay::damaged(&a.input, &skipped);
    }
    super::out!("{}", text_report(&an, &a.input));
    super::replay::damaged(&a.input, &skipped)
}

#[cfg(test)]
mod tests {
    use super::yaml_float;

    /// YAML 1.1's float: digits, a point, and a signed exponent (PyYAML reads `1e-4`, `0e0`
    /// and `1.0e4` as strings).
    #[test]
    fn numbers_are_yaml_1_1_floats() {
        assert_eq!(yaml_float(0.0), "0.000000e+0");
        assert_eq!(yaml_float(1000.0), "1.000000e+3");
        assert_eq!(yaml_float(8.745291e-5), "8.745291e-5");
    }
}
