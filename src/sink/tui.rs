//! The terminal dashboard of a live run (`run --tui`, ratatui): one row per gyro (rate, drift
//! estimate, its sigma, health: healthy, or isolated and by which test), the fused rate with
//! its sigma, a sparkline of the last 10 s of each, the link line (sample rate, CRC errors,
//! gaps and frames lost, resyncs, duplicates, reconnects, the round trip of the last command
//! the board acknowledged) and the last notices.
//!
//! An [`Output`] like any other, and it never draws in the run loop: `event` only updates the
//! view under a lock; a thread of its own draws it ten times a second and reads the keys. `q`
//! (or Ctrl-C, which the terminal's raw mode turns into a key) asks the run to stop exactly as
//! a signal does, so the board is stopped, the link drained and a recording finished.
//! [`Output::finish`] (the run ended) stops the thread and gives the terminal back.
//!
//! The dashboard is fed [`DashMsg`]s, one small JSON-able message per thing it shows. `run
//! --monitor HOST:PORT` ([`MonitorServer`]) sends the same messages as JSON lines over TCP to
//! every `gyrobridge monitor HOST:PORT` that connects ([`monitor`]), so a person can look at a
//! running bridge (a recording, a service) without stopping it: the board message first to a
//! client that connects late, samples at most 50 times a second (the newest one; the
//! dashboard shows 10 points a second), and a client too slow to keep up loses messages, which
//! it is told of, never the bridge's time.

use crate::pipeline::{Event, Notice, Output};
use ratatui::crossterm::event::{self as term, KeyCode, KeyEventKind, KeyModifiers};
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Style};
use ratatui::text::Line;
use ratatui::widgets::{Paragraph, Sparkline, Wrap};
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// Sparkline points kept: one per [`POINT_NS`] over the last 10 s.
const POINTS: usize = 100;
/// Spacing of the sparkline points, ns (100 ms).
const POINT_NS: i64 = 100_000_000;
/// Notices kept for the bottom lines.
const NOTICES: usize = 8;

/// What the dashboard shows, updated by the run loop, read by the drawing thread.
#[derive(Default)]
struct View {
    serial: String,
    board_rate_hz: u32,
    estimator: String,
    names: Vec<String>,
    /// Latest rate of each gyro, deg/s.
    rates_dps: Vec<f64>,
    /// Latest drift estimate and its sigma of each gyro, deg/s.
    drift_dps: Vec<f64>,
    drift_sigma_dps: Vec<f64>,
    /// Latest fused rate and its sigma, deg/s.
    fused: Option<(f64, f64)>,
    /// Gyros isolated (bit i: gyro i), and the test that isolated each.
    isolated_mask: u32,
    why: Vec<Option<String>>,
    /// Rate history of each gyro and of the fused rate, deg/s, one point per 100 ms.
    history: Vec<VecDeque<f64>>,
    fused_history: VecDeque<f64>,
    last_point_ns: i64,
    stats: Option<LinkLine>,
    notices: VecDeque<String>,
}

impl View {
    /// Room for at least `n` gyros (never less: a notice about gyro 1 must not cut the
    /// history of gyro 2).
    fn sized(&mut self, n: usize) {
        if self.names.len() < n {
            self.names
                .extend((self.names.len()..n).map(|i| format!("g{i}")));
        }
        for v in [
            &mut self.rates_dps,
            &mut self.drift_dps,
            &mut self.drift_sigma_dps,
        ] {
            if v.len() < n {
                v.resize(n, f64::NAN);
            }
        }
        if self.why.len() < n {
            self.why.resize(n, None);
        }
        if self.history.len() < n {
            self.history.resize_with(n, VecDeque::new);
        }
    }

    fn notice(&mut self, text: String) {
        if self.notices.len() == NOTICES {
            self.notices.pop_front();
        }
        self.notices.push_back(text);
    }
}

/// The link line's figures, from the run's statistics.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct LinkLine {
    /// Samples per second over the last second, Hz.
    pub rate_hz: f64,
    /// Samples received.
    pub samples: u64,
    /// Frames with a bad CRC.
    pub crc_errors: u64,
    /// Gaps in the sequence numbers, and the frames lost in them.
    pub seq_gaps: u64,
    /// Frames lost in the gaps.
    pub frames_lost: u64,
    /// Decoder resynchronisations.
    pub resyncs: u64,
    /// Duplicate frames dropped.
    pub duplicates: u64,
    /// Times the link was opened again.
    pub reconnects: u64,
    /// Round trip of the last command the board acknowledged, ms.
    #[serde(default)]
    pub rtt_ms: Option<f64>,
}

impl LinkLine {
    /// The line as the dashboard shows it (after `link `).
    fn text(&self) -> String {
        format!(
            "{:.1} Hz | samples {} | crc {} | gaps {} (lost {}) | resyncs {} | dup {} | reconnects {} | rtt {}",
            self.rate_hz,
            self.samples,
            self.crc_errors,
            self.seq_gaps,
            self.frames_lost,
            self.resyncs,
            self.duplicates,
            self.reconnects,
            self.rtt_ms
                .map_or_else(|| "-".to_string(), |ms| format!("{ms:.1} ms"))
        )
    }
}

/// One thing the dashboard shows: what [`Tui`] makes of the run's events, and the JSON lines
/// (`{"board":{...}}`, `{"sample":{...}}`, ...) `run --monitor` sends.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(rename_all = "snake_case")]
pub enum DashMsg {
    /// The board: serial, sample rate (Hz), channel names.
    Board {
        /// Board serial.
        serial: String,
        /// Sample rate, Hz.
        rate_hz: u32,
        /// Channel names.
        names: Vec<String>,
    },
    /// A sample and its estimate.
    Sample {
        /// Board time mapped to host time, ns since the UNIX epoch.
        host_time_ns: i64,
        /// Each gyro's rate, deg/s (null: not calibrated).
        rates_dps: Vec<Option<f64>>,
        /// The estimate, when an estimator runs.
        estimate: Option<DashEstimate>,
    },
    /// A gyro isolated (`test` names the test) or taken back (`test` null).
    Isolation {
        /// Gyro index.
        gyro: usize,
        /// The test that isolated it.
        test: Option<String>,
    },
    /// The live estimator's name (for the title).
    Estimator {
        /// As on the command line.
        name: String,
    },
    /// A notice for the bottom lines.
    Notice {
        /// Its text.
        text: String,
    },
    /// The link line.
    Stats(LinkLine),
}

/// The estimate of a sample as the dashboard shows it (deg/s; null where not estimated).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct DashEstimate {
    /// Fused rate, deg/s.
    pub rate_dps: f64,
    /// Its one-sigma uncertainty, deg/s.
    pub rate_sigma_dps: f64,
    /// Each gyro's drift estimate, deg/s.
    pub drift_dps: Vec<Option<f64>>,
    /// Their one-sigma uncertainties, deg/s.
    pub drift_sigma_dps: Vec<Option<f64>>,
    /// Gyros isolated (bit i: gyro i).
    pub isolated_mask: u32,
}

/// NaN (not calibrated, not estimated) as null.
fn opt(v: &[f64]) -> Vec<Option<f64>> {
    v.iter().map(|x| x.is_finite().then_some(*x)).collect()
}

fn unopt(v: &[Option<f64>]) -> Vec<f64> {
    v.iter().map(|x| x.unwrap_or(f64::NAN)).collect()
}

/// The dashboard's messages for one event (none for most).
pub fn dash_msgs(ev: &Event<'_>) -> Vec<DashMsg> {
    match ev {
        Event::Board(b) => vec![DashMsg::Board {
            serial: b.serial.clone(),
            rate_hz: b.sample_rate_hz,
            names: b.channels.iter().map(|c| c.name.clone()).collect(),
        }],
        Event::Sample(s) => vec![DashMsg::Sample {
            host_time_ns: s.host_time_ns,
            rates_dps: opt(&s.rates_dps),
            estimate: s.estimate.as_ref().map(|e| DashEstimate {
                rate_dps: e.rate_dps,
                rate_sigma_dps: e.rate_sigma_dps,
                drift_dps: opt(&e.drift_dps),
                drift_sigma_dps: opt(&e.drift_sigma_dps),
                isolated_mask: e.isolated_mask,
            }),
        }],
        Event::Notice {
            notice: Notice::Isolation(e),
            ..
        } => {
            let mut v = vec![DashMsg::Isolation {
                gyro: e.gyro,
                test: e.isolated.then(|| e.test.name().to_string()),
            }];
            v.extend(ev.log_text().map(|text| DashMsg::Notice { text }));
            v
        }
        Event::Notice {
            notice: Notice::Decode(_) | Notice::Board,
            ..
        } => Vec::new(),
        Event::Notice { .. } | Event::LinkLost { .. } | Event::LinkUp { .. } => ev
            .log_text()
            .map(|text| DashMsg::Notice { text })
            .into_iter()
            .collect(),
        Event::Stats { stats, .. } => vec![DashMsg::Stats(LinkLine {
            rate_hz: stats.rate_hz,
            samples: stats.samples,
            crc_errors: stats.link.crc_errors,
            seq_gaps: stats.link.seq_gaps,
            frames_lost: stats.link.frames_lost,
            resyncs: stats.link.resyncs,
            duplicates: stats.link.duplicates,
            reconnects: stats.reconnects,
            rtt_ms: stats.command_rtt_ms,
        })],
        _ => Vec::new(),
    }
}

impl View {
    fn apply(&mut self, m: &DashMsg) {
        match m {
            DashMsg::Board {
                serial,
                rate_hz,
                names,
            } => {
                self.serial.clone_from(serial);
                self.board_rate_hz = *rate_hz;
                self.names.clone_from(names);
                self.sized(names.len());
            }
            DashMsg::Sample {
                host_time_ns,
                rates_dps,
                estimate,
            } => {
                self.sized(rates_dps.len());
                self.rates_dps = unopt(rates_dps);
                if let Some(e) = estimate {
                    self.drift_dps = unopt(&e.drift_dps);
                    self.drift_sigma_dps = unopt(&e.drift_sigma_dps);
                    // (Estimates as long as the sample: the drift rows stay in step.)
                    self.sized(rates_dps.len());
                    self.fused = Some((e.rate_dps, e.rate_sigma_dps));
                    self.isolated_mask = e.isolated_mask;
                }
                if host_time_ns.saturating_sub(self.last_point_ns) >= POINT_NS {
                    self.last_point_ns = *host_time_ns;
                    let rates = self.rates_dps.clone();
                    for (h, r) in self.history.iter_mut().zip(rates) {
                        push(h, r);
                    }
                    if let Some((f, _)) = self.fused {
                        push(&mut self.fused_history, f);
                    }
                }
            }
            DashMsg::Isolation { gyro, test } => {
                self.sized(gyro + 1);
                self.why[*gyro].clone_from(test);
            }
            DashMsg::Estimator { name } => self.estimator.clone_from(name),
            DashMsg::Notice { text } => self.notice(text.clone()),
            DashMsg::Stats(l) => self.stats = Some(l.clone()),
        }
    }
}

/// The dashboard: an output, and the thread that draws it.
pub struct Tui {
    view: Arc<Mutex<View>>,
    done: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<std::io::Result<()>>>,
}

impl Tui {
    /// Takes over the terminal (raw mode, the alternate screen) and starts drawing;
    /// `estimator` names the live estimator in the title; `stop` is sent `true` when the
    /// person quits (`q`, Ctrl-C).
    pub fn start(estimator: &str, stop: Arc<tokio::sync::watch::Sender<bool>>) -> Tui {
        let view = Arc::new(Mutex::new(View {
            estimator: estimator.to_string(),
            ..View::default()
        }));
        let done = Arc::new(AtomicBool::new(false));
        let (v, d) = (view.clone(), done.clone());
        let thread = std::thread::spawn(move || {
            draw_loop(&v, &d, &|| {
                let _ = stop.send(true);
            })
        });
        Tui {
            view,
            done,
            thread: Some(thread),
        }
    }

    fn stop_drawing(&mut self) -> std::io::Result<()> {
        self.done.store(true, Ordering::Relaxed);
        match self.thread.take().map(|t| t.join()) {
            Some(Ok(r)) => r,
            Some(Err(_)) => Err(std::io::Error::other("the dashboard's thread panicked")),
            None => Ok(()),
        }
    }
}

impl Drop for Tui {
    fn drop(&mut self) {
        let _ = self.stop_drawing();
    }
}

impl Output for Tui {
    fn event(&mut self, ev: &Event<'_>) -> std::io::Result<()> {
        let msgs = dash_msgs(ev);
        if !msgs.is_empty() {
            let mut v = self.view.lock().unwrap_or_else(|p| p.into_inner());
            for m in &msgs {
                v.apply(m);
            }
        }
        Ok(())
    }

    fn finish(&mut self) -> std::io::Result<()> {
        self.stop_drawing()
    }
}

fn push(h: &mut VecDeque<f64>, v: f64) {
    if h.len() == POINTS {
        h.pop_front();
    }
    h.push_back(v);
}

/// Draws ten times a second until `done`; `q` or Ctrl-C calls `quit`.
fn draw_loop(view: &Mutex<View>, done: &AtomicBool, quit: &dyn Fn()) -> std::io::Result<()> {
    let mut terminal = ratatui::try_init()?;
    let result = (|| -> std::io::Result<()> {
        while !done.load(Ordering::Relaxed) {
            {
                let v = view.lock().unwrap_or_else(|p| p.into_inner());
                terminal.draw(|f| render(f, &v))?;
            }
            if term::poll(Duration::from_millis(100))?
                && let term::Event::Key(k) = term::read()?
                && k.kind == KeyEventKind::Press
            {
                let ctrl_c =
                    k.code == KeyCode::Char('c') && k.modifiers.contains(KeyModifiers::CONTROL);
                if k.code == KeyCode::Char('q') || ctrl_c {
                    quit();
                }
            }
        }
        Ok(())
    })();
    ratatui::try_restore()?;
    result
}

/// A number in a fixed width, or `-` when unknown.
fn num(v: f64, width: usize, digits: usize) -> String {
    if v.is_finite() {
        format!("{v:>width$.digits$}")
    } else {
        format!("{:>width$}", "-")
    }
}

/// The sparkline of `h` in `area`: the last points that fit, scaled between their own
/// minimum and maximum.
fn spark(f: &mut ratatui::Frame, h: &VecDeque<f64>, area: Rect, style: Style) {
    let take = (area.width as usize).min(h.len());
    let pts: Vec<f64> = h.iter().skip(h.len() - take).copied().collect();
    let finite = pts.iter().filter(|v| v.is_finite());
    let lo = finite.clone().fold(f64::INFINITY, |a, &b| a.min(b));
    let hi = finite.fold(f64::NEG_INFINITY, |a, &b| a.max(b));
    let span = if hi > lo { hi - lo } else { 1.0 };
    let data: Vec<u64> = pts
        .iter()
        .map(|v| {
            if v.is_finite() {
                1 + ((v - lo) / span * 99.0) as u64
            } else {
                0
            }
        })
        .collect();
    f.render_widget(Sparkline::default().data(&data).max(100).style(style), area);
}

/// Width of a gyro row's text, columns (the sparkline takes the rest).
const ROW_TEXT: u16 = 60;

fn render(f: &mut ratatui::Frame, v: &View) {
    let area = f.area();
    let n = v.names.len();
    // Title, header, the gyros, the fused rate, the link line, then the notices.
    // (The link line takes two lines, so that it is never cut at 80 columns.)
    let fixed = 5u16;
    let room = area.height.saturating_sub(fixed + 1) as usize;
    let shown = n.min(room);
    let mut rows = vec![Constraint::Length(1); 2 + shown + 1];
    rows.push(Constraint::Length(2));
    rows.push(Constraint::Min(0));
    let parts = Layout::vertical(rows).split(area);
    let title = format!(
        "gyrobridge  board {}  {} Hz  estimator {}  (q quits)",
        if v.serial.is_empty() { "?" } else { &v.serial },
        v.board_rate_hz,
        v.estimator
    );
    f.render_widget(
        Paragraph::new(title).style(Style::default().fg(Color::Cyan)),
        parts[0],
    );
    f.render_widget(
        Paragraph::new(format!(
            "{:<8}{:>11}{:>11}{:>10}  {:<18}last 10 s",
            "gyro", "rate dps", "drift dps", "sigma", "health"
        )),
        parts[1],
    );
    for i in 0..shown {
        let isolated = v.isolated_mask & (1 << i) != 0;
        let health = match (isolated, v.why.get(i).cloned().flatten()) {
            (true, Some(t)) => format!("ISOLATED ({t})"),
            (true, None) => "ISOLATED".to_string(),
            (false, _) => "healthy".to_string(),
        };
        let line = format!(
            "{:<8}{}{}{}  {:<18}",
            v.names[i],
            num(v.rates_dps[i], 11, 4),
            num(v.drift_dps[i], 11, 4),
            num(v.drift_sigma_dps[i], 10, 4),
            health
        );
        let [text, sparkline] =
            Layout::horizontal([Constraint::Length(ROW_TEXT), Constraint::Min(0)])
                .areas(parts[2 + i]);
        let style = if isolated {
            Style::default().fg(Color::Red)
        } else {
            Style::default()
        };
        f.render_widget(Paragraph::new(line).style(style), text);
        spark(
            f,
            &v.history[i],
            sparkline,
            Style::default().fg(Color::Green),
        );
    }
    let fused_at = parts[2 + shown];
    let fused = match v.fused {
        Some((r, s)) => format!(
            "{:<8}{} +- {} dps{}",
            "fused",
            num(r, 11, 4),
            num(s, 8, 4),
            if shown < n {
                format!("  ({} more gyros)", n - shown)
            } else {
                String::new()
            }
        ),
        None => "fused   - (no estimator)".to_string(),
    };
    let [text, sparkline] =
        Layout::horizontal([Constraint::Length(ROW_TEXT), Constraint::Min(0)]).areas(fused_at);
    f.render_widget(
        Paragraph::new(fused).style(Style::default().fg(Color::Yellow)),
        text,
    );
    spark(
        f,
        &v.fused_history,
        sparkline,
        Style::default().fg(Color::Yellow),
    );
    let link = match &v.stats {
        Some(l) => format!("link {}", l.text()),
        None => "link: waiting for the first second of statistics".to_string(),
    };
    f.render_widget(
        Paragraph::new(link).wrap(Wrap { trim: true }),
        parts[3 + shown],
    );
    let last = parts[4 + shown];
    let keep = last.height as usize;
    let lines: Vec<Line> = v
        .notices
        .iter()
        .skip(v.notices.len().saturating_sub(keep))
        .map(|t| Line::from(t.as_str()))
        .collect();
    f.render_widget(
        Paragraph::new(lines).style(Style::default().fg(Color::Gray)),
        last,
    );
}

/// Messages a monitor client may fall behind by before it loses some.
const CLIENT_QUEUE: usize = 4096;
/// The shortest spacing of the samples sent to monitors, ns (50 a second).
const MONITOR_SAMPLE_NS: i64 = 20_000_000;

struct Client {
    tx: std::sync::mpsc::SyncSender<std::sync::Arc<str>>,
    /// Messages it lost since the last one it got.
    dropped: u64,
}

/// `run --monitor HOST:PORT`: the dashboard's messages as JSON lines to every TCP client (see
/// the module doc). An output; the listener and each client's writer are threads of their own.
pub struct MonitorServer {
    clients: Arc<Mutex<Vec<Client>>>,
    /// What a client that connects late gets first: the estimator, the board.
    latched: Arc<Mutex<Vec<Arc<str>>>>,
    last_sample_ns: i64,
    addr: std::net::SocketAddr,
}

impl MonitorServer {
    /// Listens on `addr` (port 0: any free port; [`MonitorServer::local_addr`] tells which).
    pub fn bind(addr: &str, estimator: &str) -> std::io::Result<MonitorServer> {
        let listener = std::net::TcpListener::bind(addr)?;
        let addr = listener.local_addr()?;
        let clients: Arc<Mutex<Vec<Client>>> = Arc::default();
        let first = line(&DashMsg::Estimator {
            name: estimator.to_string(),
        });
        let latched = Arc::new(Mutex::new(vec![first]));
        let (c, l) = (clients.clone(), latched.clone());
        std::thread::spawn(move || {
            for stream in listener.incoming().flatten() {
                let (tx, rx) = std::sync::mpsc::sync_channel::<Arc<str>>(CLIENT_QUEUE);
                let mut clients = c.lock().unwrap_or_else(|p| p.into_inner());
                for m in l.lock().unwrap_or_else(|p| p.into_inner()).iter() {
                    let _ = tx.try_send(m.clone());
                }
                clients.push(Client { tx, dropped: 0 });
                drop(clients);
                std::thread::spawn(move || {
                    use std::io::Write;
                    let mut w = std::io::BufWriter::new(stream);
                    while let Ok(m) = rx.recv() {
                        let more = w.write_all(m.as_bytes()).is_ok();
                        // Flush when the queue is empty: a batch per write, no waiting.
                        let flushed = rx.try_iter().all(|m| w.write_all(m.as_bytes()).is_ok())
                            && w.flush().is_ok();
                        if !(more && flushed) {
                            break;
                        }
                    }
                });
            }
        });
        Ok(MonitorServer {
            clients,
            latched,
            last_sample_ns: i64::MIN,
            addr,
        })
    }

    /// The address it listens on.
    pub fn local_addr(&self) -> std::net::SocketAddr {
        self.addr
    }
}

/// A message as one JSON line.
fn line(m: &DashMsg) -> Arc<str> {
    let mut s = serde_json::to_string(m).unwrap_or_default();
    s.push('\n');
    s.into()
}

impl Output for MonitorServer {
    fn event(&mut self, ev: &Event<'_>) -> std::io::Result<()> {
        for m in dash_msgs(ev) {
            if let DashMsg::Sample { host_time_ns, .. } = m {
                if host_time_ns.saturating_sub(self.last_sample_ns) < MONITOR_SAMPLE_NS {
                    continue;
                }
                self.last_sample_ns = host_time_ns;
            }
            let l = line(&m);
            if matches!(m, DashMsg::Board { .. }) {
                let mut latched = self.latched.lock().unwrap_or_else(|p| p.into_inner());
                latched.truncate(1);
                latched.push(l.clone());
            }
            let mut clients = self.clients.lock().unwrap_or_else(|p| p.into_inner());
            clients.retain_mut(|c| {
                use std::sync::mpsc::TrySendError;
                if c.dropped > 0 {
                    let told = line(&DashMsg::Notice {
                        text: format!(
                            "monitor: {} messages lost (this client fell behind)",
                            c.dropped
                        ),
                    });
                    match c.tx.try_send(told) {
                        Ok(()) => c.dropped = 0,
                        Err(TrySendError::Full(_)) => {
                            c.dropped += 1;
                            return true;
                        }
                        Err(TrySendError::Disconnected(_)) => return false,
                    }
                }
                match c.tx.try_send(l.clone()) {
                    Ok(()) => true,
                    Err(TrySendError::Full(_)) => {
                        c.dropped += 1;
                        true
                    }
                    Err(TrySendError::Disconnected(_)) => false,
                }
            });
        }
        Ok(())
    }
}

/// `gyrobridge monitor HOST:PORT`: the dashboard of a bridge running with `--monitor`,
/// drawn from its messages; `q` ends the monitor only. When stdout is not a terminal it
/// prints the link line as it comes instead. Returns when `q` is pressed or, without a
/// terminal, when the bridge closes the connection.
pub fn monitor(addr: &str) -> std::io::Result<()> {
    use std::io::{BufRead, IsTerminal};
    let stream = std::net::TcpStream::connect(addr)?;
    let reader = std::io::BufReader::new(stream);
    if !std::io::stdout().is_terminal() {
        for l in reader.lines() {
            if let Ok(DashMsg::Stats(s)) = serde_json::from_str::<DashMsg>(&l?) {
                println!("{}", s.text());
            }
        }
        return Ok(());
    }
    let view = Arc::new(Mutex::new(View::default()));
    let done = Arc::new(AtomicBool::new(false));
    let v = view.clone();
    let from = addr.to_string();
    std::thread::spawn(move || {
        let mut bad = 0u64;
        for l in reader.lines() {
            let Ok(l) = l else { break };
            match serde_json::from_str::<DashMsg>(&l) {
                Ok(m) => v.lock().unwrap_or_else(|p| p.into_inner()).apply(&m),
                Err(_) => bad += 1,
            }
        }
        let mut v = v.lock().unwrap_or_else(|p| p.into_inner());
        if bad > 0 {
            v.notice(format!(
                "monitor: {bad} lines from {from} were not dashboard messages"
            ));
        }
        v.notice(format!(
            "monitor: {from} closed the connection (the run ended); q quits"
        ));
    });
    let d = done.clone();
    draw_loop(&view, &done, &move || d.store(true, Ordering::Relaxed))
}
