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

/// One level of the periodic transform: approximation and detail of `x` (even length,
/// at least 8).
///
/// Coefficient i reads samples `2 i - 3 .. 2 i + 4`: with the record split into its even
/// samples `e` and odd samples `o`, `a_i = sum_l H[2l+1] e[i-1+l] + H[2l] o[i-2+l]`
/// (l = 0..3), and the same with G for `d_i`: eight shifted runs of contiguous samples,
/// which the compiler turns into vector code. The first two and last two coefficients
/// wrap around the record's ends.
fn forward(x: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let n = x.len();
    let half = n / 2;
    let (e, o): (Vec<f64>, Vec<f64>) = x.chunks_exact(2).map(|p| (p[0], p[1])).unzip();
    let mut a = vec![0.0; half];
    let mut d = vec![0.0; half];
    // Inside: i in 2 .. half - 2 (then i - 2 >= 0 and i + 2 < half).
    if half > 4 {
        let inside = half - 4;
        for l in 0..4 {
            let (he, ho, ge, go) = (H[2 * l + 1], H[2 * l], G[2 * l + 1], G[2 * l]);
            let (es, os) = (&e[1 + l..1 + l + inside], &o[l..l + inside]);
            for (((ai, di), &ev), &ov) in a[2..half - 2]
                .iter_mut()
                .zip(&mut d[2..half - 2])
                .zip(es)
                .zip(os)
            {
                *ai += he * ev + ho * ov;
                *di += ge * ev + go * ov;
            }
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
    (a, d)
}

/// The inverse of [`forward`] (its transpose: the filters are orthonormal), gathered per
/// output pair: sample `2 m` takes the odd taps of coefficients `m + 1, m, m - 1, m - 2`,
/// sample `2 m + 1` the even taps of `m + 2, m + 1, m, m - 1` (indices wrapping around
/// near the ends).
fn inverse(a: &[f64], d: &[f64]) -> Vec<f64> {
    let half = a.len();
    let mut x = vec![0.0; 2 * half];
    let tap = |k: usize, i: usize| H[k] * a[i] + G[k] * d[i];
    for (m, pair) in x.chunks_exact_mut(2).enumerate() {
        let (even, odd) = if m >= 2 && m + 2 < half {
            (
                tap(1, m + 1) + tap(3, m) + tap(5, m - 1) + tap(7, m - 2),
                tap(0, m + 2) + tap(2, m + 1) + tap(4, m) + tap(6, m - 1),
            )
        } else {
            let at = |off: isize| (m as isize + off).rem_euclid(half as isize) as usize;
            (
                tap(1, at(1)) + tap(3, at(0)) + tap(5, at(-1)) + tap(7, at(-2)),
                tap(0, at(2)) + tap(2, at(1)) + tap(4, at(0)) + tap(6, at(-1)),
            )
        };
        pair[0] = even;
        pair[1] = odd;
    }
    x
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
    let mut s: Vec<f64> = x.to_vec();
    let mut k = 0;
    while s.len() < padded_len {
        s.push(x[n - 1 - (k % n)]);
        k += 1;
    }
    let mut details = Vec::with_capacity(levels);
    let mut a = s;
    for _ in 0..levels {
        if a.len() < 16 {
            break;
        }
        let (na, d) = forward(&a);
        details.push(d);
        a = na;
    }
    if threshold && !details.is_empty() {
        // The element at len / 2 of the sorted |d_1| (the upper median), found in O(n).
        let mut abs: Vec<f64> = details[0].iter().map(|v| v.abs()).collect();
        let mid = abs.len() / 2;
        let sigma = *abs.select_nth_unstable_by(mid, f64::total_cmp).1 / 0.6745;
        let lambda = sigma * (2.0 * (padded_len as f64).ln()).sqrt();
        for d in &mut details {
            for v in d.iter_mut() {
                *v = v.signum() * (v.abs() - lambda).max(0.0);
            }
        }
    }
    for d in details.iter().rev() {
        a = inverse(&a, d);
    }
    a.truncate(n);
    a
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
