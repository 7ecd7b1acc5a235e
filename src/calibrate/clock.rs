//! Board time and its mapping to host time. Pure: times are inputs.

use std::collections::VecDeque;

/// Unwraps a free-running `u32` tick counter into a monotonic `u64` and converts it to
/// nanoseconds of board time. A forward step below 2^31 ticks is taken as elapsed time, so
/// wrap-around is safe as long as two samples are less than half a wrap apart (35.8 minutes
/// at 1 MHz); a step back is a glitch (see [`TickUnwrapper::unwrap_ticks`]).
#[derive(Debug, Clone)]
pub struct TickUnwrapper {
    tick_rate_hz: u64,
    last: Option<u32>,
    total_ticks: u64,
    glitches: u64,
    last_glitched: bool,
    /// Backward ticks in a row: from the third on, the counter is taken as restarted there.
    glitch_run: u32,
}

impl TickUnwrapper {
    /// An unwrapper for a counter running at `tick_rate_hz`.
    pub fn new(tick_rate_hz: u32) -> TickUnwrapper {
        TickUnwrapper {
            tick_rate_hz: u64::from(tick_rate_hz.max(1)),
            last: None,
            total_ticks: 0,
            glitches: 0,
            last_glitched: false,
            glitch_run: 0,
        }
    }

    /// Unwrapped ticks since the first sample seen.
    ///
    /// A wrap is only where the arithmetic says so: the counter moved forward modulo 2^32 by
    /// less than half its range. A tick that went backwards (by 1 or by any amount under
    /// 2^31: a glitch, a counter read torn across its carry) is not taken as a whole wrap
    /// 71 minutes ahead: the time is held at the last one, and [`TickUnwrapper::glitches`]
    /// counts it.
    pub fn unwrap_ticks(&mut self, tick: u32) -> u64 {
        if let Some(last) = self.last {
            let step = tick.wrapping_sub(last);
            if step > u32::MAX / 2 {
                self.glitches += 1;
                self.last_glitched = true;
                self.glitch_run += 1;
                if self.glitch_run >= 3 {
                    // Not a glitch but a counter that started again: time goes on from here.
                    self.last = Some(tick);
                    self.glitch_run = 0;
                }
                return self.total_ticks;
            }
            self.glitch_run = 0;
            self.total_ticks += u64::from(step);
        }
        self.last_glitched = false;
        self.last = Some(tick);
        self.total_ticks
    }

    /// Ticks seen going backwards (held, not taken as a wrap), so far.
    pub fn glitches(&self) -> u64 {
        self.glitches
    }

    /// The last tick went backwards (its time was held).
    pub fn last_glitched(&self) -> bool {
        self.last_glitched
    }

    /// Board time in ns since the first sample seen.
    pub fn board_time_ns(&mut self, tick: u32) -> u64 {
        let t = self.unwrap_ticks(tick);
        self.ns_of(t)
    }

    fn ns_of(&self, t: u64) -> u64 {
        let secs = t / self.tick_rate_hz;
        let rem = t % self.tick_rate_hz;
        secs * 1_000_000_000 + rem * 1_000_000_000 / self.tick_rate_hz
    }

    /// Board time in ns of a tick at or before the last one (a sample that arrived late),
    /// without moving the counter on.
    pub fn earlier_ns(&self, tick: u32) -> u64 {
        let back = self.last.map_or(0, |l| u64::from(l.wrapping_sub(tick)));
        self.ns_of(self.total_ticks.saturating_sub(back))
    }

    /// The counter started again (a board reset): the next tick seen is board time
    /// `board_ns`, and time goes on from there.
    pub fn restart_at_ns(&mut self, board_ns: u64) {
        self.last = None;
        self.total_ticks =
            (u128::from(board_ns) * u128::from(self.tick_rate_hz) / 1_000_000_000) as u64;
    }
}

/// Online map from board time to host time, robust to receive jitter.
///
/// Receive delays are never negative, so for each window of board time (1 s) the sample
/// with the smallest `host_rx - board` difference is the one that waited least. A line is
/// fitted by least squares through the last [`HostClock::WINDOWS`] window minima: its slope is
/// the board clock's drift against the host clock, its intercept the offset. Until the first
/// window closes, the running minimum is used with zero drift.
#[derive(Debug, Clone)]
pub struct HostClock {
    base_diff_ns: Option<i64>,
    window_start_ns: u64,
    window_min: Option<(u64, i64)>,
    minima: VecDeque<(u64, i64)>,
    /// Fitted: host = board + base + intercept + slope * (board - ref).
    intercept_ns: f64,
    slope: f64,
    ref_board_ns: u64,
    /// The last time [`HostClock::next_host_ns`] gave: (board ns, host ns).
    last_out: Option<(u64, i64)>,
}

impl Default for HostClock {
    fn default() -> Self {
        Self::new()
    }
}

impl HostClock {
    /// Window length in ns of board time.
    pub const WINDOW_NS: u64 = 1_000_000_000;
    /// Windows kept for the fit.
    pub const WINDOWS: usize = 60;

    /// An empty map.
    pub fn new() -> HostClock {
        HostClock {
            base_diff_ns: None,
            window_start_ns: 0,
            window_min: None,
            minima: VecDeque::with_capacity(Self::WINDOWS + 1),
            intercept_ns: 0.0,
            slope: 0.0,
            ref_board_ns: 0,
            last_out: None,
        }
    }

    /// Feeds one sample: its board time and the host time it was received (both ns).
    pub fn observe(&mut self, board_ns: u64, host_rx_ns: i64) {
        let diff = host_rx_ns - board_ns as i64;
        let base = *self.base_diff_ns.get_or_insert(diff);
        let rel = diff - base;
        if board_ns >= self.window_start_ns + Self::WINDOW_NS {
            if let Some(m) = self.window_min.take() {
                self.minima.push_back(m);
                if self.minima.len() > Self::WINDOWS {
                    self.minima.pop_front();
                }
                self.fit();
            }
            self.window_start_ns = board_ns - board_ns % Self::WINDOW_NS;
        }
        match self.window_min {
            Some((_, m)) if m <= rel => {}
            _ => self.window_min = Some((board_ns, rel)),
        }
        if self.minima.is_empty() {
            // Before the first fit: running minimum, no drift.
            let (b, m) = self.window_min.expect("just set");
            self.ref_board_ns = b;
            self.intercept_ns = m as f64;
            self.slope = 0.0;
        }
    }

    fn fit(&mut self) {
        let n = self.minima.len() as f64;
        let x0 = self.minima[0].0;
        self.ref_board_ns = x0;
        if self.minima.len() < 2 {
            self.intercept_ns = self.minima[0].1 as f64;
            self.slope = 0.0;
            return;
        }
        let (mut sx, mut sy, mut sxx, mut sxy) = (0.0, 0.0, 0.0, 0.0);
        for &(b, m) in &self.minima {
            let x = (b - x0) as f64;
            let y = m as f64;
            sx += x;
            sy += y;
            sxx += x * x;
            sxy += x * y;
        }
        let den = n * sxx - sx * sx;
        if den.abs() < 1e-9 {
            self.slope = 0.0;
            self.intercept_ns = sy / n;
        } else {
            self.slope = (n * sxy - sx * sy) / den;
            self.intercept_ns = (sy - self.slope * sx) / n;
        }
    }

    /// Host time in ns for a board time in ns; `None` before the first observation.
    pub fn host_ns(&self, board_ns: u64) -> Option<i64> {
        let base = self.base_diff_ns?;
        let dx = board_ns as f64 - self.ref_board_ns as f64;
        let rel = self.intercept_ns + self.slope * dx;
        Some(board_ns as i64 + base + rel.round() as i64)
    }

    /// [`HostClock::host_ns`] for the next sample of a stream in board-time order, never
    /// stepping back: when the map moves back (a less-delayed sample found, a re-fit: under
    /// load by milliseconds), the change is slewed in, each time at least half the board
    /// time since the previous one (and 1 ns) later than it, so host times always increase
    /// and catch up with the map within twice the step. A sample earlier in board time than
    /// the last (a late one) gets the map's time as it is.
    pub fn next_host_ns(&mut self, board_ns: u64) -> Option<i64> {
        let mapped = self.host_ns(board_ns)?;
        let out = match self.last_out {
            Some((b, h)) if board_ns >= b => {
                let least = ((board_ns - b) / 2).max(1) as i64;
                mapped.max(h + least)
            }
            Some(_) => return Some(mapped),
            None => mapped,
        };
        self.last_out = Some((board_ns, out));
        Some(out)
    }

    /// The map started over (a board reset), host times still never stepping back past the
    /// last one given.
    pub fn restart(&mut self) {
        let last = self.last_out;
        *self = HostClock::new();
        self.last_out = last;
    }

    /// Estimated drift of the board clock against the host clock, parts per million
    /// (positive: the host clock runs faster than the board's).
    pub fn drift_ppm(&self) -> f64 {
        self.slope * 1e6
    }

    /// Estimated offset host - board at the latest fit point, ns.
    pub fn offset_ns(&self) -> Option<i64> {
        Some(self.base_diff_ns? + self.intercept_ns.round() as i64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// Issue 14, item 4: a tick one step back is a glitch, not a wrap 71 minutes ahead.
    #[test]
    fn a_tick_that_steps_back_is_held_and_counted_not_a_wrap() {
        let mut u = TickUnwrapper::new(1_000_000);
        assert_eq!(u.board_time_ns(500_000), 0);
        assert_eq!(u.board_time_ns(998_000), 498_000_000);
        // One tick back: held at the last time.
        assert_eq!(u.board_time_ns(997_999), 498_000_000);
        assert!(u.last_glitched());
        assert_eq!(u.glitches(), 1);
        // The counter goes on from where it was.
        assert_eq!(u.board_time_ns(999_000), 499_000_000);
        assert!(!u.last_glitched());
        // A real wrap still unwraps.
        let mut w = TickUnwrapper::new(1_000_000);
        w.board_time_ns(u32::MAX - 499);
        assert_eq!(w.board_time_ns(500), 1_000_000);
        assert_eq!(w.glitches(), 0);
        // A counter that really went back (three in a row) is taken up from there.
        let mut r = TickUnwrapper::new(1_000);
        r.board_time_ns(10_000);
        for k in 0..3 {
            r.board_time_ns(10 + k);
        }
        assert_eq!(r.board_time_ns(13), 1_000_000);
        assert_eq!(r.glitches(), 3);
    }

    #[test]
    fn ticks_unwrap_across_wrap() {
        let mut u = TickUnwrapper::new(1_000_000);
        assert_eq!(u.board_time_ns(u32::MAX - 499), 0);
        assert_eq!(u.board_time_ns(u32::MAX), 499_000);
        assert_eq!(u.board_time_ns(500), 1_000_000);
        assert_eq!(u.board_time_ns(1500), 2_000_000);
    }

    #[test]
    fn odd_tick_rates_convert_exactly() {
        let mut u = TickUnwrapper::new(32_768);
        u.board_time_ns(0);
        assert_eq!(u.board_time_ns(32_768 * 3 + 16_384), 3_500_000_000);
    }

    /// A first sample delayed 5 ms (a loaded host), then prompt ones: the map moves 5 ms
    /// back, host times never do, and they are the map's again within 10 ms.
    #[test]
    fn host_times_never_step_back_when_the_map_does() {
        let mut m = HostClock::new();
        let offset = 1_700_000_000_000_000_000i64;
        let mut last = i64::MIN;
        let mut caught_up = None;
        for k in 0..3000u64 {
            let board = k * 1_000_000;
            let delay = if k == 0 { 5_000_000 } else { 50_000 };
            m.observe(board, offset + board as i64 + delay);
            let h = m.next_host_ns(board).unwrap();
            assert!(h > last, "sample {k}: {h} after {last}");
            last = h;
            if caught_up.is_none() && h == m.host_ns(board).unwrap() && k > 0 {
                caught_up = Some(k);
            }
        }
        assert!(
            m.host_ns(1_000_000).unwrap() < offset + 1_000_000 + 100_000,
            "the map moved back"
        );
        assert!(
            caught_up.is_some_and(|k| k <= 11),
            "caught up at {caught_up:?}"
        );
    }

    #[test]
    fn host_map_finds_offset_and_drift_under_jitter() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut m = HostClock::new();
        let offset = 1_700_000_000_000_000_000i64;
        let drift = 50e-6; // host runs 50 ppm fast
        for k in 0..120_000u64 {
            let board = k * 1_000_000; // 1 kHz
            let true_host = offset + (board as f64 * (1.0 + drift)) as i64;
            // Jitter: 0..2 ms of delay, sometimes 20 ms.
            let mut delay = rng.random_range(20_000..2_000_000i64);
            if rng.random_bool(0.01) {
                delay += 20_000_000;
            }
            m.observe(board, true_host + delay);
        }
        assert!(
            (m.drift_ppm() - 50.0).abs() < 1.0,
            "drift {}",
            m.drift_ppm()
        );
        let board = 119_999 * 1_000_000u64;
        let true_host = offset + (board as f64 * (1.0 + drift)) as i64;
        let err = m.host_ns(board).unwrap() - true_host;
        // The minimum delay in a window of 1000 uniform draws is about 2 us above 20 us.
        assert!((0..200_000).contains(&err), "error {err} ns");
    }
}
