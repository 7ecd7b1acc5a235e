//! The terminal dashboard of a live run (`run --tui`, ratatui): one row per gyro (rate, drift
//! estimate, its sigma, health: healthy, or isolated and by which test), the fused rate with
//! its sigma, a sparkline of the last 10 s of each, the link line (sample rate, CRC errors,
//! gaps and frames lost, resyncs, duplicates, reconnects) and the last notices.
//!
//! An [`Output`] like any other, and it never draws in the run loop: `event` only updates the
//! view under a lock; a thread of its own draws it ten times a second and reads the keys. `q`
//! (or Ctrl-C, which the terminal's raw mode turns into a key) asks the run to stop exactly as
//! a signal does, so the board is stopped, the link drained and a recording finished.
//! [`Output::finish`] (the run ended) stops the thread and gives the terminal back.

use crate::pipeline::{Event, Notice, Output, RunStats};
use ratatui::crossterm::event::{self as term, KeyCode, KeyEventKind, KeyModifiers};
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Style};
use ratatui::text::Line;
use ratatui::widgets::{Paragraph, Sparkline, Wrap};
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
    why: Vec<Option<&'static str>>,
    /// Rate history of each gyro and of the fused rate, deg/s, one point per 100 ms.
    history: Vec<VecDeque<f64>>,
    fused_history: VecDeque<f64>,
    last_point_ns: i64,
    stats: Option<RunStats>,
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
        let thread = std::thread::spawn(move || draw_loop(&v, &d, &stop));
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
        let mut v = self.view.lock().unwrap_or_else(|p| p.into_inner());
        match ev {
            Event::Board(b) => {
                v.serial = b.serial.clone();
                v.board_rate_hz = b.sample_rate_hz;
                v.names = b.channels.iter().map(|c| c.name.clone()).collect();
                v.sized(b.channels.len());
            }
            Event::Sample(s) => {
                v.sized(s.rates_dps.len());
                v.rates_dps.clone_from(&s.rates_dps);
                if let Some(e) = &s.estimate {
                    v.drift_dps.clone_from(&e.drift_dps);
                    v.drift_sigma_dps.clone_from(&e.drift_sigma_dps);
                    v.fused = Some((e.rate_dps, e.rate_sigma_dps));
                    v.isolated_mask = e.isolated_mask;
                }
                if s.host_time_ns - v.last_point_ns >= POINT_NS {
                    v.last_point_ns = s.host_time_ns;
                    let rates = s.rates_dps.clone();
                    for (h, r) in v.history.iter_mut().zip(rates) {
                        push(h, r);
                    }
                    if let Some((f, _)) = v.fused {
                        push(&mut v.fused_history, f);
                    }
                }
            }
            Event::Notice {
                notice: Notice::Isolation(e),
                ..
            } => {
                v.sized(e.gyro + 1);
                v.why[e.gyro] = e.isolated.then(|| e.test.name());
                if let Some(t) = ev.log_text() {
                    v.notice(t);
                }
            }
            Event::Notice {
                notice: Notice::Decode(_) | Notice::Board,
                ..
            } => {}
            Event::Notice { .. } | Event::LinkLost { .. } | Event::LinkUp { .. } => {
                if let Some(t) = ev.log_text() {
                    v.notice(t);
                }
            }
            Event::Stats { stats, .. } => v.stats = Some((*stats).clone()),
            _ => {}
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

/// Draws ten times a second until `done`; `q` or Ctrl-C sends `stop`.
fn draw_loop(
    view: &Mutex<View>,
    done: &AtomicBool,
    stop: &tokio::sync::watch::Sender<bool>,
) -> std::io::Result<()> {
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
                    let _ = stop.send(true);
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
        let health = match (isolated, v.why.get(i).copied().flatten()) {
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
        Some(s) => {
            let l = &s.link;
            format!(
                "link {:.1} Hz | samples {} | crc {} | gaps {} (lost {}) | resyncs {} | dup {} | reconnects {}",
                s.rate_hz,
                s.samples,
                l.crc_errors,
                l.seq_gaps,
                l.frames_lost,
                l.resyncs,
                l.duplicates,
                s.reconnects
            )
        }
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
