//! Value parsers for the numbers on the command line: every float from outside is checked
//! here, at the edge, with a message naming what it should be (a NaN, an infinity or a
//! negative time never reaches a `Duration`, a filter or a simulation).

/// A finite number within `lo ..= hi`, or an error saying what `what` is.
fn within(s: &str, lo: f64, hi: f64, what: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && (lo..=hi).contains(&v) => Ok(v),
        _ => Err(format!("{s:?} is not {what}")),
    }
}

/// A duration, s: over 0, at most 10^9 (about 31 years).
pub fn seconds(s: &str) -> Result<f64, String> {
    within(
        s,
        f64::MIN_POSITIVE,
        1e9,
        "a duration in seconds (over 0, at most 1e9)",
    )
    .and_then(|v| {
        if v > 0.0 {
            Ok(v)
        } else {
            Err(format!("{s:?} is not over 0"))
        }
    })
}

/// A network destination `HOST:PORT` (`[V6]:PORT` for IPv6) with a port of 1 to 65535 (port 0
/// sends nowhere).
pub fn host_port(s: &str) -> Result<String, String> {
    let port = s.rsplit_once(':').map(|(h, p)| (h, p.parse::<u16>()));
    match port {
        Some((h, Ok(p))) if p != 0 && !h.is_empty() => Ok(s.to_string()),
        _ => Err(format!("{s:?} is not HOST:PORT with a port of 1 to 65535")),
    }
}

/// A time, s: 0 or more, at most 10^9.
pub fn time_s(s: &str) -> Result<f64, String> {
    within(s, 0.0, 1e9, "a time in seconds (0 to 1e9)")
}

/// A positive number (over 0, at most 10^12).
pub fn positive(s: &str) -> Result<f64, String> {
    within(s, f64::MIN_POSITIVE, 1e12, "a positive number")
}

/// A number of 0 or more (at most 10^12).
pub fn non_negative(s: &str) -> Result<f64, String> {
    within(s, 0.0, 1e12, "a number of 0 or more")
}

/// A probability, 0 ..= 1.
pub fn fraction(s: &str) -> Result<f64, String> {
    within(s, 0.0, 1.0, "a probability from 0 to 1")
}

/// A correlation coefficient, strictly between -1 and 1.
pub fn correlation(s: &str) -> Result<f64, String> {
    match within(s, -1.0, 1.0, "a correlation (between -1 and 1)")? {
        v if v.abs() < 1.0 => Ok(v),
        _ => Err(format!(
            "{s:?} is not a correlation strictly between -1 and 1"
        )),
    }
}

/// A clock error, ppm (within +-10^5).
pub fn ppm(s: &str) -> Result<f64, String> {
    within(s, -1e5, 1e5, "a clock error in ppm (within +-100000)")
}

/// A playback speed factor, 0.001 ..= 10^6.
pub fn speed(s: &str) -> Result<f64, String> {
    within(
        s,
        1e-3,
        1e6,
        "a speed factor from 0.001 to 1e6 (1: as recorded)",
    )
}

/// `on` or `off` (also true/false, 1/0) as a flag's state.
pub fn on_off(s: &str) -> Result<bool, String> {
    match s {
        "on" | "true" | "1" => Ok(true),
        "off" | "false" | "0" => Ok(false),
        _ => Err(format!("{s:?}: want on or off")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn host_ports_want_a_real_port() {
        assert!(host_port("127.0.0.1:9870").is_ok());
        assert!(host_port("[::1]:9870").is_ok());
        for bad in [
            "127.0.0.1:0",
            "127.0.0.1",
            "127.0.0.1:70000",
            ":9870",
            "x:y",
        ] {
            assert!(host_port(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn nan_infinity_and_out_of_range_values_are_refused_with_what_they_should_be() {
        for bad in ["nan", "inf", "-inf", "1e300", "-1", "0", "x"] {
            let e = seconds(bad).unwrap_err();
            assert!(e.contains(bad), "{e}");
        }
        assert_eq!(seconds("5").unwrap(), 5.0);
        assert!(speed("1e-300").is_err() && speed("10").is_ok());
        assert!(correlation("1").is_err() && correlation("-0.3").is_ok());
        assert!(fraction("1.5").is_err() && fraction("0").is_ok());
        assert!(ppm("nan").is_err() && ppm("-50").is_ok());
        assert!(non_negative("-1").is_err() && time_s("0").is_ok());
    }
}
