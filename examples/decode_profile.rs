//! Decodes and calibrates a synthetic stream once (for profilers: callgrind, perf).

use gyrobridge::calibrate::Calibration;
use gyrobridge::protocol::*;

#[path = "../benches/support/stream.rs"]
mod stream;

fn main() {
    let n = 3;
    let (bytes, board) = stream::stream(n, 200_000);
    let cal = Calibration::new(&board);
    let t = std::time::Instant::now();
    let mut d = Decoder::new();
    let mut rates = vec![0.0; n];
    let mut acc = 0.0;
    for chunk in bytes.chunks(4096) {
        d.push(chunk);
        while let Some(Event::Frame(Frame {
            message: Message::Sample(s),
            ..
        })) = d.poll()
        {
            cal.rates_dps(s.counts.as_slice(), &mut rates);
            acc += rates[0];
        }
    }
    println!("{acc} {:?} for 200000 samples", t.elapsed());
}
