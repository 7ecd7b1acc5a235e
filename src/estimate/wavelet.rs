//! Offline wavelet denoising (the paper's comparison): Daubechies-4, 6 levels, periodic
//! extension, soft universal threshold `sigma sqrt(2 ln n)` with `sigma = median(|d_1|) /
//! 0.6745` from the finest details; each channel denoised, then averaged.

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

fn g(k: usize) -> f64 {
    let s = if k.is_multiple_of(2) { 1.0 } else { -1.0 };
    s * H[7 - k]
}

fn forward(x: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let n = x.len();
    let half = n / 2;
    let mut a = vec![0.0; half];
    let mut d = vec![0.0; half];
    for i in 0..half {
        let (mut sa, mut sd) = (0.0, 0.0);
        for k in 0..8 {
            let v = x[(2 * i + k) % n];
            sa += H[k] * v;
            sd += g(k) * v;
        }
        a[i] = sa;
        d[i] = sd;
    }
    (a, d)
}

fn inverse(a: &[f64], d: &[f64]) -> Vec<f64> {
    let n = a.len() * 2;
    let mut x = vec![0.0; n];
    for i in 0..a.len() {
        for k in 0..8 {
            x[(2 * i + k) % n] += H[k] * a[i] + g(k) * d[i];
        }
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
        let mut abs: Vec<f64> = details[0].iter().map(|v| v.abs()).collect();
        abs.sort_by(f64::total_cmp);
        let sigma = abs[abs.len() / 2] / 0.6745;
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
    fn filter_is_orthonormal() {
        let s: f64 = H.iter().sum();
        assert!((s - 2f64.sqrt()).abs() < 1e-12);
        let e: f64 = H.iter().map(|h| h * h).sum();
        assert!((e - 1.0).abs() < 1e-12);
    }
}
