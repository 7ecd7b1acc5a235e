//! `calibrate --temperature`'s fit on simulated chamber ramps: its intervals hold the truth.
use gyrobridge::board::Thermal;
use gyrobridge::calibrate::thermal_fit::{blocks, fit};
use gyrobridge::noise::{GyroNoise, NoiseModel, process::NoiseState};
use rand::SeedableRng;

/// 40 min of a chamber ramping 5 to 45 degC, 100 Hz, MPU-6000 noise, the noise drawn from
/// `rng_seed`; `table(t_s)` gives the table rate (deg/s) and segment index at each time.
fn chamber_record(
    truth: &Thermal,
    rng_seed: u64,
    table: impl Fn(f64) -> (f64, usize),
) -> Vec<(f64, f64, f64, f64, usize)> {
    let noise = NoiseModel::uniform(
        1,
        GyroNoise {
            arw_dpsh: 0.30,
            bias_instability_dph: 4.6,
            rrw_dphsh: 10.0,
            ..GyroNoise::default()
        },
    );
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(rng_seed);
    let mut st = NoiseState::new(noise, &mut rng).unwrap();
    let (mut b, mut w) = (vec![0.0], vec![0.0]);
    let dt = 0.01;
    (0..240_000)
        .map(|k| {
            let t = k as f64 * dt;
            let temp = 5.0 + 40.0 * t / 2400.0;
            let (omega, seg) = table(t);
            st.step(dt, &mut rng, &mut b, &mut w);
            // The board reports the temperature in steps of 0.01 degC.
            let reported = (temp * 100.0).round() / 100.0;
            (
                t,
                reported,
                truth.apply(omega + b[0] + w[0], temp),
                omega,
                seg,
            )
        })
        .collect()
}

/// The chamber ramp at rest.
fn ramp_record(truth: &Thermal, seed: u64) -> Vec<(f64, f64, f64, f64, usize)> {
    chamber_record(truth, seed, |_| (0.0, 0))
}

#[test]
fn a_chamber_ramp_recovers_the_bias_coefficients_within_their_intervals() {
    let mut covered = [0usize; 2];
    let seeds = 20;
    for seed in 0..seeds {
        let truth = Thermal {
            bias_dph_per_c: 300.0 - 30.0 * seed as f64,
            bias_dph_per_c2: 0.5,
            ..Thermal::default()
        };
        let f = fit(&blocks(&ramp_record(&truth, seed), 10.0), 25.0).unwrap();
        let c1 = f.bias_dph_per_c;
        let c2 = f.bias_dph_per_c2.unwrap();
        covered[0] += usize::from(c1.covers(truth.bias_dph_per_c));
        covered[1] += usize::from(c2.covers(0.5));
        // Useful as well as honest: within 5 deg/h per degC (the MPU-6000's envelope is
        // 576), and the quadratic within 0.5.
        assert!(c1.hi - c1.lo < 10.0 && c2.hi - c2.lo < 1.0, "{c1:?} {c2:?}");
    }
    // At least 90 % of 20 seeds for each coefficient.
    eprintln!("covered {covered:?} of {seeds}");
    assert!(
        covered.iter().all(|&c| c >= 18),
        "covered {covered:?} of {seeds}"
    );
}

/// A rate table turning 0, +100, -100 deg/s for 20 s each in the ramping chamber; the
/// segment index changes with the rate.
fn table_record(truth: &Thermal, seed: u64) -> Vec<(f64, f64, f64, f64, usize)> {
    chamber_record(truth, seed + 100, |t| {
        let seg = (t / 20.0) as usize;
        ([0.0, 100.0, -100.0][seg % 3], seg)
    })
}

#[test]
fn a_rate_table_in_a_ramping_chamber_recovers_the_scale_and_bias_coefficients() {
    let mut covered = [0usize; 3];
    let seeds = 20;
    for seed in 0..seeds {
        let truth = Thermal {
            bias_dph_per_c: 200.0 - 20.0 * seed as f64,
            bias_dph_per_c2: 0.5,
            scale_ppm_per_c: 150.0 - 15.0 * seed as f64,
            ..Thermal::default()
        };
        let f = fit(&blocks(&table_record(&truth, seed), 10.0), 25.0).unwrap();
        let inside =
            |c: gyrobridge::calibrate::thermal_fit::Coefficient, t: f64| usize::from(c.covers(t));
        let s1 = f.scale_ppm_per_c.expect("segments turn: scale fitted");
        covered[0] += inside(f.bias_dph_per_c, truth.bias_dph_per_c);
        covered[1] += inside(f.bias_dph_per_c2.unwrap(), truth.bias_dph_per_c2);
        covered[2] += inside(s1, truth.scale_ppm_per_c);
        // Useful: the scale change within 10 ppm per degC (the MPU-6000's envelope is 160).
        assert!(s1.hi - s1.lo < 20.0, "{s1:?}");
    }
    eprintln!("covered {covered:?} of {seeds}");
    assert!(
        covered[..2].iter().all(|&c| c >= 18),
        "covered {covered:?} of {seeds}"
    );
    // The scale term: 18 of 20 seen (over 300 seeds 92 %, `scale_interval_coverage`).
    assert!(covered[2] >= 18, "covered {covered:?} of {seeds}");
}

/// The scale term's interval over many seeds (`SEEDS`, default 60): its coverage and the
/// errors over their sigma. Measured: 300 seeds, 277 inside (92 %), rms 1.10, mean 0.10 (the
/// Newey-West intervals used before: 259, rms 1.28). A measurement, not a gate:
/// `SEEDS=300 cargo test --release --test thermal scale_interval -- --ignored --nocapture`.
#[test]
#[ignore]
fn scale_interval_coverage() {
    let mut z = vec![];
    let n: u64 = std::env::var("SEEDS").map_or(60, |v| v.parse().unwrap());
    for seed in 0..n {
        let truth = Thermal {
            bias_dph_per_c: 200.0 - 20.0 * (seed % 20) as f64,
            bias_dph_per_c2: 0.5,
            scale_ppm_per_c: 150.0 - 15.0 * (seed % 20) as f64,
            ..Thermal::default()
        };
        let rec = table_record(&truth, seed);
        let bl = blocks(&rec, 10.0);
        let f = fit(&bl, 25.0).unwrap();
        let s1 = f.scale_ppm_per_c.unwrap();
        let sd = (s1.hi - s1.lo) / 3.92;
        z.push((s1.value - truth.scale_ppm_per_c) / sd);
    }
    let rms = (z.iter().map(|v| v * v).sum::<f64>() / z.len() as f64).sqrt();
    let inside = z.iter().filter(|v| v.abs() <= 1.96).count();
    let mean = z.iter().sum::<f64>() / z.len() as f64;
    eprintln!(
        "scale z rms {rms:.3}, mean {mean:.3}, inside {inside}/{}",
        z.len()
    );
}
