//! Scheduled faults of the simulated board: on the link (garbage bursts, duplicated and
//! reordered frames, a board reset, a CAN bus-off) and in the gyros (stuck output, bias jump,
//! noise burst, dead channel). Each is `KIND@START[+DURATION][:GYRO][=VALUE]`, times in
//! seconds since the simulator started; random faults (`--corrupt`, `--drop`) are separate.
//!
//! | kind | what | duration | value |
//! |---|---|---|---|
//! | `garbage` | a burst of random bytes between two frames | - | bytes (64) |
//! | `duplicate` | the next frame is sent twice | - | - |
//! | `reorder` | the next sample frame is sent after the one that follows it | - | - |
//! | `reset` | the board starts again: sequence 0, tick counter from power-up, not streaming | - | - |
//! | `bus-off` | CAN only: the controller goes bus-off (error frame), frames lost, then restarts | 0.2 s | - |
//! | `stuck` | the gyro's counts freeze at their value | 1 s | - |
//! | `bias-jump` | the gyro's drift steps by VALUE deg/s (for good unless a duration is given) | - | 1.0 |
//! | `noise-burst` | white noise of VALUE deg/s (one sigma) added | 1 s | 1.0 |
//! | `dead` | the channel reads 0 counts | 1 s | - |

use std::fmt;

/// What goes wrong.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FaultKind {
    /// Random bytes on the wire, this many.
    Garbage {
        /// Bytes in the burst.
        bytes: usize,
    },
    /// The next frame twice.
    Duplicate,
    /// The next sample frame after its successor.
    Reorder,
    /// The board restarts.
    Reset,
    /// CAN bus-off for the duration, then a controller restart.
    BusOff,
    /// Frozen counts.
    Stuck,
    /// Drift step, deg/s.
    BiasJump {
        /// Size of the step, deg/s.
        dps: f64,
    },
    /// Extra white noise, deg/s one sigma.
    NoiseBurst {
        /// Its one-sigma, deg/s.
        sigma_dps: f64,
    },
    /// The channel reads 0 counts.
    Dead,
    /// The channel sends this raw count (24 bits on the wire), whatever the ADC's range: a
    /// firmware or ADC glitch the host must catch.
    RawCount {
        /// The count sent.
        count: i32,
    },
}

impl FaultKind {
    /// True for the faults of one gyro (they need `:GYRO`).
    pub fn is_gyro(&self) -> bool {
        matches!(
            self,
            FaultKind::Stuck
                | FaultKind::BiasJump { .. }
                | FaultKind::NoiseBurst { .. }
                | FaultKind::Dead
                | FaultKind::RawCount { .. }
        )
    }

    /// Its name on the command line.
    pub fn name(&self) -> &'static str {
        match self {
            FaultKind::Garbage { .. } => "garbage",
            FaultKind::Duplicate => "duplicate",
            FaultKind::Reorder => "reorder",
            FaultKind::Reset => "reset",
            FaultKind::BusOff => "bus-off",
            FaultKind::Stuck => "stuck",
            FaultKind::BiasJump { .. } => "bias-jump",
            FaultKind::NoiseBurst { .. } => "noise-burst",
            FaultKind::Dead => "dead",
            FaultKind::RawCount { .. } => "raw-count",
        }
    }
}

/// One scheduled fault.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fault {
    /// What.
    pub kind: FaultKind,
    /// When it starts, s since the simulator started.
    pub at_s: f64,
    /// How long it lasts, s (`f64::INFINITY`: for good; 0 for the instant ones).
    pub for_s: f64,
    /// The gyro (gyro faults).
    pub gyro: Option<usize>,
}

impl Fault {
    /// True while active at `now_s`.
    pub fn active(&self, now_s: f64) -> bool {
        now_s >= self.at_s && now_s < self.at_s + self.for_s
    }

    /// Parses `KIND@START[+DURATION][:GYRO][=VALUE]`.
    pub fn parse(spec: &str) -> Result<Fault, super::SimError> {
        let bad = |why: &str| {
            super::SimError::from(format!(
                "fault {spec:?}: {why} (KIND@START[+DURATION][:GYRO][=VALUE]; kinds: garbage, duplicate, reorder, reset, bus-off, stuck, bias-jump, noise-burst, dead, raw-count)"
            ))
        };
        let (rest, value) = match spec.split_once('=') {
            Some((r, v)) => (
                r,
                Some(v.parse::<f64>().map_err(|_| bad("VALUE is not a number"))?),
            ),
            None => (spec, None),
        };
        let (rest, gyro) = match rest.split_once(':') {
            Some((r, g)) => (
                r,
                Some(
                    g.parse::<usize>()
                        .map_err(|_| bad("GYRO is not an index"))?,
                ),
            ),
            None => (rest, None),
        };
        let (kind, when) = rest.split_once('@').ok_or_else(|| bad("no @START"))?;
        let (at, dur) = match when.split_once('+') {
            Some((a, d)) => (a, Some(d)),
            None => (when, None),
        };
        let num = |s: &str, what: &str| -> Result<f64, super::SimError> {
            s.parse::<f64>()
                .ok()
                .filter(|x| x.is_finite() && *x >= 0.0)
                .ok_or_else(|| bad(&format!("{what} is not a time in seconds")))
        };
        let at_s = num(at, "START")?;
        let dur = dur.map(|d| num(d, "DURATION")).transpose()?;
        let v = |default: f64| value.unwrap_or(default);
        let (kind, default_for) = match kind {
            "garbage" => (
                FaultKind::Garbage {
                    bytes: v(64.0).max(1.0) as usize,
                },
                0.0,
            ),
            "duplicate" => (FaultKind::Duplicate, 0.0),
            "reorder" => (FaultKind::Reorder, 0.0),
            "reset" => (FaultKind::Reset, 0.0),
            "bus-off" => (FaultKind::BusOff, 0.2),
            "stuck" => (FaultKind::Stuck, 1.0),
            "bias-jump" => (FaultKind::BiasJump { dps: v(1.0) }, f64::INFINITY),
            "noise-burst" => (
                FaultKind::NoiseBurst {
                    sigma_dps: v(1.0).abs(),
                },
                1.0,
            ),
            "dead" => (FaultKind::Dead, 1.0),
            "raw-count" => {
                let count = v(f64::from(1 << 24) - 1.0);
                if !(-8_388_608.0..=16_777_215.0).contains(&count) || count.fract() != 0.0 {
                    return Err(bad("VALUE must be a 24-bit count (-8388608 ..= 16777215)"));
                }
                (
                    FaultKind::RawCount {
                        count: count as i32,
                    },
                    1.0,
                )
            }
            _ => return Err(bad("unknown kind")),
        };
        if kind.is_gyro() != gyro.is_some() {
            return Err(bad(if kind.is_gyro() {
                "a gyro fault needs :GYRO"
            } else {
                "only gyro faults take :GYRO"
            }));
        }
        let for_s = if default_for == 0.0 {
            0.0
        } else {
            dur.unwrap_or(default_for)
        };
        Ok(Fault {
            kind,
            at_s,
            for_s,
            gyro,
        })
    }
}

impl fmt::Display for Fault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}@{}", self.kind.name(), self.at_s)?;
        if self.for_s > 0.0 && self.for_s.is_finite() {
            write!(f, "+{}", self.for_s)?;
        }
        if let Some(g) = self.gyro {
            write!(f, ":{g}")?;
        }
        Ok(())
    }
}

/// What was injected, for the exit report.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct Injected {
    /// Garbage bursts written.
    pub garbage_bursts: u64,
    /// Bytes in them.
    pub garbage_bytes: u64,
    /// Frames sent twice (the copy carries the same sequence number).
    pub duplicated: u64,
    /// Sample frames sent after their successor.
    pub reordered: u64,
    /// Board resets.
    pub resets: u64,
    /// Bus-off events (CAN).
    pub bus_off: u64,
    /// Frames lost while bus-off (their sequence numbers used).
    pub bus_off_frames: u64,
    /// Gyro faults started.
    pub gyro_faults: u64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_every_kind_and_names_what_is_wrong() {
        let f = Fault::parse("noise-burst@10+2.5:1=0.3").unwrap();
        assert_eq!(
            f,
            Fault {
                kind: FaultKind::NoiseBurst { sigma_dps: 0.3 },
                at_s: 10.0,
                for_s: 2.5,
                gyro: Some(1)
            }
        );
        assert_eq!(Fault::parse("bias-jump@3:0").unwrap().for_s, f64::INFINITY);
        assert_eq!(Fault::parse("stuck@3:2").unwrap().for_s, 1.0);
        assert_eq!(Fault::parse("reset@4").unwrap().kind, FaultKind::Reset);
        assert_eq!(
            Fault::parse("garbage@1=300").unwrap().kind,
            FaultKind::Garbage { bytes: 300 }
        );
        for (bad, why) in [
            ("stuck@3", "needs :GYRO"),
            ("reset@3:1", "only gyro faults"),
            ("melt@3", "unknown kind"),
            ("dead@x:1", "START"),
            ("dead:1", "no @START"),
        ] {
            let e = Fault::parse(bad).unwrap_err();
            assert!(e.contains(why), "{bad}: {e}");
        }
    }
}
