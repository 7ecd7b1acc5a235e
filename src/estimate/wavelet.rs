//! Offline wavelet denoising (the paper's comparison): Daubechies-4, 6 levels, periodic
//! extension, soft universal threshold `sigma sqrt(2 ln n)` with `sigma = median(|d_1|) /
//! 0.6745` from the finest details; each channel denoised, then averaged. The transform is
//! PyWavelets' `wavedec`/`waverec` with `mode="periodization"` (tools/wavelet_check.py
//! compares the outputs to 1e-9).

/// db4 reconstruction low-pass filter (PyWavelets `rec_lo`).
const H: [f64; 8] = [
    0.230_377_813_308_896_5,
    0.714_846_570_552_915_7,
    0.630_880_767_929_858_9,
    -0.027_983_769_416_859_854,
    -0.187_034_811_719_093_09,
    0.030_841_381_835_560_764,
    0.032_883_011_666_885_2,
    -0.010_597_401_785_069_032,
];

/// db4 reconstruction high-pass filter: `G[k] = (-1)^k H[7 - k]` (PyWavelets `rec_hi`).
const G: [f64; 8] = [H[7], -H[6], H[5], -H[4], H[3], -H[2], H[1], -H[0]];

/// Where filter tap 0 sits relative to sample `2 i` (PyWavelets' periodization alignment:
/// coefficient i reads samples `2 i - 3 .. 2 i + 4`, taken modulo n).
const OFFSET: usize = 3;

/// One level of the periodic transform of `x` (even length, at least 8): its
/// approximation into `a` and detail into `d` (half its length each).
///
/// Coefficient i reads samples `2 i - 3 .. 2 i + 4`: with `p_j = (x[2 j + 1], x[2 j + 2])`
/// the pairs from sample 1 on, `a_i = sum_l H[2l+1] p_{i-2+l}.1 + H[2l] p_{i-2+l}.0`
/// (l = 0..3), and the same with G for `d_i`: runs of pairs in one pass, which the
/// compiler turns into vector code. The first two and last two coefficients wrap around
/// the record's ends.
#[inline(always)]
fn forward(x: &[f64], a: &mut [f64], d: &mut [f64]) {
    let n = x.len();
    let half = n / 2;
    // Inside: i in 2 .. half - 2 (then i - 2 >= 0 and i + 2 < half); every run cut to the
    // same length, so that the loop has no bounds to check.
    if half > 4 {
        let k = half - 4;
        let run = |l: usize| &x[1 + 2 * l..1 + 2 * l + 2 * k];
        let (p0, p1, p2, p3) = (run(0), run(1), run(2), run(3));
        let (ai, di) = (&mut a[2..2 + k], &mut d[2..2 + k]);
        for j in 0..k {
            let (e1, o0) = (p0[2 * j + 1], p0[2 * j]);
            let (e2, o1) = (p1[2 * j + 1], p1[2 * j]);
            let (e3, o2) = (p2[2 * j + 1], p2[2 * j]);
            let (e4, o3) = (p3[2 * j + 1], p3[2 * j]);
            // In the order of the sums over l.
            let mut sa = 0.0;
            let mut sd = 0.0;
            sa += H[1] * e1 + H[0] * o0;
            sd += G[1] * e1 + G[0] * o0;
            sa += H[3] * e2 + H[2] * o1;
            sd += G[3] * e2 + G[2] * o1;
            sa += H[5] * e3 + H[4] * o2;
            sd += G[5] * e3 + G[4] * o2;
            sa += H[7] * e4 + H[6] * o3;
            sd += G[7] * e4 + G[6] * o3;
            ai[j] = sa;
            di[j] = sd;
        }
    }
    for i in (0..2.min(half)).chain(half.saturating_sub(2).max(2)..half) {
        let (mut sa, mut sd) = (0.0, 0.0);
        for k in 0..8 {
            let v = x[(2 * i + k + n - OFFSET) % n];
            sa += H[k] * v;
            sd += G[k] * v;
        }
        a[i] = sa;
        d[i] = sd;
    }
}

/// The inverse of [`forward`] (its transpose: the filters are orthonormal) into `x` (twice
/// as long as `a` and `d`), gathered per output pair: sample `2 m` takes the odd taps of
/// coefficients `m + 1, m, m - 1, m - 2`, sample `2 m + 1` the even taps of
/// `m + 2, m + 1, m, m - 1` (indices wrapping around near the ends).
#[inline(always)]
fn inverse(a: &[f64], d: &[f64], x: &mut [f64]) {
    let half = a.len();
    let tap = |k: usize, i: usize| H[k] * a[i] + G[k] * d[i];
    if half > 4 {
        // Inside: m in 2 .. half - 2, every run cut to the same length.
        let k = half - 4;
        // Coefficients m - 2 .. m + 2 of each.
        let [am2, am1, a0, ap1, ap2] = runs(a, k);
        let [dm2, dm1, d0, dp1, dp2] = runs(d, k);
        for (j, pair) in x[4..4 + 2 * k].chunks_exact_mut(2).enumerate() {
            let t = |h: usize, a: &[f64], d: &[f64]| H[h] * a[j] + G[h] * d[j];
            pair[0] = t(1, ap1, dp1) + t(3, a0, d0) + t(5, am1, dm1) + t(7, am2, dm2);
            pair[1] = t(0, ap2, dp2) + t(2, ap1, dp1) + t(4, a0, d0) + t(6, am1, dm1);
        }
    }
    for m in (0..2.min(half)).chain(half.saturating_sub(2).max(2)..half) {
        let at = |off: isize| (m as isize + off).rem_euclid(half as isize) as usize;
        x[2 * m] = tap(1, at(1)) + tap(3, at(0)) + tap(5, at(-1)) + tap(7, at(-2));
        x[2 * m + 1] = tap(0, at(2)) + tap(2, at(1)) + tap(4, at(0)) + tap(6, at(-1));
    }
}

/// The five runs of `k` values of `v` from 0, 1, 2, 3 and 4 on.
#[inline(always)]
fn runs(v: &[f64], k: usize) -> [&[f64]; 5] {
    std::array::from_fn(|s| &v[s..s + k])
}

/// Denoises one channel (`levels` levels; the signal is extended symmetrically to a
/// multiple of 2^levels and cropped back).
pub fn denoise(x: &[f64], levels: usize, threshold: bool) -> Vec<f64> {
    let n = x.len();
    if n < 16 {
        return x.to_vec();
    }
    let block = 1usize << levels;
    let padded_len = n.div_ceil(block) * block;
    let mut s: Vec<f64> = Vec::with_capacity(padded_len);
    s.extend_from_slice(x);
    let mut k = 0;
    while s.len() < padded_len {
        s.push(x[n - 1 - (k % n)]);
        k += 1;
    }
    // Compiled once more for the widest vector unit the CPU has (AVX2, AVX-512), chosen at
    // run time; no fused multiply-add (LLVM does not contract unless told), so the sums are
    // the same to the bit on any of them.
    let mut y = pulp::Arch::new().dispatch(Transform {
        s,
        levels,
        threshold,
    });
    y.truncate(n);
    y
}

/// The arguments of [`transform`], for `pulp`'s dispatch.
struct Transform {
    s: Vec<f64>,
    levels: usize,
    threshold: bool,
}

impl pulp::WithSimd for Transform {
    type Output = Vec<f64>;
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) -> Vec<f64> {
        transform(self.s, self.levels, self.threshold)
    }
}

/// [`denoise`]'s transform of the extended record `s`: `levels` levels down, the details
/// thresholded, back up. Each level's vectors are new and the old ones dropped: the
/// allocator hands back the memory just freed, already mapped (one buffer per kind for all
/// levels, or the levels' inputs kept to be rebuilt into, cost 3x more in fresh pages
/// than they saved).
#[inline(always)]
fn transform(s: Vec<f64>, levels: usize, threshold: bool) -> Vec<f64> {
    let len = s.len();
    let mut details: Vec<Vec<f64>> = Vec::with_capacity(levels);
    let mut a = s;
    for _ in 0..levels {
        if a.len() < 16 {
            break;
        }
        let half = a.len() / 2;
        let (mut na, mut d) = (vec![0.0; half], vec![0.0; half]);
        forward(&a, &mut na, &mut d);
        details.push(d);
        a = na;
    }
    if threshold && !details.is_empty() {
        let sigma = upper_median_abs(&details[0]) / 0.6745;
        let lambda = sigma * (2.0 * (len as f64).ln()).sqrt();
        for d in &mut details {
            for v in d.iter_mut() {
                *v = v.signum() * (v.abs() - lambda).max(0.0);
            }
        }
    }
    for d in details.iter().rev() {
        let mut x = vec![0.0; 2 * d.len()];
        inverse(&a, d, &mut x);
        a = x;
    }
    a
}

/// The element at `len / 2` of the sorted `|v|` (the upper median), exactly, in about one
/// pass: bounds around it from an evenly spaced sample, then only the values between them
/// selected from (any other input, where the bounds miss it, selects from all).
#[inline(always)]
fn upper_median_abs(v: &[f64]) -> f64 {
    const SAMPLE: usize = 2048;
    // Ranks either side of the sample's median: 4.2 standard deviations of its rank.
    const SPREAD: usize = 96;
    let mid = v.len() / 2;
    if v.len() >= 4 * SAMPLE {
        let mut sample: Vec<f64> = (0..SAMPLE).map(|i| v[i * v.len() / SAMPLE].abs()).collect();
        sample.sort_unstable_by(f64::total_cmp);
        let (lo, hi) = (sample[SAMPLE / 2 - SPREAD], sample[SAMPLE / 2 + SPREAD]);
        // Without a branch on the values: each is written at the end of `between`, which
        // grows by one when it is in the bounds.
        let mut below = 0usize;
        let mut between = vec![0.0; v.len() / 8 + 1];
        let last = between.len() - 1;
        let mut count = 0usize;
        for x in v {
            let a = x.abs();
            below += usize::from(a < lo);
            between[count.min(last)] = a;
            count += usize::from(a >= lo && a <= hi);
        }
        if count <= last && below <= mid && mid < below + count {
            return *between[..count]
                .select_nth_unstable_by(mid - below, f64::total_cmp)
                .1;
        }
    }
    let mut abs: Vec<f64> = v.iter().map(|x| x.abs()).collect();
    *abs.select_nth_unstable_by(mid, f64::total_cmp).1
}

/// The paper's comparison: each channel denoised (db4, 6 levels), then the average.
/// `channels[i][k]` is gyro i at sample k; returns the fused rate per sample.
pub fn wavelet_mean(channels: &[Vec<f64>]) -> Vec<f64> {
    let den: Vec<Vec<f64>> = channels.iter().map(|c| denoise(c, 6, true)).collect();
    let n = den[0].len();
    (0..n)
        .map(|k| den.iter().map(|c| c[k]).sum::<f64>() / den.len() as f64)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reconstructs_perfectly_without_threshold() {
        let x: Vec<f64> = (0..1000)
            .map(|k| (k as f64 * 0.37).sin() + 0.01 * k as f64)
            .collect();
        let y = denoise(&x, 6, false);
        let worst = x
            .iter()
            .zip(&y)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(worst < 1e-9, "{worst}");
    }

    #[test]
    fn the_upper_median_is_the_sorted_middle() {
        // Random, sorted, constant, with ties, with a far tail, short: the element a full
        // sort puts at len / 2.
        let mut x = 0x2545_F491_4F6C_DD1Du64;
        let mut rand = move || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let random: Vec<f64> = (0..100_001).map(|_| rand()).collect();
        let mut sorted = random.clone();
        sorted.sort_by(f64::total_cmp);
        let ties: Vec<f64> = random.iter().map(|v| (v * 20.0).round()).collect();
        let tail: Vec<f64> = random
            .iter()
            .enumerate()
            .map(|(i, v)| if i % 3 == 0 { v * 1e9 } else { *v })
            .collect();
        for v in [
            random,
            sorted,
            vec![0.25; 50_000],
            ties,
            tail,
            vec![3.0, -1.0, 2.0],
        ] {
            let mut abs: Vec<f64> = v.iter().map(|x| x.abs()).collect();
            abs.sort_by(f64::total_cmp);
            assert_eq!(upper_median_abs(&v), abs[abs.len() / 2]);
        }
    }

    #[test]
    fn the_high_pass_is_the_quadrature_mirror_of_the_low_pass() {
        for k in 0..8 {
            let s = if k % 2 == 0 { 1.0 } else { -1.0 };
            assert_eq!(G[k], s * H[7 - k]);
        }
    }

    #[test]
    fn filter_is_orthonormal() {
        let s: f64 = H.iter().sum();
        assert!((s - 2f64.sqrt()).abs() < 1e-12);
        let e: f64 = H.iter().map(|h| h * h).sum();
        assert!((e - 1.0).abs() < 1e-12);
    }
}
