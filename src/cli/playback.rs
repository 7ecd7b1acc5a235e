//! `replay --foxglove`: a recorded session served to the Foxglove app with its playback
//! controls (play, pause, seek, speed on the app's timeline).
//!
//! The session plays through the same pipeline as `replay`, paced by its receive times
//! at the asked speed. A seek starts the pipeline over from the first link read with the
//! server's messages muted up to the target (so the estimate at the target is the one a
//! straight replay gives), then plays on from there. It runs until Ctrl-C.

use super::replay::{read_session, recorded_board};
use crate::pipeline::RunOptions;
use crate::sink::foxglove::{FoxgloveServer, Setup};
use anyhow::Context;
use foxglove::websocket::{PlaybackCommand, PlaybackControlRequest, PlaybackState, PlaybackStatus};
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

/// What the app asked for.
#[derive(Debug, Clone, Copy)]
struct Ctl {
    playing: bool,
    /// Multiple of the recorded time.
    speed: f64,
    /// A seek to this receive time (UNIX ns) not yet done.
    seek: Option<u64>,
    /// Changed since the pacing anchor was set (play, pause, speed).
    changed: bool,
    /// Ctrl-C.
    quit: bool,
    /// A client sent a playback request (then it decides when to play).
    asked: bool,
}

struct Shared {
    ctl: Mutex<Ctl>,
    wake: Condvar,
    /// Receive time of the last read played, UNIX ns.
    now_ns: AtomicU64,
}

impl Shared {
    fn state(
        &self,
        c: &Ctl,
        ended: bool,
        did_seek: bool,
        request_id: Option<String>,
    ) -> PlaybackState {
        PlaybackState {
            status: match (ended, c.playing) {
                (true, _) => PlaybackStatus::Ended,
                (false, true) => PlaybackStatus::Playing,
                (false, false) => PlaybackStatus::Paused,
            },
            current_time: self.now_ns.load(Ordering::Relaxed),
            playback_speed: c.speed as f32,
            did_seek,
            request_id,
        }
    }
}

/// The first and last receive times of the session's link reads, UNIX ns.
fn time_range(parts: &[PathBuf]) -> anyhow::Result<(u64, u64)> {
    let mut range: Option<(i64, i64)> = None;
    for part in parts {
        read_session(part, &mut |_, r| {
            let (a, _) = range.get_or_insert((r.rx_ns, r.rx_ns));
            range = Some((*a, r.rx_ns));
            Ok(true)
        })?;
    }
    let (a, b) = range.context("the session holds no link reads")?;
    Ok((u64::try_from(a).unwrap_or(0), u64::try_from(b).unwrap_or(0)))
}

/// How one pass over the session ended.
enum Pass {
    /// A seek: start over, muted up to the target.
    Seek(u64),
    /// The end of the recording.
    End,
    /// Ctrl-C.
    Quit,
}

/// Serves `parts` on `addr` until Ctrl-C.
pub async fn serve(
    parts: Vec<PathBuf>,
    opts: RunOptions,
    addr: &str,
    speed: Option<f64>,
) -> anyhow::Result<()> {
    let (from_ns, to_ns) = time_range(&parts)?;
    let shared = Arc::new(Shared {
        ctl: Mutex::new(Ctl {
            playing: false,
            speed: speed.unwrap_or(1.0),
            seek: None,
            changed: true,
            quit: false,
            asked: false,
        }),
        wake: Condvar::new(),
        now_ns: AtomicU64::new(from_ns),
    });
    let cb = shared.clone();
    let playback: crate::sink::foxglove::Playback = Arc::new(move |r: PlaybackControlRequest| {
        let mut c = cb.ctl.lock().expect("not poisoned");
        c.playing = r.playback_command == PlaybackCommand::Play;
        if r.playback_speed.is_finite() && r.playback_speed > 0.0 {
            c.speed = f64::from(r.playback_speed);
        }
        if let Some(t) = r.seek_time {
            c.seek = Some(t.clamp(from_ns, to_ns));
            cb.now_ns.store(t.clamp(from_ns, to_ns), Ordering::Relaxed);
        }
        c.changed = true;
        c.asked = true;
        cb.wake.notify_all();
        Some(cb.state(&c, false, r.seek_time.is_some(), Some(r.request_id)))
    });
    let mut server = FoxgloveServer::start(Setup {
        addr: addr.to_string(),
        services: None,
        parameters: Vec::new(),
        playback: Some((from_ns, to_ns, playback)),
    })
    .await
    .with_context(|| format!("--foxglove {addr}"))?;
    eprintln!(
        "gyrobridge replay: Foxglove WebSocket on ws://{} ({:.1} s of recording; plays when a client connects, Ctrl-C ends)",
        server.local_addr(),
        (to_ns - from_ns) as f64 * 1e-9
    );
    let (_stop, mut shutdown) = super::shutdown_channel();
    let quit = shared.clone();
    tokio::spawn(async move {
        let _ = shutdown.changed().await;
        quit.ctl.lock().expect("not poisoned").quit = true;
        quit.wake.notify_all();
    });
    let s = shared.clone();
    let mut server = tokio::task::spawn_blocking(move || -> anyhow::Result<FoxgloveServer> {
        // Plays when the first client connects.
        while server.clients() == 0 {
            let c = s.ctl.lock().expect("not poisoned");
            if c.quit {
                return Ok(server);
            }
            if c.asked {
                break;
            }
            drop(s.wake.wait_timeout(c, Duration::from_millis(50)));
        }
        {
            let mut c = s.ctl.lock().expect("not poisoned");
            if !c.asked {
                c.playing = true;
            }
        }
        let mut target = None;
        loop {
            match pass(&parts, &opts, &mut server, &s, target)? {
                Pass::Quit => return Ok(server),
                Pass::Seek(t) => target = Some(t),
                Pass::End => {
                    let c = *s.ctl.lock().expect("not poisoned");
                    server.playback_state(s.state(&c, true, false, None));
                    // Wait for a seek (the app's timeline) or Ctrl-C.
                    let mut c = s.ctl.lock().expect("not poisoned");
                    loop {
                        if c.quit {
                            return Ok(server);
                        }
                        if let Some(t) = c.seek {
                            target = Some(t);
                            break;
                        }
                        c = s.wake.wait(c).expect("not poisoned");
                    }
                }
            }
        }
    })
    .await??;
    server.shutdown().await;
    Ok(())
}

/// One pass over the session: from its first read, muted before `target`, paced from
/// there by the app's controls.
fn pass(
    parts: &[PathBuf],
    opts: &RunOptions,
    server: &mut FoxgloveServer,
    s: &Shared,
    target: Option<u64>,
) -> anyhow::Result<Pass> {
    let target_ns = target.map_or(i64::MIN, |t| i64::try_from(t).unwrap_or(i64::MAX));
    {
        let mut c = s.ctl.lock().expect("not poisoned");
        c.seek = None;
        c.changed = true;
    }
    server.mute_before(target_ns);
    let slot = server.state_slot();
    let mut ended = Pass::End;
    let mut replay = crate::pipeline::Run::new(opts, server).replayer(None);
    // Wall clock and receive time the pacing counts from.
    let mut anchor: Option<(Instant, i64)> = None;
    let mut told = Instant::now();
    let mut told_state = target.is_some();
    for part in parts {
        if let Some(b) = recorded_board(part)? {
            replay.use_recorded_board(b);
        }
        let mut stop = false;
        read_session(part, &mut |_, r| {
            if r.rx_ns >= target_ns {
                match wait_for(s, r.rx_ns, &mut anchor) {
                    Some(p) => {
                        ended = p;
                        stop = true;
                        return Ok(false);
                    }
                    None => s
                        .now_ns
                        .store(u64::try_from(r.rx_ns).unwrap_or(0), Ordering::Relaxed),
                }
            }
            if !replay.feed(&r) {
                stop = true;
                return Ok(false);
            }
            if r.rx_ns >= target_ns && (told_state || told.elapsed() > Duration::from_millis(100)) {
                told = Instant::now();
                let c = *s.ctl.lock().expect("not poisoned");
                // The state after a seek says so once (the first read played after it).
                let did_seek = std::mem::take(&mut told_state);
                *slot.lock().expect("not poisoned") = Some(s.state(&c, false, did_seek, None));
            }
            Ok(true)
        })?;
        if stop {
            break;
        }
    }
    replay.end();
    Ok(ended)
}

/// Waits until the read at receive time `rx_ns` is due (paused: until played again).
/// `Some` when the pass must end instead (a seek, Ctrl-C).
fn wait_for(s: &Shared, rx_ns: i64, anchor: &mut Option<(Instant, i64)>) -> Option<Pass> {
    let mut c = s.ctl.lock().expect("not poisoned");
    loop {
        if c.quit {
            return Some(Pass::Quit);
        }
        if let Some(t) = c.seek {
            return Some(Pass::Seek(t));
        }
        if std::mem::take(&mut c.changed) {
            *anchor = None;
        }
        if !c.playing {
            *anchor = None;
            c = s.wake.wait(c).expect("not poisoned");
            continue;
        }
        let (t0, r0) = *anchor.get_or_insert((Instant::now(), rx_ns));
        let due = t0 + Duration::from_secs_f64(((rx_ns - r0) as f64 * 1e-9 / c.speed).max(0.0));
        let now = Instant::now();
        if now >= due {
            return None;
        }
        c = s.wake.wait_timeout(c, due - now).expect("not poisoned").0;
    }
}
