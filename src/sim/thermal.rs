//! The simulated board's temperature over time (`sim --temperature`), and the temperature
//! coefficients of the presets' gyros.

use crate::board::Thermal;
use rand::{Rng, SeedableRng};

/// A temperature profile, deg C over s of board time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TemperatureProfile {
    /// From `from_c` to `to_c` linearly over `minutes`, then held at `to_c` (a chamber ramp).
    Ramp {
        /// Start, deg C.
        from_c: f64,
        /// End, deg C.
        to_c: f64,
        /// Duration of the ramp, minutes.
        minutes: f64,
    },
    /// A triangle between `low_c` and `high_c` with period `minutes`, starting at `low_c`
    /// (a chamber cycling).
    Cycle {
        /// Lowest, deg C.
        low_c: f64,
        /// Highest, deg C.
        high_c: f64,
        /// Period, minutes.
        minutes: f64,
    },
}

impl std::fmt::Display for TemperatureProfile {
    /// As `sim --temperature` takes it (`ramp:5,45,40`).
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            TemperatureProfile::Ramp {
                from_c,
                to_c,
                minutes,
            } => write!(f, "ramp:{from_c},{to_c},{minutes}"),
            TemperatureProfile::Cycle {
                low_c,
                high_c,
                minutes,
            } => write!(f, "cycle:{low_c},{high_c},{minutes}"),
        }
    }
}

impl TemperatureProfile {
    /// Parses `ramp:FROM_C,TO_C,MINUTES` or `cycle:LOW_C,HIGH_C,MINUTES`.
    pub fn parse(s: &str) -> Result<TemperatureProfile, String> {
        let want = "want ramp:FROM_C,TO_C,MINUTES or cycle:LOW_C,HIGH_C,MINUTES";
        let (kind, rest) = s.split_once(':').ok_or_else(|| format!("{s:?}: {want}"))?;
        let v: Vec<f64> = rest
            .split(',')
            .map(|x| x.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|_| format!("{s:?}: {want} (numbers)"))?;
        if v.len() != 3 || !v.iter().all(|x| x.is_finite()) {
            return Err(format!("{s:?}: {want} (three finite numbers)"));
        }
        if v[..2].iter().any(|t| !(-100.0..=200.0).contains(t)) {
            return Err(format!("{s:?}: temperatures in -100 ..= 200 deg C"));
        }
        if v[2] <= 0.0 {
            return Err(format!("{s:?}: MINUTES must be positive"));
        }
        match kind {
            "ramp" => Ok(TemperatureProfile::Ramp {
                from_c: v[0],
                to_c: v[1],
                minutes: v[2],
            }),
            "cycle" if v[0] < v[1] => Ok(TemperatureProfile::Cycle {
                low_c: v[0],
                high_c: v[1],
                minutes: v[2],
            }),
            "cycle" => Err(format!("{s:?}: LOW_C must be below HIGH_C")),
            _ => Err(format!("{s:?}: {want}")),
        }
    }

    /// The temperature at board time `t_s`, deg C.
    pub fn temperature_c(&self, t_s: f64) -> f64 {
        match *self {
            TemperatureProfile::Ramp {
                from_c,
                to_c,
                minutes,
            } => from_c + (to_c - from_c) * (t_s / (60.0 * minutes)).clamp(0.0, 1.0),
            TemperatureProfile::Cycle {
                low_c,
                high_c,
                minutes,
            } => {
                let phase = (t_s / (60.0 * minutes)).rem_euclid(1.0);
                let up = 1.0 - (2.0 * phase - 1.0).abs();
                low_c + (high_c - low_c) * up
            }
        }
    }
}

/// Envelope of an MPU-6000's temperature coefficients, from its datasheet (PS-MPU-6000A-00
/// rev. 3.4, section 6.1): "ZRO variation over temperature, -40 to +85 C: +-20 deg/s" and
/// "sensitivity scale factor variation over temperature: +-2 %", spread over the 125 degC
/// range: 0.16 deg/s per degC (576 deg/h per degC) and 160 ppm per degC.
pub const MPU6000_BIAS_DPH_PER_C: f64 = 20.0 * 3600.0 / 125.0;
/// See [`MPU6000_BIAS_DPH_PER_C`]: ppm per degC.
pub const MPU6000_SCALE_PPM_PER_C: f64 = 0.02e6 / 125.0;

/// The temperature coefficients of gyro `i` of a simulated array of `preset` gyros with
/// `seed`: each linear coefficient drawn uniformly within the preset's envelope (parts
/// differ, so the array does not drift as one); no quadratic terms. Only the MPU-6000 has an
/// envelope from its datasheet here; the other presets give zero (no figure checked).
pub fn preset_thermal(preset: super::preset::Preset, i: usize, seed: u64) -> Thermal {
    let (bias, scale) = match preset {
        super::preset::Preset::Mpu6000 => (MPU6000_BIAS_DPH_PER_C, MPU6000_SCALE_PPM_PER_C),
        _ => (0.0, 0.0),
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0x7E_3A1 ^ ((i as u64) << 32));
    Thermal {
        bias_dph_per_c: bias * rng.random_range(-1.0..=1.0),
        scale_ppm_per_c: scale * rng.random_range(-1.0..=1.0),
        ..Thermal::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn profiles_parse_and_run_as_written() {
        let r = TemperatureProfile::parse("ramp:-10,30,40").unwrap();
        assert_eq!(r.temperature_c(0.0), -10.0);
        assert_eq!(r.temperature_c(1200.0), 10.0);
        assert_eq!(r.temperature_c(9999.0), 30.0);
        assert_eq!(TemperatureProfile::parse(&r.to_string()), Ok(r));
        let c = TemperatureProfile::parse("cycle:20,60,10").unwrap();
        assert_eq!(c.temperature_c(0.0), 20.0);
        assert_eq!(c.temperature_c(300.0), 60.0);
        assert_eq!(c.temperature_c(450.0), 40.0);
        assert_eq!(c.temperature_c(600.0), 20.0);
        for bad in [
            "ramp:1,2",
            "ramp:1,2,0",
            "cycle:5,1,3",
            "warm:1,2,3",
            "ramp:a,b,c",
        ] {
            assert!(TemperatureProfile::parse(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn preset_coefficients_differ_by_gyro_and_stay_in_the_envelope() {
        let a = preset_thermal(super::super::preset::Preset::Mpu6000, 0, 1);
        let b = preset_thermal(super::super::preset::Preset::Mpu6000, 1, 1);
        assert_ne!(a.bias_dph_per_c, b.bias_dph_per_c);
        assert!(a.bias_dph_per_c.abs() <= MPU6000_BIAS_DPH_PER_C);
        assert!(a.scale_ppm_per_c.abs() <= MPU6000_SCALE_PPM_PER_C);
        assert!(preset_thermal(super::super::preset::Preset::Stim300, 0, 1).is_zero());
    }
}
