//! True-rate profiles: what the simulated table does, in deg/s against board time.

use std::path::Path;

/// A true angular-rate profile.
#[derive(Debug, Clone, PartialEq)]
pub enum Profile {
    /// Constant rate, deg/s.
    Static(f64),
    /// `amp_dps * sin(2 pi freq_hz t)`.
    Sine {
        /// Amplitude, deg/s.
        amp_dps: f64,
        /// Frequency, Hz.
        freq_hz: f64,
    },
    /// Piecewise constant: each rate held for `period_s`, cycling.
    Steps {
        /// Time each level is held, s.
        period_s: f64,
        /// Levels, deg/s.
        rates_dps: Vec<f64>,
    },
    /// Linear ramp from 0 at t = 0, deg/s per s.
    Ramp(f64),
    /// Linear interpolation of (time s, rate deg/s) points; held at the ends.
    Table(Vec<(f64, f64)>),
}

impl Profile {
    /// True rate at board time `t_s` seconds, deg/s.
    pub fn rate_dps(&self, t_s: f64) -> f64 {
        match self {
            Profile::Static(r) => *r,
            Profile::Sine { amp_dps, freq_hz } => {
                amp_dps * (2.0 * std::f64::consts::PI * freq_hz * t_s).sin()
            }
            Profile::Steps {
                period_s,
                rates_dps,
            } => {
                let k = (t_s / period_s).floor().max(0.0) as usize;
                rates_dps[k % rates_dps.len()]
            }
            Profile::Ramp(s) => s * t_s,
            Profile::Table(p) => {
                let i = p.partition_point(|&(t, _)| t <= t_s);
                if i == 0 {
                    p[0].1
                } else if i == p.len() {
                    p[p.len() - 1].1
                } else {
                    let (t0, r0) = p[i - 1];
                    let (t1, r1) = p[i];
                    r0 + (r1 - r0) * (t_s - t0) / (t1 - t0)
                }
            }
        }
    }

    /// Parses `static[:RATE]`, `sine:AMP,FREQ`, `steps:PERIOD:R1,R2,..`, `ramp:SLOPE` or
    /// `csv:FILE` (header `time_s,rate_dps`).
    pub fn parse(s: &str) -> Result<Profile, super::SimError> {
        let (kind, arg) = s.split_once(':').unwrap_or((s, ""));
        let nums = |a: &str| -> Result<Vec<f64>, super::SimError> {
            a.split(',')
                .map(|x| {
                    x.trim().parse::<f64>().map_err(|_| {
                        super::SimError(format!("profile {s:?}: {x:?} is not a number"))
                    })
                })
                .collect()
        };
        match kind {
            "static" if arg.is_empty() => Ok(Profile::Static(0.0)),
            "static" => Ok(Profile::Static(nums(arg)?[0])),
            "sine" => match nums(arg)?[..] {
                [amp_dps, freq_hz] if freq_hz >= 0.0 => Ok(Profile::Sine { amp_dps, freq_hz }),
                _ => Err(format!("profile {s:?}: want sine:AMP_DPS,FREQ_HZ").into()),
            },
            "steps" => {
                let (p, rates) = arg
                    .split_once(':')
                    .ok_or_else(|| format!("profile {s:?}: want steps:PERIOD_S:R1,R2,..."))?;
                let period_s = nums(p)?[0];
                if period_s <= 0.0 {
                    return Err(format!("profile {s:?}: period must be positive").into());
                }
                Ok(Profile::Steps {
                    period_s,
                    rates_dps: nums(rates)?,
                })
            }
            "ramp" => Ok(Profile::Ramp(nums(arg)?[0])),
            "csv" => Profile::from_csv(Path::new(arg)),
            _ => Err(format!(
                "profile {s:?}: unknown kind {kind:?} (static, sine, steps, ramp, csv)"
            )
            .into()),
        }
    }

    /// Reads a `time_s,rate_dps` CSV with a header line.
    pub fn from_csv(path: &Path) -> Result<Profile, super::SimError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
        let mut points = Vec::new();
        for (i, line) in text.lines().enumerate().skip(1) {
            if line.trim().is_empty() {
                continue;
            }
            let mut cols = line.split(',');
            let mut num = |col: usize, name: &str| -> Result<f64, super::SimError> {
                let cell = cols.next().unwrap_or("").trim();
                cell.parse::<f64>().map_err(|_| {
                    super::SimError::from(format!(
                        "{}:{}: column {col} ({name}): {cell:?} is not a number",
                        path.display(),
                        i + 1
                    ))
                })
            };
            let t = num(1, "time_s")?;
            let r = num(2, "rate_dps")?;
            if let Some(&(t0, _)) = points.last()
                && t <= t0
            {
                return Err(format!(
                    "{}:{}: column 1 (time_s): {t} does not increase",
                    path.display(),
                    i + 1
                )
                .into());
            }
            points.push((t, r));
        }
        if points.is_empty() {
            return Err(format!("{}: no data rows", path.display()).into());
        }
        Ok(Profile::Table(points))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_evaluates() {
        assert_eq!(Profile::parse("static").unwrap().rate_dps(3.0), 0.0);
        assert_eq!(Profile::parse("static:10").unwrap().rate_dps(3.0), 10.0);
        let s = Profile::parse("sine:2,0.25").unwrap();
        assert!((s.rate_dps(1.0) - 2.0).abs() < 1e-12);
        let st = Profile::parse("steps:1:0,5,-5").unwrap();
        assert_eq!(
            [
                st.rate_dps(0.5),
                st.rate_dps(1.5),
                st.rate_dps(2.5),
                st.rate_dps(3.5)
            ],
            [0.0, 5.0, -5.0, 0.0]
        );
        assert_eq!(Profile::parse("ramp:2").unwrap().rate_dps(3.0), 6.0);
        let t = Profile::Table(vec![(0.0, 0.0), (2.0, 4.0)]);
        assert_eq!(t.rate_dps(1.0), 2.0);
        assert_eq!(t.rate_dps(5.0), 4.0);
        assert!(Profile::parse("wobble").is_err());
        assert!(Profile::parse("sine:1").is_err());
    }
}
