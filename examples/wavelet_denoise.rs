//! Denoises little-endian f64 samples with the wavelet baseline (`estimate::wavelet::denoise`:
//! db4, 6 levels, soft universal threshold) and writes them back, with the time per
//! sample on stderr (for tools/wavelet_check.py, which compares with PyWavelets).
//! Usage: cargo run --release --example wavelet_denoise -- IN.f64 OUT.f64 [REPEATS]

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let bytes = std::fs::read(&args[1]).expect("input");
    let x: Vec<f64> = bytes
        .chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")))
        .collect();
    let repeats: usize = args.get(3).map_or(5, |r| r.parse().expect("repeats"));
    let mut best = f64::INFINITY;
    let mut y = Vec::new();
    for _ in 0..repeats {
        let t0 = std::time::Instant::now();
        y = gyrobridge::estimate::wavelet::denoise(&x, 6, true);
        best = best.min(t0.elapsed().as_secs_f64());
    }
    let out: Vec<u8> = y.iter().flat_map(|v| v.to_le_bytes()).collect();
    std::fs::write(&args[2], out).expect("output");
    eprintln!("{{\"ns_per_sample\": {}}}", best * 1e9 / x.len() as f64);
}
