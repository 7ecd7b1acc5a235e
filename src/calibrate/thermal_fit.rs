//! `calibrate --temperature`: each gyro's bias and scale factor over temperature, by least
//! squares, with 95 % intervals.
//!
//! The model of [`crate::board::thermal`], linearised (the product of scale and bias terms
//! is second order): `rate - omega = b0 + b1 dT + b2 dT^2 + omega (k0 + k1 dT + k2 dT^2)`,
//! `dT = T - t_ref`, `omega` the known table rate (0 in a chamber ramp at rest). The record
//! is averaged in blocks (the white noise shrinks, a block never spans two segments), and
//! the coefficients are fitted to the differences of consecutive blocks: the gyro's rate
//! random walk becomes white there, so the intervals hold for drifting gyros too. Their
//! covariance allows for what correlation remains (bias instability, the differenced white
//! noise): the residuals' autocovariance pooled over the record, Bartlett-weighted over
//! `ceil(1.5 B^(1/3))` lags of the `B` differences, applied to the regressors' lagged
//! products (a HAC estimate for noise that does not depend on the regressors; Newey-West's,
//! used before, made the scale terms' intervals 1.3x too narrow). The quadratic terms are
//! fitted when the record spans at least [`QUADRATIC_SPAN_C`]; the scale terms when some
//! segment has a nonzero rate. Measured on simulated records (tests/thermal.rs): the bias
//! terms' intervals hold the truth in 20 of 20 ramps, at rest and on a rate table; the
//! scale term's in 18 of 20, and in 277 of 300 seeds (92 %; errors over their sigma: rms
//! 1.10, so still about 10 % narrow; Newey-West's: 259 of 300, rms 1.28).

/// Smallest temperature span for the quadratic terms, deg C.
pub const QUADRATIC_SPAN_C: f64 = 10.0;

/// One fitted coefficient with its 95 % interval (its unit is the field's that holds it).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Coefficient {
    /// Estimate.
    pub value: f64,
    /// Lower end of the 95 % interval.
    pub lo: f64,
    /// Upper end of the 95 % interval.
    pub hi: f64,
}

impl Coefficient {
    /// True when `truth` lies inside the 95 % interval (ends included).
    pub fn covers(&self, truth: f64) -> bool {
        self.lo <= truth && truth <= self.hi
    }
}

/// The fit of one gyro.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ThermalFit {
    /// Reference temperature, deg C.
    pub t_ref_c: f64,
    /// Bias at the reference temperature (the null voltage's error), deg/h: from the block
    /// means, no interval.
    pub bias_at_ref_dph: f64,
    /// Bias per degree, deg/h per deg C.
    pub bias_dph_per_c: Coefficient,
    /// Bias per degree squared, deg/h per (deg C)^2 (when the span allows).
    pub bias_dph_per_c2: Option<Coefficient>,
    /// Scale-factor change per degree, ppm per deg C (when a segment turns).
    pub scale_ppm_per_c: Option<Coefficient>,
    /// Scale-factor change per degree squared, ppm per (deg C)^2.
    pub scale_ppm_per_c2: Option<Coefficient>,
    /// Blocks the fit used.
    pub blocks: usize,
    /// Temperature span of the record, deg C.
    pub span_c: f64,
}

impl ThermalFit {
    /// The board-file model (interval midpoints are not used: the estimates).
    pub fn model(&self) -> crate::board::Thermal {
        crate::board::Thermal {
            t_ref_c: self.t_ref_c,
            bias_dph_per_c: self.bias_dph_per_c.value,
            bias_dph_per_c2: self.bias_dph_per_c2.map_or(0.0, |c| c.value),
            scale_ppm_per_c: self.scale_ppm_per_c.map_or(0.0, |c| c.value),
            scale_ppm_per_c2: self.scale_ppm_per_c2.map_or(0.0, |c| c.value),
        }
    }
}

/// A block mean: temperature (deg C), table rate (deg/s), rate - table rate (deg/s), and
/// the segment it belongs to.
#[derive(Debug, Clone, Copy)]
pub struct Block {
    /// Mean temperature, deg C.
    pub t_c: f64,
    /// Table rate, deg/s.
    pub omega_dps: f64,
    /// Mean of rate - table rate, deg/s.
    pub y_dps: f64,
}

/// Block means of one gyro: `samples` are (board time s, temperature deg C, rate deg/s,
/// table rate deg/s, segment index), in time order; blocks of `block_s` seconds, never
/// across a segment change.
pub fn blocks(samples: &[(f64, f64, f64, f64, usize)], block_s: f64) -> Vec<Block> {
    let mut out = Vec::new();
    let mut acc = (0.0, 0.0, 0.0, 0usize);
    let mut start: Option<(f64, usize)> = None;
    let flush = |acc: &mut (f64, f64, f64, usize), out: &mut Vec<Block>| {
        if acc.3 > 0 {
            let n = acc.3 as f64;
            out.push(Block {
                t_c: acc.0 / n,
                omega_dps: acc.1 / n,
                y_dps: acc.2 / n,
            });
        }
        *acc = (0.0, 0.0, 0.0, 0);
    };
    for &(t_s, temp, rate, omega, seg) in samples {
        match start {
            Some((t0, s0)) if s0 == seg && t_s - t0 < block_s => {}
            _ => {
                flush(&mut acc, &mut out);
                start = Some((t_s, seg));
            }
        }
        acc.0 += temp;
        acc.1 += omega;
        acc.2 += rate - omega;
        acc.3 += 1;
    }
    flush(&mut acc, &mut out);
    out
}

/// Fits one gyro's blocks (see the module doc). Errors say what the record lacks.
pub fn fit(blocks: &[Block], t_ref_c: f64) -> Result<ThermalFit, String> {
    let (lo, hi) = blocks
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), b| {
            (l.min(b.t_c), h.max(b.t_c))
        });
    let span_c = hi - lo;
    if span_c.is_nan() || span_c < 1.0 {
        return Err(format!(
            "the record spans {span_c:.2} degC: a temperature fit needs at least 1 degC (a chamber ramp)"
        ));
    }
    let quad = span_c >= QUADRATIC_SPAN_C;
    let turning = blocks.iter().any(|b| b.omega_dps != 0.0);
    // Regressors without the intercept (it cancels in differences): dT, dT^2, w, w dT, w dT^2.
    let row = |b: &Block| -> Vec<f64> {
        let d = b.t_c - t_ref_c;
        let mut r = vec![d];
        if quad {
            r.push(d * d);
        }
        if turning {
            r.extend([b.omega_dps, b.omega_dps * d]);
            if quad {
                r.push(b.omega_dps * d * d);
            }
        }
        r
    };
    let p = row(&blocks[0]).len();
    let diffs: Vec<(Vec<f64>, f64)> = blocks
        .windows(2)
        .map(|w| {
            let (a, b) = (row(&w[0]), row(&w[1]));
            (
                b.iter().zip(&a).map(|(x, y)| x - y).collect(),
                w[1].y_dps - w[0].y_dps,
            )
        })
        .collect();
    let m = diffs.len();
    if m < 4 * p + 4 {
        return Err(format!(
            "{} blocks: too few for {p} coefficients (a longer record or shorter --block)",
            blocks.len()
        ));
    }
    let x = nalgebra::DMatrix::from_fn(m, p, |i, j| diffs[i].0[j]);
    let y = nalgebra::DVector::from_iterator(m, diffs.iter().map(|d| d.1));
    let xtx = x.transpose() * &x;
    let xtx_inv = xtx
        .clone()
        .try_inverse()
        .ok_or("the temperatures and rates do not separate the coefficients (a flat record?)")?;
    let beta = &xtx_inv * (x.transpose() * &y);
    let e = &y - &x * &beta;
    // The residuals' autocovariance, pooled over the whole record (the differenced noise is
    // stationary and does not depend on the regressors), Bartlett-weighted over `lags`:
    // S = sum_l w_l g_l sum_t x_t x_{t-l}^T, both orders. (Newey-West's products
    // `x_t e_t e_{t-l} x_{t-l}` estimate the noise only where a regressor is large: for the
    // scale terms, the few blocks where the table's rate changes, and their intervals came
    // out 1.3x too narrow.)
    let lags = (1.5 * (m as f64).cbrt()).ceil() as usize;
    let gamma = |l: usize| (l..m).map(|t| e[t] * e[t - l]).sum::<f64>() / m as f64;
    let mut s = x.transpose() * &x * gamma(0);
    for l in 1..=lags.min(m - 1) {
        let w = 1.0 - l as f64 / (lags + 1) as f64;
        let mut c = nalgebra::DMatrix::zeros(p, p);
        for t in l..m {
            c += x.row(t).transpose() * x.row(t - l);
        }
        s += (&c + c.transpose()) * (w * gamma(l));
    }
    let cov = &xtx_inv * s * &xtx_inv * (m as f64 / (m - p) as f64);
    let coef = |j: usize, scale: f64| {
        let sd = cov[(j, j)].max(0.0).sqrt();
        let v = beta[j];
        Coefficient {
            value: v * scale,
            lo: (v - 1.96 * sd) * scale,
            hi: (v + 1.96 * sd) * scale,
        }
    };
    let mut j = 0;
    let bias1 = coef(j, 3600.0);
    j += 1;
    let mut bias2 = quad.then(|| {
        j += 1;
        coef(j - 1, 3600.0)
    });
    let (mut scale1, mut scale2) = (None, None);
    if turning {
        // k0 (the scale error at the reference) divides the per-degree terms: ppm of the
        // scale factor at the reference.
        let k0 = 1.0 + beta[j];
        j += 1;
        scale1 = Some(coef(j, 1e6 / k0));
        j += 1;
        if quad {
            scale2 = Some(coef(j, 1e6 / k0));
        }
    }
    // The output is (1 + s)(omega + b): its dT^2 term holds s1 b1 besides b2 (the scale
    // change of the bias itself). With the scale known, that part goes back to the scale.
    if let (Some(b2), Some(s1)) = (bias2.as_mut(), scale1) {
        let cross = 1e-6 * s1.value * bias1.value;
        b2.value -= cross;
        b2.lo -= cross;
        b2.hi -= cross;
    }
    // The intercept: the mean of what the fitted terms leave in the levels.
    let full: Vec<f64> = beta.iter().copied().collect();
    let b0 = blocks
        .iter()
        .map(|b| b.y_dps - row(b).iter().zip(&full).map(|(r, c)| r * c).sum::<f64>())
        .sum::<f64>()
        / blocks.len() as f64;
    Ok(ThermalFit {
        t_ref_c,
        bias_at_ref_dph: b0 * 3600.0,
        bias_dph_per_c: bias1,
        bias_dph_per_c2: bias2,
        scale_ppm_per_c: scale1,
        scale_ppm_per_c2: scale2,
        blocks: blocks.len(),
        span_c,
    })
}
