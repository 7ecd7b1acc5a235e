//! `gyrobridge calibrate INPUT`: scale factor, null voltage and nonlinearity of each gyro
//! from a rate-table session, by least squares; writes board.toml values.

use anyhow::Context;
use clap::Args;
use std::path::PathBuf;

/// `calibrate` arguments.
#[derive(Args, Debug)]
pub struct CalibrateArgs {
    /// Session CSV written by `run --out csv --raw` (needs `board_time_ns` and `<name>_counts`).
    pub input: PathBuf,
    /// Segments of known constant rate: `START_S,END_S,RATE_DPS` (board time since the first
    /// sample), repeatable.
    #[arg(long = "segment", value_name = "START_S,END_S,RATE_DPS")]
    pub segments: Vec<String>,
    /// Segments from a TOML file: `[[segment]]` tables with `start_s`, `end_s`, `rate_dps`.
    #[arg(long, value_name = "FILE")]
    pub segments_file: Option<PathBuf>,
    /// ADC resolution, bits.
    #[arg(long, default_value_t = 24)]
    pub adc_bits: u8,
    /// ADC reference, volts.
    #[arg(long, default_value_t = 5.0, value_parser = super::values::positive)]
    pub vref_v: f64,
    /// ADC polarity.
    #[arg(long, value_enum, default_value_t = Polarity::Unipolar)]
    pub polarity: Polarity,
    /// Write the `[[channel]]` tables here (board.toml format) instead of stdout.
    #[arg(long, value_name = "FILE")]
    pub output: Option<PathBuf>,
    /// Print the result as one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Fit each gyro's bias and scale factor over temperature instead (board.toml's
    /// temperature keys, with 95 % intervals), from a `run --out csv` session (columns
    /// `board_time_ns`, `temperature_c`, `<name>_dps`) recorded without a temperature model:
    /// a chamber ramp at rest (no segments: the rate is 0 throughout) gives the bias terms;
    /// segments of known rate at several temperatures also give the scale terms.
    #[arg(long)]
    pub temperature: bool,
    /// Reference temperature of the fit, deg C (where the board's scale factor and null hold).
    #[arg(long, default_value_t = crate::board::thermal::DEFAULT_T_REF_C, requires = "temperature")]
    pub temp_ref: f64,
    /// Block length of the fit's averages, s.
    #[arg(long, default_value_t = 10.0, requires = "temperature", value_parser = super::values::positive)]
    pub block: f64,
}

/// ADC polarity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Polarity {
    /// counts * V_ref / 2^bits.
    Unipolar,
    /// counts * V_ref / 2^(bits-1).
    Bipolar,
}

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct SegFile {
    segment: Vec<Segment>,
}

/// A segment of known constant rate.
#[derive(Debug, Clone, Copy, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Segment {
    /// Start, s of board time.
    pub start_s: f64,
    /// End, s of board time.
    pub end_s: f64,
    /// Table rate, deg/s.
    pub rate_dps: f64,
}

fn parse_segment(s: &str) -> anyhow::Result<Segment> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| anyhow::anyhow!("--segment {s:?}: want START_S,END_S,RATE_DPS"))?;
    anyhow::ensure!(
        v.len() == 3 && v[1] > v[0] && v.iter().all(|x| x.is_finite()),
        "--segment {s:?}: want START_S,END_S,RATE_DPS, finite numbers with END > START"
    );
    Ok(Segment {
        start_s: v[0],
        end_s: v[1],
        rate_dps: v[2],
    })
}

/// Every segment finite, with end > start.
fn check_segments(segs: &[Segment]) -> anyhow::Result<()> {
    for g in segs {
        anyhow::ensure!(
            [g.start_s, g.end_s, g.rate_dps]
                .iter()
                .all(|x| x.is_finite())
                && g.end_s > g.start_s,
            "segment {} .. {} s at {} deg/s: want finite numbers with end > start",
            g.start_s,
            g.end_s,
            g.rate_dps
        );
    }
    Ok(())
}

/// Least squares of `y = c0 + c1 x (+ c2 x^2)`; returns the coefficients.
/// `None` when the fit fails or a number in it is not finite (nalgebra's SVD must never see
/// a NaN: it does not converge on one).
fn polyfit(x: &[f64], y: &[f64], degree: usize) -> Option<Vec<f64>> {
    let a = nalgebra::DMatrix::from_fn(x.len(), degree + 1, |i, j| x[i].powi(j as i32));
    let b = nalgebra::DVector::from_column_slice(y);
    if a.iter().chain(b.iter()).any(|v| !v.is_finite()) {
        return None;
    }
    let sol = a.clone().svd(true, true).solve(&b, 1e-12).ok()?;
    sol.iter()
        .all(|v| v.is_finite())
        .then(|| sol.iter().copied().collect())
}

/// Why the quadratic term is not fitted, if it is not: a polynomial of degree d needs d + 1
/// distinct rates (deg/s) among the segments.
fn quadratic_left_out(rates: &[f64]) -> Option<String> {
    let mut distinct = rates.to_vec();
    distinct.sort_by(f64::total_cmp);
    distinct.dedup();
    (distinct.len() < 3).then(|| {
        format!(
            "quadratic term not fitted: the segments hold {} distinct rates, 3 are needed",
            distinct.len()
        )
    })
}

/// The segments of known rate: `--segment`s, then `--segments-file`'s (its errors named by
/// file and line), checked.
fn segments(a: &CalibrateArgs) -> anyhow::Result<Vec<Segment>> {
    let mut segs: Vec<Segment> = a
        .segments
        .iter()
        .map(|s| parse_segment(s))
        .collect::<anyhow::Result<_>>()?;
    if let Some(p) = &a.segments_file {
        let text =
            crate::input::config_text(p).with_context(|| format!("cannot read {}", p.display()))?;
        let f: SegFile = toml::from_str(&text).map_err(|e| {
            let line = text[..e.span().map_or(0, |s| s.start)]
                .matches('\n')
                .count()
                + 1;
            anyhow::anyhow!("{}:{line}: {}", p.display(), e.message().trim())
        })?;
        segs.extend(f.segment);
    }
    check_segments(&segs)?;
    Ok(segs)
}

/// Each `<name>_counts` channel of the input (a `run --out csv --raw` file) with its mean
/// output in each segment, V (counts times the ADC's LSB); an error naming the file for a
/// missing column, and for a segment that holds no samples.
fn segment_volts(a: &CalibrateArgs, segs: &[Segment]) -> anyhow::Result<Vec<(String, Vec<f64>)>> {
    let text = crate::input::data_text(&a.input)
        .with_context(|| format!("cannot read {}", a.input.display()))?;
    let mut table = crate::noise::csv::Table::new(
        &a.input,
        &text,
        "`seq,board_time_ns,...,<name>_counts...` (`run --out csv --raw`)",
    )
    .map_err(anyhow::Error::msg)?;
    let cols = table.columns.clone();
    let t_col = cols
        .iter()
        .position(|c| *c == "board_time_ns")
        .ok_or_else(|| {
            anyhow::anyhow!(
                "{}:1: no `board_time_ns` column (write it with `run --out csv --raw`)",
                a.input.display()
            )
        })?;
    let count_cols: Vec<(usize, String)> = cols
        .iter()
        .enumerate()
        .filter_map(|(i, c)| c.strip_suffix("_counts").map(|n| (i, n.to_string())))
        .collect();
    anyhow::ensure!(
        !count_cols.is_empty(),
        "{}:1: no `<name>_counts` columns (write them with `run --out csv --raw`)",
        a.input.display()
    );
    let lsb = a.vref_v
        / f64::from(
            1u32 << match a.polarity {
                Polarity::Unipolar => a.adc_bits,
                Polarity::Bipolar => a.adc_bits - 1,
            },
        );
    // Per segment and channel: sum of volts and count.
    let mut sums = vec![vec![(0.0f64, 0u64); count_cols.len()]; segs.len()];
    // The time and the counts (the other columns may be empty: a NIS not yet known).
    let wanted: Vec<usize> = std::iter::once(t_col)
        .chain(count_cols.iter().map(|(c, _)| *c))
        .collect();
    let mut row = Vec::with_capacity(wanted.len());
    while table
        .next_row_of(Some(&wanted), &mut row)
        .map_err(anyhow::Error::msg)?
    {
        let t = row[0] * 1e-9;
        if let Some(s) = segs.iter().position(|s| t >= s.start_s && t < s.end_s) {
            for (k, v) in row[1..].iter().enumerate() {
                sums[s][k].0 += v * lsb;
                sums[s][k].1 += 1;
            }
        }
    }
    for (s, seg) in segs.iter().enumerate() {
        anyhow::ensure!(
            sums[s][0].1 > 0,
            "segment {}..{} s holds no samples",
            seg.start_s,
            seg.end_s
        );
    }
    Ok(count_cols
        .into_iter()
        .enumerate()
        .map(|(k, (_, name))| {
            let volts = sums.iter().map(|s| s[k].0 / s[k].1 as f64).collect();
            (name, volts)
        })
        .collect())
}

/// Runs the calibration.
pub fn main(a: CalibrateArgs) -> anyhow::Result<()> {
    if let Some(out) = &a.output {
        let mut inputs = vec![("INPUT", a.input.as_path())];
        if let Some(f) = &a.segments_file {
            inputs.push(("--segments-file", f));
        }
        super::files::distinct(&inputs, &[("--output", out)])?;
    }
    let segs = segments(&a)?;
    if a.temperature {
        return temperature(&a, &segs);
    }
    anyhow::ensure!(
        segs.len() >= 2,
        "need at least two segments of known rate (--segment or --segments-file)"
    );
    let channels = segment_volts(&a, &segs)?;
    let rates: Vec<f64> = segs.iter().map(|s| s.rate_dps).collect();
    anyhow::ensure!(
        rates.iter().any(|r| *r != rates[0]),
        "every segment is at {} deg/s: a scale factor needs segments at two rates or more",
        rates[0]
    );
    let left_out = quadratic_left_out(&rates);
    let quad_fitted = left_out.is_none();
    if let Some(why) = &left_out
        && segs.len() >= 3
    {
        eprintln!("gyrobridge calibrate: {why}");
    }
    let full_scale = rates.iter().fold(0.0f64, |m, r| m.max(r.abs()));
    let mut out = String::from(
        "# from gyrobridge calibrate: scale factor and null voltage by least squares\n",
    );
    let mut json = Vec::new();
    for (name, volts) in channels {
        let lin =
            polyfit(&rates, &volts, 1).ok_or_else(|| anyhow::anyhow!("{name}: the fit failed"))?;
        let (null_v, sf_v_per_dps) = (lin[0], lin[1]);
        anyhow::ensure!(
            sf_v_per_dps != 0.0,
            "{name}: its output does not change with the rate (scale factor 0): is it connected?"
        );
        // Nonlinearity: largest deviation from the straight line, % of the full-scale output.
        let worst = rates
            .iter()
            .zip(&volts)
            .map(|(r, v)| (v - (null_v + sf_v_per_dps * r)).abs())
            .fold(0.0, f64::max);
        let nonlinearity_pct_fs = 100.0 * worst / (sf_v_per_dps.abs() * full_scale).max(1e-300);
        let quad = quad_fitted.then(|| polyfit(&rates, &volts, 2)).flatten();
        let quad_note = match (&quad, &left_out) {
            (Some(q), _) => format!("; quadratic term {:.3e} V/(deg/s)^2", q[2]),
            (None, Some(why)) => format!("; {why}"),
            (None, None) => String::new(),
        };
        out.push_str(&format!(
            "\n[[channel]]\nname = \"{name}\"\nscale_factor_mv_per_dps = {}\nnull_v = {}\n# nonlinearity {:.4} % of full scale ({} deg/s){quad_note}\n",
            sf_v_per_dps * 1000.0,
            null_v,
            nonlinearity_pct_fs,
            full_scale,
        ));
        json.push(serde_json::json!({
            "name": name,
            "scale_factor_mv_per_dps": sf_v_per_dps * 1000.0,
            "null_v": null_v,
            "nonlinearity_pct_fs": nonlinearity_pct_fs,
            "quadratic_v_per_dps2": quad.map(|q| q[2]),
            "segment_mean_v": volts,
            "left_out": left_out.iter().collect::<Vec<_>>(),
        }));
    }
    if let Some(p) = &a.output {
        super::files::write_whole(p, out.as_bytes())?;
    }
    if a.json {
        super::outln!(
            "{}",
            serde_json::to_string_pretty(
                &serde_json::json!({ "channels": json, "segments_dps": rates })
            )?
        );
    } else if a.output.is_none() {
        super::out!("{out}");
    }
    Ok(())
}

/// `calibrate --temperature`: the fit of [`crate::calibrate::thermal_fit`] per gyro.
fn temperature(a: &CalibrateArgs, segs: &[Segment]) -> anyhow::Result<()> {
    use crate::calibrate::thermal_fit::{self, Coefficient};
    let text = crate::input::data_text(&a.input)
        .with_context(|| format!("cannot read {}", a.input.display()))?;
    let what = "`seq,board_time_ns,...,<name>_dps...,temperature_c` (`run --out csv`)";
    let mut table =
        crate::noise::csv::Table::new(&a.input, &text, what).map_err(anyhow::Error::msg)?;
    let cols = table.columns.clone();
    let find = |name: &str| {
        cols.iter().position(|c| c == name).ok_or_else(|| {
            anyhow::anyhow!(
                "{}:1: no `{name}` column (want {what}; a board that sends its temperature)",
                a.input.display()
            )
        })
    };
    let (t_col, temp_col) = (find("board_time_ns")?, find("temperature_c")?);
    let rate_cols: Vec<(usize, String)> = cols
        .iter()
        .enumerate()
        .filter(|(_, c)| !c.ends_with("_drift_dps") && !c.starts_with("fused"))
        .filter_map(|(i, c)| c.strip_suffix("_dps").map(|n| (i, n.to_string())))
        .collect();
    anyhow::ensure!(
        !rate_cols.is_empty(),
        "{}:1: no `<name>_dps` columns (want {what})",
        a.input.display()
    );
    let wanted: Vec<usize> = [t_col, temp_col]
        .into_iter()
        .chain(rate_cols.iter().map(|(c, _)| *c))
        .collect();
    let mut per_gyro = vec![Vec::new(); rate_cols.len()];
    let mut row = Vec::with_capacity(wanted.len());
    let mut t0 = None;
    while table
        .next_row_of(Some(&wanted), &mut row)
        .map_err(anyhow::Error::msg)?
    {
        let t = row[0] * 1e-9;
        let t_rel = t - *t0.get_or_insert(t);
        let (omega, seg) = if segs.is_empty() {
            (0.0, 0)
        } else {
            match segs
                .iter()
                .position(|s| t_rel >= s.start_s && t_rel < s.end_s)
            {
                Some(s) => (segs[s].rate_dps, s),
                None => continue,
            }
        };
        for (k, v) in row[2..].iter().enumerate() {
            if v.is_finite() && row[1].is_finite() {
                per_gyro[k].push((t_rel, row[1], *v, omega, seg));
            }
        }
    }
    let mut out = format!(
        "# from gyrobridge calibrate --temperature: each gyro's bias and scale factor over\n# temperature (reference {} degC), 95 % intervals in the comments\n",
        a.temp_ref
    );
    let mut json = Vec::new();
    let show = |c: &Coefficient| format!("{:.6} .. {:.6}", c.lo, c.hi);
    for ((_, name), samples) in rate_cols.iter().zip(&per_gyro) {
        let f = thermal_fit::fit(&thermal_fit::blocks(samples, a.block), a.temp_ref)
            .map_err(|e| anyhow::anyhow!("{name}: {e}"))?;
        out.push_str(&format!(
            "\n[[channel]]\nname = \"{name}\"\ntemp_ref_c = {:?}\nbias_dph_per_c = {:?}   # {}\n",
            f.t_ref_c,
            f.bias_dph_per_c.value,
            show(&f.bias_dph_per_c)
        ));
        for (key, c) in [
            ("bias_dph_per_c2", f.bias_dph_per_c2),
            ("scale_ppm_per_c", f.scale_ppm_per_c),
            ("scale_ppm_per_c2", f.scale_ppm_per_c2),
        ] {
            if let Some(c) = c {
                out.push_str(&format!("{key} = {:?}   # {}\n", c.value, show(&c)));
            }
        }
        out.push_str(&format!(
            "# bias at {} degC {:.3} deg/h (the null voltage's error; not applied); {} blocks over {:.2} degC\n",
            f.t_ref_c, f.bias_at_ref_dph, f.blocks, f.span_c
        ));
        if f.scale_ppm_per_c.is_none() {
            out.push_str(
                "# scale terms not fitted: no segment of known nonzero rate (--segment)\n",
            );
        }
        json.push(serde_json::json!({ "name": name, "fit": f }));
    }
    if let Some(p) = &a.output {
        super::files::write_whole(p, out.as_bytes())?;
    }
    if a.json {
        super::outln!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({ "channels": json }))?
        );
    } else if a.output.is_none() {
        super::out!("{out}");
    }
    Ok(())
}
