//! Times `allan`'s CSV reader (`noise::csv::read`: blocks of rows parsed on every core as a
//! thread reads them) on a rate CSV, best of 3, and prints MB/s of the file.
//! Usage: csv_read FILE.csv   (tools/bench_cli.py --only allan writes one of 1e7 rows)

use std::time::Instant;

fn main() {
    let path = std::env::args().nth(1).expect("usage: csv_read FILE.csv");
    let path = std::path::Path::new(&path);
    let mb = std::fs::metadata(path).expect("the file").len() as f64 / 1e6;
    let best = (0..3)
        .map(|_| {
            let t = Instant::now();
            let rec = gyrobridge::noise::csv::read(path).expect("a rate CSV");
            std::hint::black_box(rec.channels.len());
            t.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min);
    println!("{mb:.0} MB in {best:.3} s: {:.0} MB/s", mb / best);
}
