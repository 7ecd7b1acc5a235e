//! The command line: one file per subcommand. `anyhow` lives only here and in `main`.

pub mod allan;
pub mod calibrate;
pub mod collect;
pub mod config;
pub mod demo;
pub mod eval;
pub mod files;
mod playback;
pub mod ports;
pub mod replay;
pub mod run;
pub mod sim;
pub mod svg;
pub mod values;

use clap::{Parser, Subcommand};

/// `clap::ValueEnum` for a library enum (clap stays in the CLI): each variant with its
/// command-line name and help.
macro_rules! value_enum {
    ($ty:ty { $($v:ident => $name:literal: $help:literal),* $(,)? }) => {
        impl clap::ValueEnum for $ty {
            fn value_variants<'a>() -> &'a [Self] {
                &[$(<$ty>::$v),*]
            }
            fn to_possible_value(&self) -> Option<clap::builder::PossibleValue> {
                Some(match self {
                    $(<$ty>::$v => clap::builder::PossibleValue::new($name).help($help)),*
                })
            }
        }
    };
}

value_enum!(crate::sim::Preset {
    Ideal => "ideal": "no noise at all (quantisation only)",
    Mpu6000 => "mpu6000": "InvenSense MPU-6000: ARW 0.30 deg/sqrt(h), BI 4.6 deg/h, RRW 10 deg/h/sqrt(h) assumed",
    Stim300 => "stim300": "Sensonor STIM300: ARW 0.15 deg/sqrt(h), BI 0.5 deg/h, RRW 0.3 assumed",
    Adis16448 => "adis16448": "ADIS16448: ARW 0.81 deg/sqrt(h), BI 14.5 deg/h, RRW 5 assumed",
    Low => "low": "gnss-ins-sim low grade: ARW 0.75 deg/sqrt(h), BI 10 deg/h",
    Mid => "mid": "gnss-ins-sim mid grade: ARW 0.25 deg/sqrt(h), BI 3.5 deg/h",
    High => "high": "gnss-ins-sim high grade: ARW 0.002 deg/sqrt(h), BI 0.1 deg/h",
    Array => "array": "single gyros of array papers: ARW 6 deg/sqrt(h), BI 60 deg/h, RRW 60 assumed",
    Paper => "paper": "the paper's gyros: 22.1 deg/h per-sample standard deviation",
});

value_enum!(crate::noise::analyse::Taus {
    Dense => "dense": "every distinct size on a grid of 20 per decade (what the fit uses)",
    Octave => "octave": "1, 2, 4, ...",
    All => "all": "every cluster size 1 ..= n / 2 (O(n^2); no modified or total deviation)",
});

value_enum!(crate::transport::uart::Parity {
    None => "none": "no parity bit (8N1)",
    Odd => "odd": "odd parity",
    Even => "even": "even parity",
});

value_enum!(crate::transport::uart::Flow {
    None => "none": "no flow control",
    Software => "software": "XON/XOFF",
    Hardware => "hardware": "RTS/CTS",
});

value_enum!(crate::sink::Format {
    Jsonl => "jsonl": "one JSON object per line",
    Csv => "csv": "comma-separated values with a header line",
});
use tokio::sync::watch;

/// `println!` for the commands' stdout that never panics: a write error (a reader that
/// closed the pipe, `info S --json | head -1`) returns from the command as an error, which
/// `main` ends quietly for a broken pipe.
macro_rules! outln {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        if let Err(e) = writeln!(std::io::stdout(), $($t)*) {
            return Err(e.into());
        }
    }};
}
pub(crate) use outln;

/// `print!` as [`outln`] does `println!`.
macro_rules! out {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        if let Err(e) = write!(std::io::stdout(), $($t)*) {
            return Err(e.into());
        }
    }};
}
pub(crate) use out;

/// The exit codes, as `--help` shows them.
pub const EXIT_CODES: &str = "Exit codes:
  0  success
  1  failure, told in one line on stderr (the link lost for good, the board refused or never
     answered start or stop, no board info, a damaged session, a file that cannot be read)
  2  bad usage (an unknown option, a value out of range)
  3  run --max-loss: more of the board's samples were lost than allowed (the run completed)";

/// A command's failure with an exit code of its own (see [`EXIT_CODES`]); any other error
/// exits 1.
#[derive(Debug)]
pub struct Exit {
    /// The process exit code.
    pub code: u8,
    /// The line for stderr.
    pub message: String,
}

impl std::fmt::Display for Exit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for Exit {}

/// Exit code of `run --max-loss` exceeded.
pub const EXIT_LOSS: u8 = 3;

/// gyrobridge: hardware-in-the-loop acquisition bridge for MEMS gyro arrays.
#[derive(Parser, Debug)]
#[command(name = "gyrobridge", version, about, after_help = EXIT_CODES)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Cmd,
}

/// Subcommands.
#[derive(Subcommand, Debug)]
pub enum Cmd {
    /// The main job on its embedded default: a simulated board on a real pseudo-tty, the
    /// bridge on it, a live line and a summary against the simulated truth.
    Demo(demo::DemoArgs),
    /// Serve a simulated board (prints the device path on stdout).
    #[command(subcommand)]
    Sim(sim::SimCmd),
    /// Bridge a board: read, calibrate, timestamp and stream its samples.
    Run(Box<run::RunArgs>),
    /// Allan deviation, IEEE 952 noise parameters and correlations of a rate record.
    Allan(allan::AllanArgs),
    /// Scale factor, null voltage and nonlinearity from a rate-table session (board.toml values).
    Calibrate(calibrate::CalibrateArgs),
    /// The paper's experiments and every estimator against the simulated truth.
    Eval(eval::EvalArgs),
    /// Play a recorded session through the pipeline again (same or another estimator).
    Replay(replay::ReplayArgs),
    /// What a session holds: duration, counts, board, configuration.
    Info(replay::InfoArgs),
    /// A session as CSV (a row per sample) or, for CAN sessions, a candump log.
    Export(replay::ExportArgs),
    /// Record every bench on an MQTT broker (`run --mqtt --mqtt-raw`): one session per
    /// bench and run, and a live table of benches.
    Collect(collect::CollectArgs),
    /// List serial ports.
    Ports,
    /// The terminal dashboard of a bridge running elsewhere with `run --monitor`: attach,
    /// look, `q` to leave (the bridge and its recording go on).
    Monitor {
        /// The bridge's `--monitor` address.
        #[arg(default_value = "127.0.0.1:8766")]
        addr: String,
    },
    /// Print a shell completion script (bash, zsh, fish, powershell, elvish) on stdout:
    /// `gyrobridge completions bash > /etc/bash_completion.d/gyrobridge`.
    Completions {
        /// The shell.
        shell: clap_complete::Shell,
    },
    /// Print a manual page (roff) on stdout: `gyrobridge man > gyrobridge.1`, and one per
    /// subcommand: `gyrobridge man run > gyrobridge-run.1`.
    Man {
        /// The subcommand whose page to print (default: the overview).
        subcommand: Option<String>,
    },
}

/// The parsed command line: `run`'s configuration file and environment variables merged in
/// (see [`config`]); clap's own errors, `--help` and `--version` end the process as usual.
pub fn parse_args() -> anyhow::Result<Cli> {
    use clap::FromArgMatches as _;
    let (argv, from) = config::expand(std::env::args_os().collect())?;
    let matches = match config::command().try_get_matches_from(argv) {
        Ok(m) => m,
        Err(e) => {
            if let Some(p) = &from.path {
                eprintln!(
                    "gyrobridge: with the run options of {}: {}",
                    p.display(),
                    from.keys.join(", ")
                );
            }
            e.exit()
        }
    };
    let cli = Cli::from_arg_matches(&matches).map_err(|e| anyhow::anyhow!("{e}"))?;
    if let (Some(p), Cmd::Run(r)) = (&from.path, &cli.command)
        && !r.quiet
    {
        let over = if from.overridden.is_empty() {
            String::new()
        } else {
            format!(
                " (given on the command line or in the environment instead: {})",
                from.overridden.join(", ")
            )
        };
        eprintln!(
            "gyrobridge run: options from {}: {}{over}",
            p.display(),
            from.keys.join(", ")
        );
    }
    Ok(cli)
}

/// Runs the parsed command.
pub async fn dispatch(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Cmd::Completions { shell } => {
            let mut cmd = config::command();
            clap_complete::generate(shell, &mut cmd, "gyrobridge", &mut std::io::stdout());
            Ok(())
        }
        Cmd::Man { subcommand } => {
            let top = config::command();
            let page = match subcommand {
                None => top,
                Some(name) => {
                    let sub =
                        anyhow::Context::with_context(top.find_subcommand(&name).cloned(), || {
                            format!(
                                "no subcommand {name:?} (one of: {})",
                                top.get_subcommands()
                                    .map(|c| c.get_name().to_string())
                                    .collect::<Vec<_>>()
                                    .join(", ")
                            )
                        })?;
                    let title = format!("gyrobridge-{name}");
                    sub.name(title.clone()).bin_name(title)
                }
            };
            let mut out = Vec::new();
            clap_mangen::Man::new(page).render(&mut out)?;
            std::io::Write::write_all(&mut std::io::stdout(), &out)?;
            Ok(())
        }
        Cmd::Demo(a) => demo::main(a).await,
        Cmd::Sim(c) => sim::main(c).await,
        Cmd::Run(a) => run::main(*a).await,
        Cmd::Allan(a) => allan::main(a),
        Cmd::Calibrate(a) => calibrate::main(a),
        Cmd::Eval(a) => eval::main(a).await,
        Cmd::Replay(a) => replay::replay(a).await,
        Cmd::Info(a) => replay::info(a),
        Cmd::Export(a) => replay::export(a),
        Cmd::Ports => ports::main(),
        Cmd::Collect(a) => collect::main(a).await,
        Cmd::Monitor { addr } => {
            crate::sink::tui::monitor(&addr).map_err(|e| anyhow::anyhow!("monitor {addr}: {e}"))
        }
    }
}

/// A shutdown flag that turns true on Ctrl-C or SIGTERM.
pub fn shutdown_on_signals() -> watch::Receiver<bool> {
    shutdown_channel().1
}

/// As [`shutdown_on_signals`], with the sender too, for anything else that may end the run
/// the same way (the dashboard's `q`): send `true`.
pub fn shutdown_channel() -> (std::sync::Arc<watch::Sender<bool>>, watch::Receiver<bool>) {
    let (tx, rx) = watch::channel(false);
    let tx = std::sync::Arc::new(tx);
    let signals = tx.clone();
    tokio::spawn(async move {
        #[cfg(unix)]
        let mut term =
            tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).ok();
        // No SIGTERM elsewhere: Ctrl-C (Ctrl-Break, a console close) only.
        #[cfg(not(unix))]
        let mut term: Option<tokio::sync::mpsc::Receiver<()>> = None;
        tokio::select! {
            _ = tokio::signal::ctrl_c() => {}
            _ = async { match term.as_mut() { Some(t) => { t.recv().await; } None => std::future::pending().await } } => {}
        }
        let _ = signals.send(true);
        // Keep the sender alive so receivers do not see a closed channel.
        std::future::pending::<()>().await;
    });
    (tx, rx)
}

/// One-line live statistics.
pub fn stats_line(s: &crate::pipeline::RunStats) -> String {
    let l = &s.link;
    format!(
        "[{:6.1} s] {:7.1} Hz | samples {} | crc {} | gaps {} (lost {}) | resyncs {} | dup {}",
        s.elapsed_s,
        s.rate_hz,
        s.samples,
        l.crc_errors,
        l.seq_gaps,
        l.frames_lost,
        l.resyncs,
        l.duplicates
    )
}

/// The sample output of `run` and `replay`: `format` text into `output`, or stdout. A live
/// run writes stdout from a thread of its own ([`crate::sink::Detached`]): a reader that
/// stops cannot hold up the run, and what it does not take is dropped and counted. Offline
/// (`replay`), stdout is written in place: a slow reader slows the replay, nothing is lost.
pub fn text_sink(
    output: Option<&std::path::Path>,
    format: crate::sink::Format,
    raw: bool,
    live: bool,
) -> anyhow::Result<Box<dyn crate::pipeline::Output>> {
    use crate::sink::TextSink;
    use anyhow::Context;
    let buffered = |w: Box<dyn std::io::Write>| std::io::BufWriter::with_capacity(1 << 16, w);
    Ok(match output {
        Some(p) => {
            let f = std::fs::File::create(p)
                .with_context(|| format!("cannot create {}", p.display()))?;
            Box::new(TextSink::new(buffered(Box::new(f)), format, raw))
        }
        None if live => Box::new(TextSink::new(
            crate::sink::Detached::new(std::io::stdout()),
            format,
            raw,
        )),
        None => Box::new(TextSink::new(
            buffered(Box::new(std::io::stdout().lock())),
            format,
            raw,
        )),
    })
}

/// The terminal's view of a run, an output like any other: notices on stderr (except
/// per-frame decode errors, which are counted), and the statistics once a second (one
/// updating line on a terminal, a line a second otherwise; none when `quiet`).
pub struct StatusLine {
    quiet: bool,
    tty: bool,
    drawn: bool,
}

impl StatusLine {
    /// A status line on stderr.
    pub fn new(quiet: bool) -> StatusLine {
        use std::io::IsTerminal;
        StatusLine {
            quiet,
            tty: std::io::stderr().is_terminal(),
            drawn: false,
        }
    }
}

impl crate::pipeline::Output for StatusLine {
    fn event(&mut self, ev: &crate::pipeline::Event<'_>) -> std::io::Result<()> {
        use crate::pipeline::{Event, Notice};
        match ev {
            Event::Notice {
                notice: Notice::Decode(_) | Notice::Board,
                ..
            } => {}
            Event::Notice { .. } | Event::LinkLost { .. } | Event::LinkUp { .. } => {
                if let Some(t) = ev.log_text() {
                    eprintln!("gyrobridge: {t}");
                }
            }
            Event::Stats {
                stats, last: false, ..
            } if !self.quiet => {
                if self.tty {
                    eprint!("\r{}", stats_line(stats));
                    self.drawn = true;
                } else {
                    eprintln!("{}", stats_line(stats));
                }
            }
            _ => {}
        }
        Ok(())
    }

    fn finish(&mut self) -> std::io::Result<()> {
        if self.drawn {
            eprintln!();
        }
        Ok(())
    }
}

/// Runs the pipeline on `link` with `out` and the terminal's [`StatusLine`] (statistics,
/// notices), stopping on Ctrl-C / SIGTERM.
pub async fn run_live<L>(
    link: L,
    opts: crate::pipeline::RunOptions,
    out: &mut dyn crate::pipeline::Output,
    quiet: bool,
) -> crate::pipeline::RunStats
where
    L: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin,
{
    let mut fan = crate::pipeline::Fanout::new();
    fan.add(out).add(StatusLine::new(quiet));
    crate::pipeline::Run::new(&opts, &mut fan)
        .live(link, None, shutdown_on_signals())
        .await
}
