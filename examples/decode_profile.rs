//! Decodes and calibrates a synthetic stream once (for profilers: callgrind, perf).

use gyrobridge::calibrate::Calibration;
use gyrobridge::protocol::*;

#[path = "../benches/support/stream.rs"]
mod stream;

fn main() {
    let n = 3;
    let (bytes, board) = stream::stream(n, 200_000);
    let cal = Calibration::new(&board);
    let reps: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(1);
    let t = std::time::Instant::now();
    let mut rates = vec![0.0; n];
    let mut acc = 0.0;
    for _ in 0..reps {
        let mut d = Decoder::new();
        for chunk in bytes.chunks(4096) {
            d.push(chunk);
            while let Some(EventRef::Frame(Frame {
                message: Message::Sample(s),
                ..
            })) = d.poll_ref()
            {
                cal.rates_dps(s.counts.as_slice(), &mut rates);
                acc += rates[0];
            }
        }
    }
    let dt = t.elapsed();
    println!(
        "{acc}: {:.1} ns per sample over {} samples",
        dt.as_secs_f64() * 1e9 / (reps * 200_000) as f64,
        reps * 200_000
    );
}
