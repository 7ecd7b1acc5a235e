//! The event stream out of the pipeline, and the one trait every output implements.
//!
//! The run loop ([`super::Run`]) and the [`super::Processor`] it drives emit [`Event`]s in
//! order: what was read, the board, each sample with its estimate, each result sent back,
//! notices, statistics, CAN frames, the link going and coming. An [`Output`] receives them
//! all and keeps what it needs; a [`Fanout`] holds any number of outputs. The text output,
//! the UDP stream, the MCAP recorder (plain or rotating), the candump writer and the
//! terminal's status line are each one `Output`.

use super::{CalibratedSample, Notice, RunStats};
use crate::board::Board;
use crate::protocol::ResultMsg;
use crate::protocol::can::CanFrame;

/// One thing that happened in a run. Times are host UNIX time, ns.
#[derive(Debug, Clone, Copy)]
pub enum Event<'a> {
    /// Bytes as read from the link at `rx_ns`, `now_s` seconds into the run: what a
    /// recording keeps to replay the run exactly.
    LinkRead {
        /// Host receive time, ns since the UNIX epoch.
        rx_ns: i64,
        /// Run time, s.
        now_s: f64,
        /// The bytes.
        bytes: &'a [u8],
    },
    /// The board description: first, and again whenever it changes (before its samples).
    Board(&'a Board),
    /// A calibrated sample, with its estimate when an estimator runs.
    Sample(&'a CalibratedSample),
    /// A result frame queued for the board.
    Result {
        /// Host time, ns since the UNIX epoch.
        t_ns: i64,
        /// The result.
        result: &'a ResultMsg,
    },
    /// Something a person should know (decode error, board status, nack, isolation).
    Notice {
        /// Host time, ns since the UNIX epoch.
        t_ns: i64,
        /// The notice.
        notice: &'a Notice,
    },
    /// The run's counters: about once a second, and once more at the end (`last`).
    Stats {
        /// Host time, ns since the UNIX epoch.
        t_ns: i64,
        /// The counters.
        stats: &'a RunStats,
        /// The final statistics of the run.
        last: bool,
    },
    /// A CAN frame received from the bus (`sent` false) or sent to it (CAN links only).
    CanFrame {
        /// Host time, ns since the UNIX epoch.
        t_ns: i64,
        /// Sent by the bridge.
        sent: bool,
        /// The frame.
        frame: &'a CanFrame,
    },
    /// The link went away (unplugged, hung up, stalled); the run tries to open it again.
    LinkLost {
        /// Host time, ns since the UNIX epoch.
        t_ns: i64,
        /// How it went.
        why: &'a str,
    },
    /// The link is open again after a loss; the handshake restarts.
    LinkUp {
        /// Host time, ns since the UNIX epoch.
        t_ns: i64,
    },
}

impl Event<'_> {
    /// The event as one line of text for a log, for the events a log keeps (notices and the
    /// link going and coming).
    pub fn log_text(&self) -> Option<String> {
        match self {
            Event::Notice { notice, .. } => Some(super::notice_text(notice)),
            Event::LinkLost { why, .. } => Some(format!("link lost ({why}); reconnecting")),
            Event::LinkUp { .. } => Some("link reconnected; handshake again".into()),
            _ => None,
        }
    }
}

impl Event<'_> {
    /// Tells the run's story to `tracing` (`RUST_LOG=debug` shows it): the link lost and
    /// back, the board, resets, resyncs and other notices, the statistics; every sample at
    /// trace level.
    pub fn trace(&self) {
        match self {
            Event::LinkRead { bytes, .. } => tracing::trace!(bytes = bytes.len(), "link read"),
            Event::Board(b) => tracing::info!(
                serial = %b.serial,
                gyros = b.channels.len(),
                rate_hz = b.sample_rate_hz,
                "board info"
            ),
            Event::Sample(s) => tracing::trace!(seq = s.seq, lost_before = s.lost_before, "sample"),
            Event::Result { result, .. } => tracing::trace!(seq = result.sample_seq, "result sent"),
            Event::Notice { notice, .. } => match notice {
                Notice::Decode(e) => tracing::debug!(%e, "resync"),
                Notice::Board => {}
                n @ Notice::Overload { .. } => tracing::warn!("{}", super::notice_text(n)),
                n => tracing::info!("{}", super::notice_text(n)),
            },
            Event::Stats { stats, last, .. } => tracing::debug!(
                samples = stats.samples,
                crc_errors = stats.link.crc_errors,
                gaps = stats.link.seq_gaps,
                resyncs = stats.link.resyncs,
                reconnects = stats.reconnects,
                last,
                "stats"
            ),
            Event::CanFrame { frame, sent, .. } => {
                tracing::trace!(id = frame.id, sent, "CAN frame")
            }
            Event::LinkLost { why, .. } => tracing::warn!(%why, "link lost; reconnecting"),
            Event::LinkUp { .. } => tracing::info!("link up again; handshake"),
        }
    }
}

/// Where events go. Every output of the bridge implements this one trait.
pub trait Output {
    /// One event, in order. An error ends the run (the board is stopped and the link
    /// drained first); an output that can lose data without harm (UDP) counts its failures
    /// instead of returning them.
    fn event(&mut self, ev: &Event<'_>) -> std::io::Result<()>;
    /// Pushes buffered output out: about once a second, before a paced replay waits, and
    /// before [`Output::finish`].
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
    /// The run ended: finish what is open (a session file's summary). Called once.
    fn finish(&mut self) -> std::io::Result<()> {
        self.flush()
    }
    /// Records this output dropped rather than block the run (a stopped reader), so far.
    fn dropped(&self) -> u64 {
        0
    }
}

impl<T: Output + ?Sized> Output for &mut T {
    fn event(&mut self, ev: &Event<'_>) -> std::io::Result<()> {
        (**self).event(ev)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        (**self).flush()
    }
    fn finish(&mut self) -> std::io::Result<()> {
        (**self).finish()
    }
    fn dropped(&self) -> u64 {
        (**self).dropped()
    }
}

impl<T: Output + ?Sized> Output for Box<T> {
    fn event(&mut self, ev: &Event<'_>) -> std::io::Result<()> {
        (**self).event(ev)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        (**self).flush()
    }
    fn finish(&mut self) -> std::io::Result<()> {
        (**self).finish()
    }
    fn dropped(&self) -> u64 {
        (**self).dropped()
    }
}

/// Any number of outputs as one: each event goes to every output in the order they were
/// added; the first error is returned (and every output still gets every event).
#[derive(Default)]
pub struct Fanout<'a> {
    outputs: Vec<Box<dyn Output + 'a>>,
}

impl<'a> Fanout<'a> {
    /// No outputs yet.
    pub fn new() -> Fanout<'a> {
        Fanout::default()
    }

    /// Adds an output (by value, or `&mut` to keep it for after the run).
    pub fn add(&mut self, o: impl Output + 'a) -> &mut Self {
        self.outputs.push(Box::new(o));
        self
    }

    /// Outputs held.
    pub fn len(&self) -> usize {
        self.outputs.len()
    }

    /// True with no output.
    pub fn is_empty(&self) -> bool {
        self.outputs.is_empty()
    }

    fn each(
        &mut self,
        mut f: impl FnMut(&mut dyn Output) -> std::io::Result<()>,
    ) -> std::io::Result<()> {
        let mut first = Ok(());
        for o in &mut self.outputs {
            if let Err(e) = f(o.as_mut())
                && first.is_ok()
            {
                first = Err(e);
            }
        }
        first
    }
}

impl Output for Fanout<'_> {
    fn event(&mut self, ev: &Event<'_>) -> std::io::Result<()> {
        self.each(|o| o.event(ev))
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.each(|o| o.flush())
    }
    fn finish(&mut self) -> std::io::Result<()> {
        self.each(|o| o.finish())
    }
    fn dropped(&self) -> u64 {
        self.outputs.iter().map(|o| o.dropped()).sum()
    }
}

/// An output that keeps nothing.
pub struct Discard;

impl Output for Discard {
    fn event(&mut self, _: &Event<'_>) -> std::io::Result<()> {
        Ok(())
    }
}

/// Calls `f` for every event (a collector for tests, summaries and offline analysis).
pub struct OnEvent<F>(pub F);

impl<F: FnMut(&Event<'_>)> Output for OnEvent<F> {
    fn event(&mut self, ev: &Event<'_>) -> std::io::Result<()> {
        (self.0)(ev);
        Ok(())
    }
}
