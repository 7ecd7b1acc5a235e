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

impl std::fmt::Display for Profile {
    /// As the command line writes it (`static:0`, `sine:10,0.5`, ...; a table by its size).
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Profile::Static(r) => write!(f, "static:{r}"),
            Profile::Sine { amp_dps, freq_hz } => write!(f, "sine:{amp_dps},{freq_hz}"),
            Profile::Steps {
                period_s,
                rates_dps,
            } => {
                let r: Vec<String> = rates_dps.iter().map(f64::to_string).collect();
                write!(f, "steps:{period_s}:{}", r.join(","))
            }
            Profile::Ramp(s) => write!(f, "ramp:{s}"),
            Profile::Table(t) => write!(f, "a table of {} points", t.len()),
        }
    }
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

    /// Reads a `time_s,rate_dps` CSV with a header line (as [`crate::noise::csv::Table`]
    /// reads it).
    pub fn from_csv(path: &Path) -> Result<Profile, super::SimError> {
        let text = crate::input::data_text(path)
            .map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
        let csv_err = |e: crate::noise::NoiseError| super::SimError(e.0);
        let mut t =
            crate::noise::csv::Table::new(path, &text, "`time_s,rate_dps`").map_err(csv_err)?;
        if t.columns.len() != 2 {
            return Err(format!(
                "{}:1: header {:?}: want two columns, `time_s,rate_dps`",
                path.display(),
                t.columns.join(",")
            )
            .into());
        }
        let mut points: Vec<(f64, f64)> = Vec::new();
        let mut row = Vec::with_capacity(2);
        while t.next_row(&mut row).map_err(csv_err)? {
            if let Some(&(t0, _)) = points.last()
                && row[0] <= t0
            {
                return Err(format!("{}: {} does not increase", t.cell_place(0), row[0]).into());
            }
            points.push((row[0], row[1]));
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
    fn a_csv_profile_reads_with_a_bom_quotes_and_crlf_and_errors_name_the_cell() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("p.csv");
        std::fs::write(
            &p,
            "\u{feff}\"time_s\",\"rate_dps\"\r\n0,1\r\n1,2.5\r\n\r\n",
        )
        .unwrap();
        assert_eq!(
            Profile::from_csv(&p).unwrap(),
            Profile::Table(vec![(0.0, 1.0), (1.0, 2.5)])
        );
        std::fs::write(&p, "time_s,rate_dps\n0,1\n1,x\n").unwrap();
        let e = Profile::from_csv(&p).unwrap_err();
        assert!(
            e.0.ends_with("p.csv:3: column 2 `rate_dps`: \"x\" is not a number"),
            "{e}"
        );
        std::fs::write(&p, "time_s,rate_dps\n1,1\n1,2\n").unwrap();
        let e = Profile::from_csv(&p).unwrap_err();
        assert!(
            e.0.contains("p.csv:3: column 1 `time_s`: 1 does not increase"),
            "{e}"
        );
    }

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
