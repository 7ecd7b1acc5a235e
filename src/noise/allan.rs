//! Overlapping Allan deviation from cumulative sums, O(n) per cluster size.
//!
//! For rate samples `y_k` at period `T`, cluster size `m` (tau = m T) and the cumulative
//! sum `S_k = sum_{j<k} y_j` (so that `x_k = T S_k` is the angle), the overlapping Allan
//! variance is `AVAR(tau) = sum_{k=0}^{n-2m} (S_{k+2m} - 2 S_{k+m} + S_k)^2 / (2 m^2 (n - 2m + 1))`
//! (IEEE 1139 / 952, the same estimator as allantools' `oadev` with rate data).

/// One point of an Allan deviation curve.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct AdevPoint {
    /// Averaging time, s.
    pub tau_s: f64,
    /// Cluster size in samples.
    pub m: usize,
    /// Overlapping Allan deviation, in the unit of the data.
    pub adev: f64,
    /// Number of overlapping second differences used.
    pub terms: usize,
}

/// Cumulative sums `S_0 = 0, S_{k+1} = S_k + (y_k - mean)` of the mean-removed data. The
/// Allan variance only sees second differences of S, in which a constant rate cancels
/// exactly; removing it first keeps S a small random walk, so that plain summation loses
/// no precision to the large values a rate offset would build up.
pub fn cumsum(y: &[f64]) -> Vec<f64> {
    let mean = if y.is_empty() {
        0.0
    } else {
        y.iter().sum::<f64>() / y.len() as f64
    };
    let mut s = Vec::with_capacity(y.len() + 1);
    s.push(0.0);
    let mut sum = 0.0f64;
    s.extend(y.iter().map(|&v| {
        sum += v - mean;
        sum
    }));
    s
}

/// Overlapping ADEV at cluster size `m` from cumulative sums `s` (length n + 1); `None` when
/// `2 m > n`.
pub fn oadev_at(s: &[f64], m: usize, dt_s: f64) -> Option<AdevPoint> {
    let n = s.len() - 1;
    if m == 0 || 2 * m > n {
        return None;
    }
    let terms = n - 2 * m + 1;
    // Eight independent accumulators: the compiler may then vectorise the sum (a single
    // floating-point accumulator forces a serial chain).
    let (a, b, c) = (&s[2 * m..2 * m + terms], &s[m..m + terms], &s[..terms]);
    let mut lanes = [0.0f64; 8];
    let mut ca = a.chunks_exact(8);
    let mut cb = b.chunks_exact(8);
    let mut cc = c.chunks_exact(8);
    for ((x, y), z) in (&mut ca).zip(&mut cb).zip(&mut cc) {
        for l in 0..8 {
            let d = x[l] - 2.0 * y[l] + z[l];
            lanes[l] += d * d;
        }
    }
    let mut acc: f64 = lanes.iter().sum();
    for ((x, y), z) in ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .zip(cc.remainder())
    {
        let d = x - 2.0 * y + z;
        acc += d * d;
    }
    let avar = acc / (2.0 * (m * m) as f64 * terms as f64);
    Some(AdevPoint {
        tau_s: m as f64 * dt_s,
        m,
        adev: avar.sqrt(),
        terms,
    })
}

/// Overlapping ADEV at octave-spaced cluster sizes 1, 2, 4, ... up to n / 2.
pub fn oadev_octave(y: &[f64], dt_s: f64) -> Vec<AdevPoint> {
    oadev_at_sizes(y, dt_s, &octave_sizes(y.len()))
}

/// Cluster sizes 1, 2, 4, ... with 2 m <= n.
pub fn octave_sizes(n: usize) -> Vec<usize> {
    std::iter::successors(Some(1usize), |m| Some(m * 2))
        .take_while(|m| 2 * m <= n)
        .collect()
}

/// Every distinct cluster size on a grid of `per_decade` points per decade, 1 ..= n / 2.
/// (Every integer size would be O(n^2); a fit or a plot needs the curve, not every size.)
pub fn dense_sizes(n: usize, per_decade: usize) -> Vec<usize> {
    let mut out: Vec<usize> = Vec::new();
    let max = n / 2;
    let mut k = 0usize;
    loop {
        let m = 10f64.powf(k as f64 / per_decade as f64).round() as usize;
        if m > max {
            break;
        }
        if out.last() != Some(&m) {
            out.push(m);
        }
        k += 1;
    }
    out
}

/// Overlapping ADEV at the given cluster sizes.
pub fn oadev_at_sizes(y: &[f64], dt_s: f64, sizes: &[usize]) -> Vec<AdevPoint> {
    oadev_from_cumsum(&cumsum(y), dt_s, sizes)
}

/// Samples per block of [`oadev_from_cumsum`]: the windows of one block, for every size,
/// stay in the core's cache.
const BLOCK: usize = 4096;

/// Overlapping ADEV at the given cluster sizes from cumulative sums `s` (length n + 1), all
/// sizes in one pass over the data: block by block, each size adds its terms of that block.
/// A size reads the windows at offsets 0, m and 2 m of the block; octave sizes share them
/// (2 m is the next size's m), and small offsets stay in cache, so the data streams from
/// memory about once per distinct large offset instead of three times per size. Sizes with
/// `2 m > n` are left out. The sum of each size runs over eight lanes in the same order as
/// [`oadev_at`], so the two agree to the last bits.
pub fn oadev_from_cumsum(s: &[f64], dt_s: f64, sizes: &[usize]) -> Vec<AdevPoint> {
    let n = s.len().saturating_sub(1);
    let valid: Vec<usize> = sizes
        .iter()
        .copied()
        .filter(|&m| m > 0 && 2 * m <= n)
        .collect();
    let mut lanes = vec![[0.0f64; 8]; valid.len()];
    let mut rest = vec![0.0f64; valid.len()];
    let mut k0 = 0;
    while k0 < n {
        for (j, &m) in valid.iter().enumerate() {
            let terms = n - 2 * m + 1;
            if k0 >= terms {
                continue;
            }
            let end = (k0 + BLOCK).min(terms);
            let (a, b, c) = (
                &s[k0 + 2 * m..end + 2 * m],
                &s[k0 + m..end + m],
                &s[k0..end],
            );
            let l = &mut lanes[j];
            let mut ca = a.chunks_exact(8);
            let mut cb = b.chunks_exact(8);
            let mut cc = c.chunks_exact(8);
            for ((x, y), z) in (&mut ca).zip(&mut cb).zip(&mut cc) {
                for i in 0..8 {
                    let d = x[i] - 2.0 * y[i] + z[i];
                    l[i] += d * d;
                }
            }
            // Only the last block of a size has a remainder (BLOCK is a multiple of 8).
            for ((x, y), z) in ca
                .remainder()
                .iter()
                .zip(cb.remainder())
                .zip(cc.remainder())
            {
                let d = x - 2.0 * y + z;
                rest[j] += d * d;
            }
        }
        k0 += BLOCK;
    }
    valid
        .iter()
        .enumerate()
        .map(|(j, &m)| {
            let terms = n - 2 * m + 1;
            let acc = lanes[j].iter().sum::<f64>() + rest[j];
            let avar = acc / (2.0 * (m * m) as f64 * terms as f64);
            AdevPoint {
                tau_s: m as f64 * dt_s,
                m,
                adev: avar.sqrt(),
                terms,
            }
        })
        .collect()
}

/// Modified Allan deviation at cluster size `m` from cumulative sums `s` (length n + 1), in
/// the unit of the data; `None` when `3 m > n + 1`. With the second differences
/// `d_i = S_{i+2m} - 2 S_{i+m} + S_i`, `MVAR = sum_j (sum_{i=j}^{j+m-1} d_i)^2 / (2 m^4 (N -
/// 3m + 1))` over the `N = n + 1` phase points (IEEE 1139; allantools' `mdev` with rate
/// data). The inner sums slide (one add and one subtract per step), so it is O(n) per size.
pub fn mdev_at(s: &[f64], m: usize, dt_s: f64) -> Option<AdevPoint> {
    let big_n = s.len();
    if m == 0 || 3 * m > big_n {
        return None;
    }
    let terms = big_n - 3 * m + 1;
    let d = |i: usize| s[i + 2 * m] - 2.0 * s[i + m] + s[i];
    let mut w: f64 = (0..m).map(d).sum();
    let mut acc = w * w;
    for j in 1..terms {
        w += d(j + m - 1) - d(j - 1);
        acc += w * w;
    }
    let mvar = acc / (2.0 * (m as f64).powi(4) * terms as f64);
    Some(AdevPoint {
        tau_s: m as f64 * dt_s,
        m,
        adev: mvar.sqrt(),
        terms,
    })
}

/// Time deviation from a modified Allan deviation point: `TDEV = tau MDEV / sqrt(3)`, in the
/// unit of the data times seconds (deg for rates in deg/s: the angle's deviation).
pub fn tdev(p: &AdevPoint) -> f64 {
    p.tau_s * p.adev / 3f64.sqrt()
}

/// Equivalent degrees of freedom of an overlapping Allan variance at cluster size `m` over
/// `n` samples, for white rate noise (white FM; the ARW region), from Howe, Allan and Barnes
/// (1981): `edf = (3 (n - 1) / (2 m) - 2 (n - 2) / n) * 4 m^2 / (4 m^2 + 5)`, at least 1.
pub fn edf_white(n: usize, m: usize) -> f64 {
    let (n, m) = (n as f64, m as f64);
    ((3.0 * (n - 1.0) / (2.0 * m) - 2.0 * (n - 2.0) / n) * 4.0 * m * m / (4.0 * m * m + 5.0))
        .max(1.0)
}

/// Chi-square quantile with `nu` degrees of freedom at the standard-normal quantile `z`
/// (Wilson-Hilferty approximation).
pub fn chi2_quantile(nu: f64, z: f64) -> f64 {
    let a = 2.0 / (9.0 * nu);
    (nu * (1.0 - a + z * a.sqrt()).powi(3)).max(1e-12)
}

/// Equivalent degrees of freedom of an overlapping Allan variance at cluster size `m` over
/// `n` samples for random-walk rate noise (random-walk FM; the RRW region), Howe, Allan and
/// Barnes (1981) with `N = n + 1` phase points:
/// `edf = (N - 2) / m * ((N - 1)^2 - 3 m (N - 1) + 4 m^2) / (N - 3)^2`, at least 1.
pub fn edf_random_walk(n: usize, m: usize) -> f64 {
    let (big_n, m) = (n as f64 + 1.0, m as f64);
    ((big_n - 2.0) / m * ((big_n - 1.0).powi(2) - 3.0 * m * (big_n - 1.0) + 4.0 * m * m)
        / (big_n - 3.0).powi(2))
    .max(1.0)
}

/// The smaller of [`edf_white`] and [`edf_random_walk`]: honest whichever of the two (or the
/// flicker noise between them) dominates at that tau.
pub fn edf_conservative(n: usize, m: usize) -> f64 {
    edf_white(n, m).min(edf_random_walk(n, m))
}

/// 95 % confidence interval (lo, hi) of an ADEV point from its [`edf_conservative`]:
/// `AVAR * edf / chi2(0.975)` .. `AVAR * edf / chi2(0.025)`.
pub fn ci95(p: &AdevPoint, n: usize) -> (f64, f64) {
    let edf = edf_conservative(n, p.m);
    let lo = (edf / chi2_quantile(edf, 1.959_964)).sqrt();
    let hi = (edf / chi2_quantile(edf, -1.959_964)).sqrt();
    (p.adev * lo, p.adev * hi)
}

/// Cross Allan variance of two channels at each cluster size (Vaccaro & Zaki 2017):
/// `(AVAR(x + y) - AVAR(x - y)) / 4`, in the squared unit of the data.
pub fn cross_avar(x: &[f64], y: &[f64], dt_s: f64, sizes: &[usize]) -> Vec<(f64, f64)> {
    let sum: Vec<f64> = x.iter().zip(y).map(|(a, b)| a + b).collect();
    let diff: Vec<f64> = x.iter().zip(y).map(|(a, b)| a - b).collect();
    let a = oadev_at_sizes(&sum, dt_s, sizes);
    let b = oadev_at_sizes(&diff, dt_s, sizes);
    a.iter()
        .zip(&b)
        .map(|(p, q)| (p.tau_s, (p.adev * p.adev - q.adev * q.adev) / 4.0))
        .collect()
}

/// The classic IEEE 952 read-offs from an ADEV curve of data in deg/h, returned as
/// (N deg/sqrt(h), B deg/h, K deg/h/sqrt(h)): N = ADEV(1 s) / 60, B = min ADEV / 0.664,
/// K = 60 ADEV(3 s). Interpolated log-log between curve points; `None` where the curve does
/// not reach. (Read-offs assume one term dominates at that tau; the weighted fit of all terms
/// is the better estimate.)
pub fn readoffs_dph(curve: &[AdevPoint]) -> (Option<f64>, Option<f64>, Option<f64>) {
    let at = |tau: f64| -> Option<f64> {
        let i = curve.iter().position(|p| p.tau_s >= tau)?;
        if i == 0 {
            return (curve[0].tau_s == tau).then_some(curve[0].adev);
        }
        let (a, b) = (curve[i - 1], curve[i]);
        let f = (tau.ln() - a.tau_s.ln()) / (b.tau_s.ln() - a.tau_s.ln());
        Some((a.adev.ln() + f * (b.adev.ln() - a.adev.ln())).exp())
    };
    // ARW: sigma(tau) = N / sqrt(tau); N[deg/sqrt(h)] = sigma_dph(1 s) * sqrt(1 s in h) =
    // sigma_dph(1 s) / 60.
    let arw = at(1.0).map(|s| s / 60.0);
    let bi = curve
        .iter()
        .map(|p| p.adev)
        .fold(None, |m: Option<f64>, v| Some(m.map_or(v, |m| m.min(v))))
        .map(|m| m / 0.664);
    // RRW: sigma(tau) = K sqrt(tau / 3); at tau = 3 s sigma = K [deg/h/sqrt(s)] ->
    // K[deg/h/sqrt(h)] = sigma_dph(3 s) * 60.
    let rrw = at(3.0).map(|s| s * 60.0);
    (arw, bi, rrw)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};

    #[test]
    fn white_noise_falls_as_one_over_sqrt_tau() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let y: Vec<f64> = (0..200_000)
            .map(|_| {
                let z: f64 = StandardNormal.sample(&mut rng);
                z
            })
            .collect();
        let c = oadev_octave(&y, 0.01);
        assert!((c[0].adev - 1.0).abs() < 0.01);
        let p = c.iter().find(|p| p.m == 64).unwrap();
        assert!((p.adev * 8.0 - 1.0).abs() < 0.05, "{}", p.adev * 8.0);
    }

    #[test]
    fn matches_the_direct_definition() {
        let y: Vec<f64> = (0..50).map(|k| ((k * 37) % 11) as f64 - 5.0).collect();
        let m = 3;
        let avg = |k: usize| y[k..k + m].iter().sum::<f64>() / m as f64;
        let terms = y.len() - 2 * m + 1;
        let direct = ((0..terms)
            .map(|k| (avg(k + m) - avg(k)).powi(2))
            .sum::<f64>()
            / (2.0 * terms as f64))
            .sqrt();
        let fast = oadev_at(&cumsum(&y), m, 1.0).unwrap().adev;
        assert!((direct - fast).abs() < 1e-12);
    }

    #[test]
    fn modified_deviation_matches_its_definition_and_falls_as_tau_to_the_minus_1_5_for_white_noise()
    {
        let y: Vec<f64> = (0..60).map(|k| ((k * 37) % 11) as f64 - 5.0).collect();
        let m = 4;
        // Phase points x_0 = 0, x_k = sum of the first k rates (T = 1).
        let mut x = vec![0.0];
        for v in &y {
            x.push(x.last().unwrap() + v);
        }
        let n = x.len();
        let terms = n - 3 * m + 1;
        let direct = ((0..terms)
            .map(|j| {
                (j..j + m)
                    .map(|i| x[i + 2 * m] - 2.0 * x[i + m] + x[i])
                    .sum::<f64>()
                    .powi(2)
            })
            .sum::<f64>()
            / (2.0 * (m as f64).powi(4) * terms as f64))
            .sqrt();
        let fast = mdev_at(&cumsum(&y), m, 1.0).unwrap().adev;
        assert!((direct - fast).abs() < 1e-12 * direct, "{direct} {fast}");
        // White rate noise: MDEV ~ tau^-1/2 too, but below ADEV by sqrt(1/2) at large m.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        let y: Vec<f64> = (0..200_000)
            .map(|_| StandardNormal.sample(&mut rng))
            .collect();
        let s = cumsum(&y);
        let a = oadev_at(&s, 64, 1.0).unwrap().adev;
        let md = mdev_at(&s, 64, 1.0).unwrap().adev;
        assert!((md / a - 0.5f64.sqrt()).abs() < 0.05, "{}", md / a);
    }

    #[test]
    fn the_one_pass_over_all_sizes_equals_size_by_size() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let y: Vec<f64> = (0..3 * BLOCK + 77)
            .map(|_| StandardNormal.sample(&mut rng))
            .collect();
        let s = cumsum(&y);
        let sizes: Vec<usize> = (1..=y.len() / 2 + 3).collect();
        let all = oadev_from_cumsum(&s, 0.01, &sizes);
        assert_eq!(all.len(), y.len() / 2);
        for p in &all {
            let q = oadev_at(&s, p.m, 0.01).unwrap();
            assert_eq!(p.terms, q.terms);
            assert!((p.adev / q.adev - 1.0).abs() < 1e-13, "m = {}", p.m);
        }
    }
}
