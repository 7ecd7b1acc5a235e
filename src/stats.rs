//! Statistics both the estimators (fault thresholds) and the noise analysis (confidence
//! intervals) use: the chi-square distribution; and the two figures of a first-order
//! Gauss-Markov process's Allan deviation with which `allan --model` picks the bias
//! instability's correlation time and the filters size its sigma. Pure math; imports
//! nothing of the crate.

/// Peak of the Allan deviation of a unit-variance first-order Gauss-Markov process, a
/// fraction of its sigma (dimensionless; tested against `noise::process::gm_avar_unit`).
pub const GM_ADEV_PEAK: f64 = 0.617_36;

/// Where that peak lies: averaging time over correlation time, `tau / Tc` (dimensionless).
pub const GM_ADEV_PEAK_TAU_RATIO: f64 = 1.8926;

/// Two-sided 95 % point of Student's t with `nu` degrees of freedom (dimensionless): the `t`
/// with `P(|T_nu| <= t) = 0.95`. Exact table values (to 1e-6) for `nu` = 1 ..= 30, the
/// Cornish-Fisher expansion to the fourth order above (error below 1e-6 there); `nu` is
/// rounded down, and below 1 it is taken as 1. What a spread estimated from `nu + 1`
/// bootstrap copies must be multiplied by in place of the normal 1.96.
pub fn t95(nu: usize) -> f64 {
    const TABLE: [f64; 30] = [
        12.706_205, 4.302_653, 3.182_446, 2.776_445, 2.570_582, 2.446_912, 2.364_624, 2.306_004,
        2.262_157, 2.228_139, 2.200_985, 2.178_813, 2.160_369, 2.144_787, 2.131_450, 2.119_905,
        2.109_816, 2.100_922, 2.093_024, 2.085_963, 2.079_614, 2.073_873, 2.068_658, 2.063_899,
        2.059_539, 2.055_529, 2.051_831, 2.048_407, 2.045_230, 2.042_272,
    ];
    let nu = nu.max(1);
    if nu <= TABLE.len() {
        return TABLE[nu - 1];
    }
    let (z, v) = (1.959_963_984_540_054f64, nu as f64);
    let (z2, z3) = (z * z, z * z * z);
    let (z5, z7, z9) = (z3 * z2, z3 * z2 * z2, z3 * z3 * z3);
    z + (z3 + z) / (4.0 * v)
        + (5.0 * z5 + 16.0 * z3 + 3.0 * z) / (96.0 * v * v)
        + (3.0 * z7 + 19.0 * z5 + 17.0 * z3 - 15.0 * z) / (384.0 * v.powi(3))
        + (79.0 * z9 + 776.0 * z7 + 1482.0 * z5 - 1920.0 * z3 - 945.0 * z) / (92_160.0 * v.powi(4))
}

/// Chi-square quantile: the `x` with `P(chi2_nu <= x) = p`, for any `nu > 0` (also the
/// fractional, small ones the long-tau end of a curve has), by bisection on the regularised
/// incomplete gamma function to 1e-12 relative. (The Wilson-Hilferty approximation used
/// before is good above nu of about 3 and fails near 1, where it made the upper bound
/// thousands of times the deviation.)
pub fn chi2_quantile(nu: f64, p: f64) -> f64 {
    let (mut lo, mut hi) = (0.0f64, nu.max(1.0));
    while chi2_cdf(nu, hi) < p {
        hi *= 2.0;
    }
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if chi2_cdf(nu, mid) < p {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi - lo <= 1e-12 * hi {
            break;
        }
    }
    0.5 * (lo + hi)
}

/// `P(chi2_nu <= x)`: the regularised lower incomplete gamma `P(nu / 2, x / 2)` (series below
/// `a + 1`, continued fraction above; Numerical Recipes 6.2).
pub fn chi2_cdf(nu: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    let (a, x) = (nu / 2.0, x / 2.0);
    let front = (-x + a * x.ln() - ln_gamma(a)).exp();
    if x < a + 1.0 {
        let (mut term, mut sum, mut ap) = (1.0 / a, 1.0 / a, a);
        for _ in 0..1000 {
            ap += 1.0;
            term *= x / ap;
            sum += term;
            if term.abs() < sum.abs() * 1e-16 {
                break;
            }
        }
        (sum * front).min(1.0)
    } else {
        // Lentz's method for the continued fraction of Q(a, x).
        let tiny = 1e-300;
        let mut b = x + 1.0 - a;
        let mut c = 1.0 / tiny;
        let mut d = 1.0 / b;
        let mut h = d;
        for i in 1..1000 {
            let an = -(i as f64) * (i as f64 - a);
            b += 2.0;
            d = an * d + b;
            if d.abs() < tiny {
                d = tiny;
            }
            c = b + an / c;
            if c.abs() < tiny {
                c = tiny;
            }
            d = 1.0 / d;
            let del = d * c;
            h *= del;
            if (del - 1.0).abs() < 1e-16 {
                break;
            }
        }
        (1.0 - front * h).max(0.0)
    }
}

/// Natural log of the gamma function (Lanczos, g = 7, 9 terms; 1e-15 relative).
fn ln_gamma(x: f64) -> f64 {
    const G: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        // Reflection.
        let pi = std::f64::consts::PI;
        return (pi / (pi * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut a = G[0];
    let t = x + 7.5;
    for (i, g) in G.iter().enumerate().skip(1) {
        a += g / (x + i as f64);
    }
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

#[cfg(test)]
mod tests {
    use super::t95;

    #[test]
    fn student_t_points_match_the_table_and_the_normal_limit() {
        // scipy.stats.t.ppf(0.975, nu) for nu = 19, 31, 40, 100.
        assert!((t95(19) - 2.093_024).abs() < 1e-6);
        assert!((t95(31) - 2.039_513_446).abs() < 1e-7);
        assert!((t95(40) - 2.021_075_390).abs() < 1e-7);
        assert!((t95(100) - 1.983_971_519).abs() < 1e-8);
        assert!((t95(1_000_000) - 1.959_964).abs() < 1e-5);
        assert_eq!(t95(0), t95(1));
        // Decreasing in nu across the table's end.
        assert!(t95(30) > t95(31) && t95(31) > t95(32));
    }
}
