//! Times the Allan deviation on raw little-endian f64 rate data (written by
//! tools/bench_allan.py): octave taus over the whole file, dense taus (every distinct cluster
//! size on a 20-per-decade grid) over its first 1e6 samples, every cluster size over its
//! first 1e5. Prints JSON.

use gyrobridge::noise::allan;
use std::time::Instant;

fn main() {
    let path = std::env::args()
        .nth(1)
        .expect("usage: allan_bench FILE.f64");
    let bytes = std::fs::read(&path).expect("read");
    let y: Vec<f64> = bytes
        .chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")))
        .collect();
    let best = |f: &dyn Fn() -> usize| {
        (0..3)
            .map(|_| {
                let t = Instant::now();
                std::hint::black_box(f());
                t.elapsed().as_secs_f64()
            })
            .fold(f64::INFINITY, f64::min)
    };
    let octave_s = best(&|| allan::oadev_octave(&y, 0.01).len());
    let cumsum_s = best(&|| allan::cumsum(&y).len());
    let s = allan::cumsum(&y);
    let oct = allan::octave_sizes(y.len());
    let pass_s = best(&|| allan::oadev_from_cumsum(&s, 0.01, &oct).len());
    let dense_n = y.len().min(1_000_000);
    let sizes = allan::dense_sizes(dense_n, 20);
    let dense_s = best(&|| allan::oadev_at_sizes(&y[..dense_n], 0.01, &sizes).len());
    let all_n = y.len().min(100_000);
    let every: Vec<usize> = (1..=all_n / 2).collect();
    let all_s = best(&|| allan::oadev_at_sizes(&y[..all_n], 0.01, &every).len());
    println!(
        "{{\"samples\":{},\"octave_s\":{octave_s},\"cumsum_s\":{cumsum_s},\"pass_s\":{pass_s},\"dense_samples\":{dense_n},\"dense_taus\":{},\"dense_s\":{dense_s},\"all_samples\":{all_n},\"all_s\":{all_s}}}",
        y.len(),
        sizes.len()
    );
}
