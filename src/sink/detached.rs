//! A writer that never blocks the run loop: writes are gathered into chunks and handed to
//! a thread that does the blocking writes (stdout read by a slow or stopped reader: `run |
//! less`, `run | sleep 30`). When the thread's queue is full the chunk is dropped and its
//! writes counted, never silent; the run goes on, and a shutdown is never held up.

use std::io::{self, Write};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Bytes gathered before a chunk goes to the thread.
const CHUNK_BYTES: usize = 64 * 1024;
/// Chunks the thread's queue holds (4 MiB in all).
const QUEUE_CHUNKS: usize = 64;

/// What a writer that can be finished without blocking reports.
pub trait Drain {
    /// Waits at most `timeout` for what was queued to be written; what is still queued
    /// then counts as dropped.
    fn drain(&mut self, timeout: Duration) -> io::Result<()>;
    /// Writes (lines, for a line-per-write writer) dropped so far.
    fn dropped(&self) -> u64 {
        0
    }
}

impl<W: Write> Drain for io::BufWriter<W> {
    fn drain(&mut self, _: Duration) -> io::Result<()> {
        self.flush()
    }
}

/// The non-blocking writer (see the module doc).
pub struct Detached {
    buf: Vec<u8>,
    /// Writes in `buf`.
    writes_in_buf: u64,
    tx: Option<SyncSender<(Vec<u8>, u64)>>,
    /// Writes handed to the thread.
    queued: u64,
    /// Writes the thread has written.
    written: Arc<AtomicU64>,
    /// The thread's first write error (a closed pipe).
    error: Arc<Mutex<Option<io::Error>>>,
    thread: Option<std::thread::JoinHandle<()>>,
    dropped: u64,
}

impl Detached {
    /// Writes to `out` from a thread of its own.
    pub fn new(mut out: impl Write + Send + 'static) -> Detached {
        let (tx, rx) = std::sync::mpsc::sync_channel::<(Vec<u8>, u64)>(QUEUE_CHUNKS);
        let written = Arc::new(AtomicU64::new(0));
        let error = Arc::new(Mutex::new(None));
        let (w, e) = (written.clone(), error.clone());
        let thread = std::thread::spawn(move || {
            for (chunk, n) in rx {
                if let Err(err) = out.write_all(&chunk).and_then(|()| out.flush()) {
                    *e.lock().unwrap_or_else(|p| p.into_inner()) = Some(err);
                    return;
                }
                w.fetch_add(n, Ordering::Relaxed);
            }
        });
        Detached {
            buf: Vec::with_capacity(CHUNK_BYTES),
            writes_in_buf: 0,
            tx: Some(tx),
            queued: 0,
            written,
            error,
            thread: Some(thread),
            dropped: 0,
        }
    }

    fn thread_error(&self) -> Option<io::Error> {
        let e = self.error.lock().unwrap_or_else(|p| p.into_inner());
        e.as_ref().map(|e| io::Error::new(e.kind(), e.to_string()))
    }

    /// Hands the gathered writes to the thread, or drops them when its queue is full.
    fn send(&mut self) -> io::Result<()> {
        if let Some(e) = self.thread_error() {
            return Err(e);
        }
        if self.buf.is_empty() {
            return Ok(());
        }
        let chunk = std::mem::replace(&mut self.buf, Vec::with_capacity(CHUNK_BYTES));
        let n = std::mem::take(&mut self.writes_in_buf);
        match self.tx.as_ref().map(|tx| tx.try_send((chunk, n))) {
            Some(Ok(())) => self.queued += n,
            Some(Err(TrySendError::Full(_))) | None => self.dropped += n,
            Some(Err(TrySendError::Disconnected(_))) => {
                return Err(self
                    .thread_error()
                    .unwrap_or_else(|| io::Error::other("the output thread ended")));
            }
        }
        Ok(())
    }
}

impl Write for Detached {
    fn write(&mut self, b: &[u8]) -> io::Result<usize> {
        self.buf.extend_from_slice(b);
        self.writes_in_buf += 1;
        if self.buf.len() >= CHUNK_BYTES {
            self.send()?;
        }
        Ok(b.len())
    }

    /// Hands what was gathered to the thread (it does not wait for it to be written).
    fn flush(&mut self) -> io::Result<()> {
        self.send()
    }
}

impl Drain for Detached {
    fn drain(&mut self, timeout: Duration) -> io::Result<()> {
        self.send()?;
        // Closing the queue ends the thread once it has written what it holds.
        self.tx = None;
        let until = Instant::now() + timeout;
        while self.thread.as_ref().is_some_and(|t| !t.is_finished()) && Instant::now() < until {
            std::thread::sleep(Duration::from_millis(5));
        }
        if self.thread.as_ref().is_some_and(|t| t.is_finished())
            && let Some(t) = self.thread.take()
        {
            let _ = t.join();
        }
        // Still queued (a reader that stopped): dropped, and the thread left behind.
        self.dropped += self
            .queued
            .saturating_sub(self.written.load(Ordering::Relaxed));
        self.queued = self.written.load(Ordering::Relaxed);
        match self.thread_error() {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }

    fn dropped(&self) -> u64 {
        self.dropped
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A writer whose reader never reads: every write blocks for good.
    struct Stuck;
    impl Write for Stuck {
        fn write(&mut self, _: &[u8]) -> io::Result<usize> {
            std::thread::sleep(Duration::from_secs(3600));
            Ok(0)
        }
        fn flush(&mut self) -> io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn a_stuck_reader_never_blocks_the_writer_and_the_drops_are_counted() {
        let mut d = Detached::new(Stuck);
        let line = [b'x'; 99];
        let t0 = Instant::now();
        let n = 100_000u64;
        for _ in 0..n {
            d.write_all(&line).unwrap();
        }
        d.flush().unwrap();
        d.drain(Duration::from_millis(50)).unwrap();
        assert!(t0.elapsed() < Duration::from_secs(60));
        // Everything was either dropped at the full queue or left queued: all counted.
        assert_eq!(d.dropped(), n);
    }

    #[test]
    fn a_reader_that_keeps_up_gets_every_write() {
        let out = Arc::new(Mutex::new(Vec::new()));
        struct Shared(Arc<Mutex<Vec<u8>>>);
        impl Write for Shared {
            fn write(&mut self, b: &[u8]) -> io::Result<usize> {
                self.0.lock().unwrap().extend_from_slice(b);
                Ok(b.len())
            }
            fn flush(&mut self) -> io::Result<()> {
                Ok(())
            }
        }
        let mut d = Detached::new(Shared(out.clone()));
        for i in 0..10_000 {
            writeln!(d, "{i}").unwrap();
        }
        d.drain(Duration::from_secs(10)).unwrap();
        assert_eq!(d.dropped(), 0);
        let text = String::from_utf8(out.lock().unwrap().clone()).unwrap();
        assert_eq!(text.lines().count(), 10_000);
        assert_eq!(text.lines().last(), Some("9999"));
    }
}
