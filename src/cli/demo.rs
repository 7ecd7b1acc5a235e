//! `gyrobridge demo`: the simulator on a real pty in-process, the bridge on its path.
#![cfg_attr(not(target_os = "linux"), allow(unused_imports, dead_code))]

use super::sim::BoardArgs;
use crate::pipeline::{Event, Output, RunOptions};
use crate::sim::SimBoard;
#[cfg(target_os = "linux")]
use crate::sim::serve::{ServeOptions, serve_pty};
#[cfg(target_os = "linux")]
use crate::transport::{pty::Pty, uart};
use anyhow::Context;
use clap::Args;

/// `demo` arguments.
#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Length of the run, s.
    #[arg(long, default_value_t = 10.0, value_parser = super::values::seconds)]
    pub seconds: f64,
    /// The simulated board (default profile: a constant 10 deg/s).
    #[command(flatten)]
    pub board: BoardArgs,
    /// Print the summary as one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Bridge the reference firmware (firmware/) in QEMU's lm3s6965evb instead of the
    /// simulator: the firmware's ELF, built with `(cd firmware && cargo build --release)`.
    /// Needs qemu-system-arm.
    #[arg(long, value_name = "ELF", num_args = 0..=1,
          default_missing_value = FIRMWARE_ELF)]
    pub board_firmware: Option<std::path::PathBuf>,
}

/// Where `cargo build --release` in firmware/ puts the reference firmware.
pub const FIRMWARE_ELF: &str = "firmware/target/thumbv7m-none-eabi/release/gyrobridge-firmware";

/// Result frames back to the emulated board, Hz: QEMU's UART model takes one received byte
/// per pass of QEMU's own loop (about 12 kB/s measured here), under the 48 kB/s of a result
/// for every sample at 1 kHz.
pub const FIRMWARE_RESULTS_HZ: f64 = 100.0;

/// QEMU running the firmware: killed when dropped.
#[cfg(target_os = "linux")]
pub struct Qemu(std::process::Child);

#[cfg(target_os = "linux")]
impl Drop for Qemu {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Boots `elf` in `qemu-system-arm -M lm3s6965evb` with its UART0 on a pty; that pty.
#[cfg(target_os = "linux")]
pub fn boot_firmware(elf: &std::path::Path) -> anyhow::Result<(Qemu, std::path::PathBuf)> {
    use std::io::BufRead;
    if !elf.is_file() {
        anyhow::bail!(
            "{}: no firmware there; build it with `(cd firmware && cargo build --release)` \
             (needs `rustup target add thumbv7m-none-eabi`)",
            elf.display()
        );
    }
    let mut child = std::process::Command::new("qemu-system-arm")
        .args([
            "-M",
            "lm3s6965evb",
            "-nographic",
            "-monitor",
            "none",
            "-serial",
            "pty",
        ])
        .arg("-kernel")
        .arg(elf)
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .context("cannot start qemu-system-arm (Debian: apt-get install qemu-system-arm)")?;
    let (tx, rx) = std::sync::mpsc::channel();
    let out: [Box<dyn std::io::Read + Send>; 2] = [
        Box::new(child.stdout.take().context("qemu stdout")?),
        Box::new(child.stderr.take().context("qemu stderr")?),
    ];
    for r in out {
        let tx = tx.clone();
        std::thread::spawn(move || {
            // "char device redirected to /dev/pts/N (label serial0)"
            for line in std::io::BufReader::new(r).lines().map_while(Result::ok) {
                if let Some(at) = line.find("/dev/pts/") {
                    let pty: String = line[at..]
                        .chars()
                        .take_while(|c| !c.is_whitespace())
                        .collect();
                    let _ = tx.send(pty);
                }
            }
        });
    }
    let qemu = Qemu(child);
    let pty = rx
        .recv_timeout(std::time::Duration::from_secs(20))
        .context("qemu-system-arm reported no pseudo-terminal in 20 s")?;
    Ok((qemu, pty.into()))
}

/// The demo against the reference firmware in QEMU.
#[cfg(target_os = "linux")]
async fn firmware_demo(a: &DemoArgs, elf: &std::path::Path) -> anyhow::Result<()> {
    let (_qemu, path) = boot_firmware(elf)?;
    eprintln!(
        "gyrobridge demo: the reference firmware ({}) in QEMU lm3s6965evb, UART0 on {}; \
         bridging for {} s, results back at {FIRMWARE_RESULTS_HZ} Hz",
        elf.display(),
        path.display(),
        a.seconds
    );
    let (link, _) = uart::open(&uart::UartSpec {
        path: path.clone(),
        baud: uart::DEFAULT_BAUD,
        line: uart::LineOptions::default(),
    })?;
    let mut sink = Moments::default();
    // `run`'s default estimator, as `run` with no estimator flags has it.
    let est = {
        use clap::{Args, FromArgMatches};
        let cmd = super::run::EstimatorArgs::augment_args(clap::Command::new("demo"));
        super::run::EstimatorArgs::from_arg_matches(&cmd.get_matches_from(["demo"]))?
    };
    let (estimator, _) = est.config(1000.0)?;
    let opts = RunOptions {
        seconds: Some(a.seconds),
        estimator,
        send_results_hz: Some(FIRMWARE_RESULTS_HZ),
        ..RunOptions::default()
    };
    let stats = super::run_live(link, opts, &mut sink, false).await;
    if a.json {
        super::outln!("{}", serde_json::to_string_pretty(&stats)?);
    } else {
        let n = sink.n.max(1) as f64;
        super::outln!(
            "\ngyrobridge demo: {} samples from the firmware's {} gyros in {:.1} s ({:.1} Hz)",
            stats.samples,
            sink.mean.len(),
            stats.elapsed_s,
            stats.rate_hz
        );
        for (i, m) in sink.mean.iter().enumerate() {
            super::outln!(
                "{:<8} mean {:>10.5} deg/s, spread {:>9.5} deg/s",
                sink.names.get(i).cloned().unwrap_or(format!("g{i}")),
                m,
                (sink.m2[i] / (n - 1.0).max(1.0)).sqrt()
            );
        }
        let l = &stats.link;
        super::outln!(
            "link: {} frames, {} bytes, {} CRC errors, {} gaps ({} frames lost), {} results sent \
             ({} dropped); clock drift {:+.1} ppm",
            l.frames,
            l.bytes,
            l.crc_errors,
            l.seq_gaps,
            l.frames_lost,
            stats.results_sent,
            stats.results_dropped,
            stats.clock_drift_ppm
        );
    }
    if let Some(e) = stats.error {
        anyhow::bail!("{}: {e}", path.display());
    }
    Ok(())
}

/// Per-channel running mean and variance (Welford), deg/s.
#[derive(Default)]
struct Moments {
    names: Vec<String>,
    n: u64,
    mean: Vec<f64>,
    m2: Vec<f64>,
}

impl Output for Moments {
    fn event(&mut self, ev: &Event<'_>) -> std::io::Result<()> {
        match ev {
            Event::Board(b) => self.names = b.channels.iter().map(|c| c.name.clone()).collect(),
            Event::Sample(s) => {
                if self.mean.len() != s.rates_dps.len() {
                    self.mean = vec![0.0; s.rates_dps.len()];
                    self.m2 = vec![0.0; s.rates_dps.len()];
                }
                self.n += 1;
                for (i, &x) in s.rates_dps.iter().enumerate() {
                    let d = x - self.mean[i];
                    self.mean[i] += d / self.n as f64;
                    self.m2[i] += d * (x - self.mean[i]);
                }
            }
            _ => {}
        }
        Ok(())
    }
}

/// Runs the demo.
#[cfg(not(target_os = "linux"))]
pub async fn main(_a: DemoArgs) -> anyhow::Result<()> {
    anyhow::bail!("the demo serves a simulated board on a pseudo-terminal, which needs Linux")
}

/// Runs the demo.
#[cfg(target_os = "linux")]
pub async fn main(mut a: DemoArgs) -> anyhow::Result<()> {
    if let Some(elf) = a.board_firmware.clone() {
        return firmware_demo(&a, &elf).await;
    }
    if a.board.profile == crate::sim::Profile::Static(0.0) {
        a.board.profile = crate::sim::Profile::Static(10.0);
    }
    let cfg = a.board.config()?;
    let model_sigma: Vec<f64> = cfg
        .noise
        .gyros
        .iter()
        .map(|g| g.arw_dpsh / 60.0 * f64::from(cfg.rate_hz).sqrt())
        .collect();
    let board = SimBoard::new(cfg).map_err(anyhow::Error::msg)?;
    let pty = Pty::open().context("cannot open a pseudo-tty")?;
    let path = pty.path().to_path_buf();
    let (stop_sim, sim_shutdown) = tokio::sync::watch::channel(false);
    let sim =
        tokio::spawn(
            async move { serve_pty(board, &pty, ServeOptions::default(), sim_shutdown).await },
        );
    eprintln!(
        "gyrobridge demo: simulated board ({} gyros, {} Hz, preset {}, profile {}) on {}; bridging for {} s",
        a.board.gyros,
        a.board.rate,
        clap::ValueEnum::to_possible_value(&a.board.preset)
            .map_or_else(String::new, |v| v.get_name().to_string()),
        a.board.profile,
        path.display(),
        a.seconds
    );
    let (link, _) = uart::open(&uart::UartSpec {
        path: path.clone(),
        baud: uart::DEFAULT_BAUD,
        line: uart::LineOptions::default(),
    })?;
    let mut sink = Moments::default();
    let opts = RunOptions {
        seconds: Some(a.seconds),
        ..RunOptions::default()
    };
    let stats = super::run_live(link, opts, &mut sink, false).await;
    let _ = stop_sim.send(true);
    let board = sim.await??;
    let truth = board.truth().mean_dps();
    let sim_stats = board.stats();
    let n = sink.n.max(1) as f64;
    let rows: Vec<serde_json::Value> = (0..sink.mean.len())
        .map(|i| {
            let spread = (sink.m2[i] / (n - 1.0).max(1.0)).sqrt();
            let std_err = spread / n.sqrt();
            let error = sink.mean[i] - truth[i];
            serde_json::json!({
                "name": sink.names.get(i).cloned().unwrap_or(format!("g{i}")),
                "mean_dps": sink.mean[i],
                "true_mean_dps": truth[i],
                "error_dps": error,
                "std_err_dps": std_err,
                "spread_dps": spread,
                "model_spread_dps": model_sigma[i],
                "within_4_std_err": error.abs() <= 4.0 * std_err + 1e-9,
            })
        })
        .collect();
    let all_ok = rows.iter().all(|r| r["within_4_std_err"] == true);
    if a.json {
        let v = serde_json::json!({
            "seconds": a.seconds,
            "channels": rows,
            "link": stats,
            "sim": sim_stats,
            "all_within_4_std_err": all_ok,
        });
        super::outln!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        super::outln!(
            "\ngyrobridge demo: {} samples from {} gyros in {:.1} s ({:.1} Hz)",
            stats.samples,
            a.board.gyros,
            stats.elapsed_s,
            stats.rate_hz
        );
        super::outln!(
            "\n{:<8} {:>12} {:>12} {:>11} {:>11} {:>11} {:>11}",
            "gyro",
            "mean_dps",
            "truth_dps",
            "error_dps",
            "std_err",
            "spread_dps",
            "model_dps"
        );
        for r in &rows {
            super::outln!(
                "{:<8} {:>12.6} {:>12.6} {:>11.6} {:>11.6} {:>11.5} {:>11.5}",
                r["name"].as_str().unwrap_or(""),
                r["mean_dps"].as_f64().unwrap_or(f64::NAN),
                r["true_mean_dps"].as_f64().unwrap_or(f64::NAN),
                r["error_dps"].as_f64().unwrap_or(f64::NAN),
                r["std_err_dps"].as_f64().unwrap_or(f64::NAN),
                r["spread_dps"].as_f64().unwrap_or(f64::NAN),
                r["model_spread_dps"].as_f64().unwrap_or(f64::NAN),
            );
        }
        let l = &stats.link;
        super::outln!(
            "\nlink: {} frames of {} sent, {} bytes, {} CRC errors, {} gaps ({} frames lost), {} resyncs, {} duplicates",
            l.frames,
            sim_stats.frames_sent,
            l.bytes,
            l.crc_errors,
            l.seq_gaps,
            l.frames_lost,
            l.resyncs,
            l.duplicates
        );
        super::outln!(
            "clock: board drift {:+.2} ppm against the host",
            stats.clock_drift_ppm
        );
        super::outln!(
            "truth: {}",
            if all_ok {
                "every channel's mean is within 4 standard errors of the simulated truth"
            } else {
                "SOME CHANNEL'S MEAN IS OFF THE SIMULATED TRUTH by more than 4 standard errors"
            }
        );
    }
    if let Some(e) = stats.error {
        anyhow::bail!("{}: {e}", path.display());
    }
    Ok(())
}
