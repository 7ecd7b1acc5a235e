//! Sequence-number bookkeeping shared by the UART and CAN decoders: gaps, duplicates, frames
//! that arrive late (reordered) and sender restarts.
//!
//! The tracker remembers which of the last [`WINDOW`] sequence numbers below the highest one
//! arrived. A number above the highest is in order (a jump counts the numbers skipped as
//! lost); one inside the window that did not arrive yet is **late**: it is taken back from
//! the lost count and counted `reordered`; one that already arrived is a duplicate (dropped);
//! anything further back is a **restart** of the sender (a board reset), counted in
//! `seq_resets`, and the window starts again there.

use super::LinkCounters;

/// How far back (sequence numbers below the highest seen) a frame still counts as late
/// rather than as a restart of the sender.
pub const WINDOW: u32 = 64;

/// What the last frame's sequence number said.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SeqStatus {
    /// The first frame, or the next in order after `lost_before` missing ones.
    #[default]
    InOrder,
    /// In order after this many sequence numbers that never arrived (so far).
    After(u32),
    /// Older than the highest seen, inside the window: it arrived late (reordered).
    Late,
    /// Far behind the highest seen: the sender started again (board reset).
    Restart,
}

impl SeqStatus {
    /// Sequence numbers found missing just before this frame.
    pub fn lost_before(self) -> u32 {
        match self {
            SeqStatus::After(n) => n,
            _ => 0,
        }
    }
}

/// The tracker.
#[derive(Debug, Clone, Default)]
pub struct SeqTracker {
    last: Option<u32>,
    /// Bit k: sequence number `last - k` arrived.
    seen: u64,
    status: SeqStatus,
}

impl SeqTracker {
    /// Takes `seq`, counts into `c`; false for a duplicate (to be dropped).
    #[inline(always)]
    pub fn track(&mut self, seq: u32, c: &mut LinkCounters) -> bool {
        let Some(last) = self.last else {
            c.seq_first = Some(seq);
            self.start(seq, c);
            return true;
        };
        let d = seq.wrapping_sub(last);
        if d == 0 {
            c.duplicates += 1;
            return false;
        }
        if d < 0x8000_0000 {
            self.status = if d > 1 {
                c.seq_gaps += 1;
                c.frames_lost += u64::from(d - 1);
                SeqStatus::After(d - 1)
            } else {
                SeqStatus::InOrder
            };
            self.seen = if d >= 64 { 0 } else { self.seen << d } | 1;
            self.last = Some(seq);
            c.seq_last = Some(seq);
            return true;
        }
        let back = last.wrapping_sub(seq);
        if back < WINDOW {
            if self.seen >> back & 1 == 1 {
                c.duplicates += 1;
                return false;
            }
            self.seen |= 1 << back;
            c.frames_lost = c.frames_lost.saturating_sub(1);
            c.reordered += 1;
            self.status = SeqStatus::Late;
            return true;
        }
        c.seq_resets += 1;
        self.start(seq, c);
        self.status = SeqStatus::Restart;
        true
    }

    fn start(&mut self, seq: u32, c: &mut LinkCounters) {
        self.last = Some(seq);
        self.seen = 1;
        self.status = SeqStatus::InOrder;
        c.seq_last = Some(seq);
    }

    /// The highest sequence number seen (since the last restart).
    pub fn last(&self) -> Option<u32> {
        self.last
    }

    /// What the last frame taken said.
    pub fn status(&self) -> SeqStatus {
        self.status
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(seqs: &[u32]) -> (LinkCounters, Vec<(bool, SeqStatus)>) {
        let mut t = SeqTracker::default();
        let mut c = LinkCounters::default();
        let out = seqs
            .iter()
            .map(|&s| (t.track(s, &mut c), t.status()))
            .collect();
        (c, out)
    }

    #[test]
    fn a_late_frame_is_not_lost_and_a_repeat_is_dropped() {
        let (c, out) = run(&[1, 2, 4, 3, 5, 3, 5]);
        assert_eq!((c.frames_lost, c.reordered, c.duplicates), (0, 1, 2));
        assert_eq!(out[2], (true, SeqStatus::After(1)));
        assert_eq!(out[3], (true, SeqStatus::Late));
        assert!(!out[5].0 && !out[6].0);
        assert_eq!(c.seq_resets, 0);
    }

    #[test]
    fn a_jump_far_back_is_a_restart() {
        let (c, out) = run(&[1000, 1001, 0, 1, 3]);
        assert_eq!(out[2], (true, SeqStatus::Restart));
        assert_eq!((c.seq_resets, c.frames_lost, c.seq_gaps), (1, 1, 1));
    }

    #[test]
    fn gaps_wider_than_the_window_and_the_wrap() {
        let (c, _) = run(&[u32::MAX - 1, u32::MAX, 0, 200, 150, 199]);
        // 1..=199 missing, then 150 and 199 arrive late.
        assert_eq!((c.frames_lost, c.reordered, c.seq_resets), (197, 2, 0));
    }
}
