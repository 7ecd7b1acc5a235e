//! Serving the simulated board on a pseudo-tty in real time.
#![cfg_attr(not(target_os = "linux"), allow(dead_code))]

use super::board::SimBoard;
#[cfg(target_os = "linux")]
use crate::transport::pty::Pty;
use std::time::Duration;
use tokio::sync::watch;
use tokio::time::Instant;

/// When to stop serving.
#[derive(Debug, Clone, Copy, Default)]
pub struct ServeOptions {
    /// Stop after the first streaming session ends with a stop command.
    pub once: bool,
    /// Stop after this many seconds.
    pub seconds: Option<f64>,
    /// The board's time zero (its clock keeps running over several calls, e.g. across an
    /// unplug); default: now.
    pub epoch: Option<Instant>,
    /// Return at this time since `epoch`, s, with the board still running (an unplug: the
    /// caller closes the pty).
    pub until_s: Option<f64>,
    /// A deaf board: once it streams it reads nothing more from the link (the results sent
    /// back, and the stop, pile up unread), as a board whose receive side hung.
    pub deaf: bool,
}

/// Output queued beyond this many bytes while nobody reads is dropped (the board's FIFO
/// would have overflowed long before).
const MAX_PENDING: usize = 1 << 20;
/// Time the board stays up after a `once` session ended, s.
const LINGER_S: f64 = 0.5;

/// Serves `board` on `pty` until `shutdown` turns true or the options say stop; returns the
/// board for its final statistics.
#[cfg(target_os = "linux")]
pub async fn serve_pty(
    mut board: SimBoard,
    pty: &Pty,
    opts: ServeOptions,
    mut shutdown: watch::Receiver<bool>,
) -> std::io::Result<SimBoard> {
    let t0 = opts.epoch.unwrap_or_else(Instant::now);
    let mut rx = vec![0u8; 4096];
    // When the session ended (with `once`): the board lingers a moment so the bridge reads
    // everything before the pty hangs up (a hang-up discards unread input).
    let mut ended_at: Option<f64> = None;
    loop {
        let now = t0.elapsed().as_secs_f64();
        board.advance(now);
        let out = board.output();
        while !out.is_empty() {
            let n = pty.try_write(out)?;
            if n == 0 {
                break;
            }
            out.drain(..n);
        }
        if out.len() > MAX_PENDING {
            out.clear();
        }
        let pending = !out.is_empty();
        if ended_at.is_some_and(|t| now >= t + LINGER_S) && !pending {
            break;
        }
        if opts.seconds.is_some_and(|s| now >= s) || *shutdown.borrow() {
            break;
        }
        if opts.until_s.is_some_and(|u| now >= u) {
            // Unplugged: nothing more is read or written here.
            return Ok(board);
        }
        let wake = board.next_due_s().map_or(now + 0.05, |d| d.min(now + 0.05));
        let wake = opts.until_s.map_or(wake, |u| wake.min(u));
        let wake = t0 + Duration::from_secs_f64(wake.max(now));
        tokio::select! {
            r = pty.readable(), if !(opts.deaf && board.streaming()) => {
                r?;
                loop {
                    let n = pty.try_read(&mut rx)?;
                    if n == 0 { break; }
                    let (was, commands) = (board.streaming(), board.commands());
                    board.receive(&rx[..n], t0.elapsed().as_secs_f64());
                    // The session ends with the host's stop; a played-back recording that
                    // ran out ends with the host's next command (its stop).
                    let stopped = (was && !board.streaming())
                        || (board.exhausted() && board.commands() > commands);
                    if opts.once && stopped && ended_at.is_none() {
                        ended_at = Some(t0.elapsed().as_secs_f64());
                    }
                }
            }
            r = pty.writable(), if pending => { r?; }
            _ = tokio::time::sleep_until(wake) => {}
            _ = shutdown.changed() => {}
        }
    }
    // Whatever the host wrote before the end is still read and counted (the results of the
    // last samples).
    loop {
        let n = pty.try_read(&mut rx)?;
        if n == 0 {
            break;
        }
        board.receive(&rx[..n], t0.elapsed().as_secs_f64());
    }
    Ok(board)
}

/// Serves `board` over any byte stream (the SocketCAN transport's text) until `shutdown`
/// turns true, the stream ends, or the options say stop; returns the board.
pub async fn serve_stream<S>(
    mut board: SimBoard,
    mut stream: S,
    opts: ServeOptions,
    mut shutdown: watch::Receiver<bool>,
) -> std::io::Result<SimBoard>
where
    S: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin,
{
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let t0 = Instant::now();
    let mut rx = vec![0u8; 4096];
    let mut ended_at: Option<f64> = None;
    loop {
        let now = t0.elapsed().as_secs_f64();
        board.advance(now);
        if !board.output().is_empty() {
            stream.write_all(board.output()).await?;
            board.output().clear();
        }
        if ended_at.is_some_and(|t| now >= t + LINGER_S) || opts.seconds.is_some_and(|s| now >= s) {
            break;
        }
        if *shutdown.borrow() && ended_at.is_none() {
            // Keep reading a moment: what the host sent last is still on its way.
            ended_at = Some(now);
        }
        let wake = board.next_due_s().map_or(now + 0.05, |d| d.min(now + 0.05));
        let wake = t0 + Duration::from_secs_f64(wake.max(now));
        tokio::select! {
            r = stream.read(&mut rx) => {
                let n = r?;
                if n == 0 {
                    break;
                }
                let (was, commands) = (board.streaming(), board.commands());
                board.receive(&rx[..n], t0.elapsed().as_secs_f64());
                let stopped = (was && !board.streaming())
                    || (board.exhausted() && board.commands() > commands);
                if opts.once && stopped && ended_at.is_none() {
                    ended_at = Some(t0.elapsed().as_secs_f64());
                }
            }
            _ = tokio::time::sleep_until(wake) => {}
            _ = shutdown.changed() => {}
        }
    }
    Ok(board)
}
