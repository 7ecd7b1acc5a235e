//! `gyrobridge run`: bridge a board over a serial line.

use crate::board::BoardFile;
use crate::estimate::EstimatorKind;
use crate::pipeline::RunOptions;
use crate::sink::Format;
use crate::transport::uart::{self, UartSpec};
use anyhow::Context;
use clap::Args;
use std::path::{Path, PathBuf};

/// `run` arguments.
#[derive(Args, Debug)]
#[command(group(clap::ArgGroup::new("link").required(true).args(["uart", "slcan", "can"])))]
pub struct RunArgs {
    /// Serial port and optional line speed in bit/s (default 921600); `usb:SERIAL` finds the
    /// port by its USB adapter's serial number (again at every reconnection, whatever
    /// /dev/ttyUSB* name it comes back under).
    #[arg(long, value_name = "PATH[@BAUD]")]
    pub uart: Option<UartSpec>,
    /// A SocketCAN interface (vcan0, can0, ...) with the board on its bus.
    #[arg(long, value_name = "IFACE")]
    pub can: Option<String>,
    /// An SLCAN (Lawicel) adapter on this serial port, with the board on its CAN bus
    /// (`usb:SERIAL` as for --uart).
    #[arg(long, value_name = "PATH[@BAUD]")]
    pub slcan: Option<UartSpec>,
    /// Serial line (--uart, --slcan): parity bit.
    #[arg(long, value_enum, default_value = "none")]
    pub parity: uart::Parity,
    /// Serial line: stop bits, 1 or 2.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u8).range(1..=2))]
    pub stop_bits: u8,
    /// Serial line: flow control.
    #[arg(long, value_enum, default_value = "none")]
    pub flow: uart::Flow,
    /// Serial line: set DTR on or off once open (many boards reset on DTR: `off` keeps
    /// them running); default: as the driver leaves it.
    #[arg(long, value_name = "on|off", value_parser = super::values::on_off)]
    pub dtr: Option<bool>,
    /// Serial line: set RTS on or off once open (not with --flow hardware).
    #[arg(long, value_name = "on|off", value_parser = super::values::on_off)]
    pub rts: Option<bool>,
    /// CAN bitrate, bit/s: 10000, 20000, 50000, 100000, 125000, 250000, 500000, 800000 or
    /// 1000000 (SLCAN S0 .. S8).
    #[arg(long, default_value_t = 500_000, value_name = "BIT_S")]
    pub can_bitrate: u32,
    /// Base CAN identifier of the board's frames (hex with 0x, or decimal).
    #[arg(long, default_value = "0x100", value_parser = parse_can_id)]
    pub can_base: u16,
    /// Write every CAN frame received and sent to FILE in candump -L format.
    #[arg(long, value_name = "FILE")]
    pub candump: Option<PathBuf>,
    /// Also stream every sample as JSON over UDP to HOST:PORT (PlotJuggler's UDP server, JSON
    /// parser, timestamp field `timestamp`).
    #[arg(long, value_name = "HOST:PORT", value_parser = super::values::host_port)]
    pub udp_json: Option<String>,
    /// Samples per UDP datagram: 1 (the default) sends one bare JSON object per datagram,
    /// what every PlotJuggler reads; more sends JSON arrays (PlotJuggler after its PR #1285,
    /// newer than the builds ROS Humble and Jazzy install).
    #[arg(long, default_value_t = 1, value_name = "N")]
    pub udp_batch: usize,
    /// Record the session to MCAP: FILE.mcap, or a directory for gyro-YYYY-MM-DD_HHMMSS.mcap.
    #[arg(long, value_name = "DIR|FILE.mcap")]
    pub record: Option<PathBuf>,
    /// Start a new session file once the current one reached this size, MB (1e6 bytes).
    #[arg(long, value_name = "MB", requires = "record", value_parser = super::values::positive)]
    pub rotate_mb: Option<f64>,
    /// Start a new session file after this many seconds.
    #[arg(long, value_name = "SECONDS", requires = "record", value_parser = super::values::seconds)]
    pub rotate_s: Option<f64>,
    /// Board description overriding what the board reports (scale factors, nulls, signs).
    #[arg(long, value_name = "FILE")]
    pub board: Option<PathBuf>,
    /// Stop after this many seconds of streaming.
    #[arg(long, value_parser = super::values::seconds)]
    pub seconds: Option<f64>,
    /// When the link is lost, reopen it for at most this long, s, then fail (exit 1).
    /// Default: reopen until --seconds is over or a signal comes, for ever without --seconds
    /// (a bench left running rides out an unplugged cable; a CI job should set this).
    #[arg(long, value_name = "SECONDS", value_parser = super::values::seconds)]
    pub give_up_after: Option<f64>,
    /// Fail (exit 3) when more than this share of the board's samples was lost (0 to 1:
    /// sequence numbers missing, over those seen); the run goes on to its end first.
    #[arg(long, value_name = "FRACTION", value_parser = super::values::fraction)]
    pub max_loss: Option<f64>,
    /// Output format.
    #[arg(long, value_enum, default_value_t = Format::Jsonl)]
    pub out: Format,
    /// Write samples here instead of stdout.
    #[arg(long, value_name = "FILE")]
    pub output: Option<PathBuf>,
    /// JSON lines to FILE, or to stdout with `-` (the same as `--out jsonl [--output FILE]`).
    #[arg(long, value_name = "FILE|-", conflicts_with_all = ["output", "out"])]
    pub jsonl: Option<PathBuf>,
    /// Add the raw ADC counts to every sample.
    #[arg(long)]
    pub raw: bool,
    /// Ask the board for this sample rate, Hz, before starting.
    #[arg(long, value_name = "HZ")]
    pub set_rate: Option<u32>,
    /// Print the final counters as one JSON object on stderr (the last line).
    #[arg(long)]
    pub json_stats: bool,
    /// No live statistics on stderr.
    #[arg(long)]
    pub quiet: bool,
    /// A terminal dashboard instead of the status line: every gyro's rate, drift, sigma and
    /// health with a sparkline of the last 10 s, the fused rate, the link line, the last
    /// notices; `q` quits (the run ends as on Ctrl-C, a recording finished). Samples go only
    /// to --output / --record then. When stdout is not a terminal: the plain status line.
    #[arg(long)]
    pub tui: bool,
    /// Serve the dashboard's view of this run on TCP at HOST:PORT (default 127.0.0.1:8766),
    /// for `gyrobridge monitor` to attach to while it runs (and records). Port 0: any free
    /// port; the address is told on stderr.
    #[arg(long, value_name = "HOST:PORT", num_args = 0..=1, default_missing_value = "127.0.0.1:8766")]
    pub monitor: Option<String>,
    /// Serve the run to the Foxglove app (or Lichtblick) over WebSocket at HOST:PORT
    /// (default 127.0.0.1:8765, the app's default): the session's topics, `/board`
    /// (latched), `/log` (foxglove.Log), the services start, stop, set_rate, zero_rate and
    /// reset_estimator (answered with the board's ack), the estimator's settings as
    /// read-only parameters. Port 0: any free port; the address is told on stderr.
    #[arg(long, value_name = "HOST:PORT", num_args = 0..=1, default_missing_value = crate::sink::foxglove::DEFAULT_ADDR)]
    pub foxglove: Option<String>,
    /// Publish the run to an MQTT 5 broker, `mqtt://HOST[:PORT]` or `mqtts://HOST[:PORT]`
    /// (TLS, with --mqtt-ca) (see the README's "A lab of
    /// benches"): topics under `gyrobridge/v1/<bench>/`; the run goes on while the broker is
    /// away (an outbox holds --mqtt-buffer-s of messages).
    #[arg(long, value_name = "URL")]
    pub mqtt: Option<String>,
    /// This bench's name on the broker (one topic level); default: the host name.
    #[arg(long, value_name = "NAME", requires = "mqtt")]
    pub bench: Option<String>,
    /// One message per batched topic (samples, estimate, results, raw) this often, ms.
    #[arg(long, value_name = "MS", default_value_t = 50, value_parser = clap::value_parser!(u64).range(1..=10_000))]
    pub mqtt_batch_ms: u64,
    /// What the outbox holds while the broker is unreachable, s of messages; older ones are
    /// dropped and counted (mqtt_dropped).
    #[arg(long, value_name = "S", default_value_t = 60.0, value_parser = super::values::non_negative)]
    pub mqtt_buffer_s: f64,
    /// Also publish the raw link reads (`raw`): what `collect` records, so its sessions
    /// replay exactly.
    #[arg(long, requires = "mqtt")]
    pub mqtt_raw: bool,
    /// User name for the broker; the password from GYROBRIDGE_MQTT_PASSWORD or
    /// --mqtt-password-file (never a flag value, which `ps` shows).
    #[arg(long, value_name = "USER", requires = "mqtt")]
    pub mqtt_user: Option<String>,
    /// A file whose first line is the broker password.
    #[arg(long, value_name = "FILE", requires = "mqtt_user")]
    pub mqtt_password_file: Option<PathBuf>,
    /// With an mqtts:// broker: the CA that signed its certificate (PEM).
    #[arg(long, value_name = "FILE", requires = "mqtt")]
    pub mqtt_ca: Option<PathBuf>,
    /// With an mqtts:// broker that asks for one: this client's certificate (PEM).
    #[arg(long, value_name = "FILE", requires = "mqtt_key")]
    pub mqtt_cert: Option<PathBuf>,
    /// The key of --mqtt-cert (PEM).
    #[arg(long, value_name = "FILE", requires = "mqtt_cert")]
    pub mqtt_key: Option<PathBuf>,
    /// Take commands from the broker: `gyrobridge/v1/<bench>/cmd/start`, `stop`, `rate`
    /// (`{"hz": 500}`), `zero-rate` (`{"seconds": 10}`) and `reset`, each answered on its MQTT 5
    /// response topic (else `.../cmd/<name>/ack`) with the board's ack.
    #[arg(long, requires = "mqtt")]
    pub mqtt_commands: bool,
    /// Read run options from this TOML file's `[run]` table (keys: the long option names);
    /// default ./gyrobridge.toml when it exists. The command line and GYROBRIDGE_*
    /// environment variables override it.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// The live array estimator.
    #[command(flatten)]
    pub estimator: EstimatorArgs,
}

/// Parses a base identifier: `0x100` or `256`, at most 0x7FF - 0x4F so the whole set fits
/// 11 bits.
pub fn parse_can_id(s: &str) -> Result<u16, String> {
    let v = match s.strip_prefix("0x").or_else(|| s.strip_prefix("0X")) {
        Some(h) => u16::from_str_radix(h, 16),
        None => s.parse::<u16>(),
    }
    .map_err(|e| format!("{s:?}: {e}"))?;
    let max = 0x7FF - crate::protocol::can::offset::END + 1;
    if v > max {
        return Err(format!(
            "{s:?}: base over {max:#x} (the frames would not fit 11 bits)"
        ));
    }
    Ok(v)
}

/// The live estimator on the command line: one of [`EstimatorKind`], or none.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum EstimatorArg {
    /// The plain mean of the gyros.
    Mean,
    /// The best linear unbiased combination of each sample.
    Blue,
    /// The paper's static array Kalman filter.
    PaperStatic,
    /// The paper's dynamic drift identifier.
    PaperDynamic,
    /// The statistically optimal joint filter.
    Optimal,
    /// The motion-adaptive joint filter (interacting multiple models from rest to manoeuvre).
    Adaptive,
    /// No estimator: calibrated samples only, no results back.
    None,
}

impl EstimatorArg {
    /// The estimator, `None` for `none`.
    pub fn kind(self) -> Option<EstimatorKind> {
        Some(match self {
            EstimatorArg::Mean => EstimatorKind::Mean,
            EstimatorArg::Blue => EstimatorKind::Blue,
            EstimatorArg::PaperStatic => EstimatorKind::PaperStatic,
            EstimatorArg::PaperDynamic => EstimatorKind::PaperDynamic,
            EstimatorArg::Optimal => EstimatorKind::Optimal,
            EstimatorArg::Adaptive => EstimatorKind::Adaptive,
            EstimatorArg::None => return None,
        })
    }
}

/// The live estimator and the noise model it assumes.
#[derive(clap::Args, Debug, Clone)]
pub struct EstimatorArgs {
    /// Array estimator (`none`: calibrated samples only, no results back).
    #[arg(long, value_enum, default_value_t = EstimatorArg::Adaptive)]
    pub estimator: EstimatorArg,
    /// Gyro grade whose noise the estimator assumes (see `sim --preset`), its bias
    /// instability as a Gauss-Markov state per gyro.
    #[arg(long, value_enum, default_value_t = crate::sim::Preset::Mpu6000)]
    pub noise_preset: crate::sim::Preset,
    /// Noise-model file (as `allan --model` writes it): overrides --noise-preset.
    #[arg(long, value_name = "FILE")]
    pub noise_model: Option<std::path::PathBuf>,
    /// The paper's filter correlation rho (eq 20) for paper-static and paper-dynamic.
    #[arg(long, default_value_t = 0.5, value_parser = super::values::correlation)]
    pub paper_rho: f64,
    /// White-jerk PSD of the motion model, (deg/s^3)^2/Hz: how fast the true rate may change
    /// (optimal, paper-dynamic; adaptive spans its own models, from rest to manoeuvre).
    #[arg(long, default_value_t = 1e4, value_parser = super::values::non_negative)]
    pub jerk_psd: f64,
    /// The board is at rest for this many seconds from the start: zero-rate updates
    /// calibrate the common-mode drift (optimal, adaptive).
    #[arg(long, value_name = "SECONDS", value_parser = super::values::time_s)]
    pub static_start: Option<f64>,
    /// Prior one-sigma of each gyro's turn-on drift, deg/s (optimal, adaptive).
    #[arg(long, default_value_t = 1.0, value_parser = super::values::non_negative)]
    pub drift_prior: f64,
    /// Result frames back to the board at most this often, Hz (0: never; default: every
    /// sample).
    #[arg(long, value_name = "HZ", value_parser = super::values::non_negative)]
    pub send_results: Option<f64>,
    /// Do not detect and isolate failing gyros (by default a gyro that disagrees with the
    /// others is left out of the fusion until it behaves again; see `estimate::isolate`).
    #[arg(long)]
    pub no_isolate: bool,
}

impl EstimatorArgs {
    /// The pipeline's estimator configuration (`None` for `--estimator none`) and the result
    /// rate.
    pub fn config(
        &self,
        rate_hz: f64,
    ) -> anyhow::Result<(Option<crate::pipeline::EstimatorConfig>, Option<f64>)> {
        let Some(kind) = self.estimator.kind() else {
            return Ok((None, Some(0.0)));
        };
        let g = self.noise_preset.noise(rate_hz);
        let model = self
            .noise_model
            .as_deref()
            .map(crate::noise::NoiseModel::load)
            .transpose()
            .map_err(anyhow::Error::msg)?;
        Ok((
            Some(crate::pipeline::EstimatorConfig {
                kind,
                model,
                // The preset's parameters (a turn-on bias is the simulator's, not a noise the
                // estimator models).
                default_gyro: crate::noise::GyroNoise {
                    turn_on_bias_dps: 0.0,
                    ..g
                },
                tuning: crate::estimate::Tuning {
                    paper_rho: self.paper_rho,
                    jerk_psd: self.jerk_psd,
                    static_until_s: self.static_start,
                    drift_prior_dps: self.drift_prior,
                },
                isolate: !self.no_isolate,
            }),
            self.send_results,
        ))
    }
}

/// Before any file is opened: no output over an input or over another output.
fn refuse_overwrites(a: &RunArgs) -> anyhow::Result<()> {
    let jsonl = a.jsonl.as_deref().filter(|j| j.as_os_str() != "-");
    let outputs = super::files::given(&[
        ("--output", a.output.as_deref()),
        ("--jsonl", jsonl),
        ("--record", a.record.as_deref()),
        ("--candump", a.candump.as_deref()),
    ]);
    let inputs = super::files::given(&[
        ("--board", a.board.as_deref()),
        ("--noise-model", a.estimator.noise_model.as_deref()),
    ]);
    super::files::distinct(&inputs, &outputs)
}

/// The session recorder of `--record PATH` (with its rotation).
/// The run's metadata, as a session file and the MQTT `session` topic hold it.
fn session_meta(a: &RunArgs, opts: &RunOptions) -> anyhow::Result<crate::session::SessionMeta> {
    Ok(crate::session::SessionMeta {
        version: env!("CARGO_PKG_VERSION").into(),
        framing: opts.framing,
        estimator: opts.estimator.clone(),
        send_results_hz: opts.send_results_hz,
        board_toml: match &a.board {
            Some(b) => Some(
                crate::input::config_text(b)
                    .with_context(|| format!("cannot read {}", b.display()))?,
            ),
            None => None,
        },
        link: a.can.clone().or_else(|| {
            let spec = a.uart.as_ref().or(a.slcan.as_ref())?;
            Some(spec.path.display().to_string())
        }),
    })
}

fn recorder(
    a: &RunArgs,
    p: &std::path::Path,
    opts: &RunOptions,
) -> anyhow::Result<crate::session::RotatingRecorder> {
    let meta = session_meta(a, opts)?;
    for (name, v) in [("--rotate-mb", a.rotate_mb), ("--rotate-s", a.rotate_s)] {
        anyhow::ensure!(
            v.is_none_or(|v| v > 0.0 && v.is_finite()),
            "{name} must be a positive number"
        );
    }
    let rotation = crate::session::Rotation {
        max_bytes: a.rotate_mb.map(|mb| (mb * 1e6) as u64),
        max_ns: a.rotate_s.map(|s| (s * 1e9) as i64),
    };
    let r = crate::session::RotatingRecorder::create(
        p,
        crate::pipeline::host_now_ns() / 1_000_000_000,
        meta,
        rotation,
    )
    .with_context(|| format!("cannot record into {}", p.display()))?;
    eprintln!("gyrobridge run: recording to {}", r.path().display());
    Ok(r)
}

/// The serial line options (`--parity` ... `--rts`) into the --uart or --slcan port's spec.
fn apply_line_options(a: &mut RunArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        !(a.rts.is_some() && a.flow == uart::Flow::Hardware),
        "--rts: with --flow hardware the driver drives RTS"
    );
    let line = uart::LineOptions {
        parity: a.parity,
        stop_bits: a.stop_bits,
        flow: a.flow,
        dtr: a.dtr,
        rts: a.rts,
    };
    for spec in [a.uart.as_mut(), a.slcan.as_mut()].into_iter().flatten() {
        spec.line = line;
    }
    Ok(())
}

/// Opens the serial port of `spec` the first time: says what the user should know of the
/// line (modem lines a pty lacks, a USB adapter's latency timer above 1 ms).
fn open_serial(spec: &UartSpec) -> anyhow::Result<tokio_serial::SerialStream> {
    let (port, notes) = uart::open(spec).context("cannot open the serial port")?;
    for n in notes {
        eprintln!("gyrobridge run: {n}");
    }
    if let Ok(path) = uart::resolve(spec)
        && let Some(w) = uart::latency_timer_ms(Path::new(uart::SYS_USB_SERIAL), &path)
            .and_then(|ms| uart::latency_warning(&path, ms))
    {
        eprintln!("gyrobridge run: warning: {w}");
    }
    Ok(port)
}

/// Frames the kernel would not queue on a SocketCAN link, counted by its transport.
type TxDropped = Option<std::sync::Arc<std::sync::atomic::AtomicU64>>;

/// The SocketCAN interface `iface` as a link; `tx_dropped` gets its count of frames the
/// kernel would not queue.
#[cfg(target_os = "linux")]
fn socketcan_link(iface: &str, tx_dropped: &mut TxDropped) -> anyhow::Result<Box<dyn Link>> {
    let link = crate::transport::socketcan::open(iface)
        .with_context(|| format!("cannot open SocketCAN interface {iface}"))?;
    *tx_dropped = Some(link.tx_dropped());
    Ok(Box::new(link))
}

/// SocketCAN is Linux's.
#[cfg(not(target_os = "linux"))]
fn socketcan_link(iface: &str, _tx_dropped: &mut TxDropped) -> anyhow::Result<Box<dyn Link>> {
    anyhow::bail!("--can {iface}: SocketCAN is Linux's; here use an SLCAN adapter (--slcan PORT)")
}

/// Any link the pipeline can run over.
trait Link: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin + Send {}
impl<T: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin + Send> Link for T {}

/// The link `run` reads (one of `--uart`, `--slcan`, `--can`), how its frames are carried,
/// its name for messages (the port's path or the CAN interface) and the interface name a
/// candump log gives its frames.
struct OpenLink {
    link: Box<dyn Link>,
    framing: crate::pipeline::LinkFraming,
    place: String,
    iface: String,
}

/// Opens the link the arguments name (a SocketCAN socket's count of frames the kernel would
/// not queue into `can_tx_dropped`).
fn open_link(a: &RunArgs, can_tx_dropped: &mut TxDropped) -> anyhow::Result<OpenLink> {
    let (link, framing, place, iface): (Box<dyn Link>, _, String, &str) =
        match (&a.uart, &a.slcan, &a.can) {
            (_, _, Some(iface)) => (
                socketcan_link(iface, can_tx_dropped)?,
                crate::pipeline::LinkFraming::SocketCan { base: a.can_base },
                iface.clone(),
                iface,
            ),
            (None, Some(s), None) => (
                Box::new(open_serial(s)?),
                crate::pipeline::LinkFraming::Slcan {
                    base: a.can_base,
                    bitrate_index: crate::protocol::slcan::bitrate_index(a.can_bitrate)
                        .ok_or_else(|| {
                            anyhow::anyhow!(
                                "--can-bitrate {}: an SLCAN adapter takes one of {:?}",
                                a.can_bitrate,
                                crate::protocol::slcan::BITRATES
                            )
                        })?,
                },
                s.path.display().to_string(),
                "slcan0",
            ),
            (Some(u), _, None) => {
                anyhow::ensure!(
                    a.candump.is_none(),
                    "--candump needs a CAN link (--slcan or --can)"
                );
                (
                    Box::new(open_serial(u)?),
                    crate::pipeline::LinkFraming::Uart,
                    u.path.display().to_string(),
                    "",
                )
            }
            (None, None, None) => anyhow::bail!("give --uart, --slcan or --can"),
        };
    Ok(OpenLink {
        link,
        framing,
        place,
        iface: iface.to_string(),
    })
}

/// Runs the bridge.
pub async fn main(mut a: RunArgs) -> anyhow::Result<()> {
    refuse_overwrites(&a)?;
    apply_line_options(&mut a)?;
    let board_file = a
        .board
        .as_deref()
        .map(BoardFile::load)
        .transpose()
        .map_err(anyhow::Error::msg)?;
    let mut can_tx_dropped: TxDropped = None;
    let OpenLink {
        link,
        framing,
        place,
        iface,
    } = open_link(&a, &mut can_tx_dropped)?;
    if let Some(j) = a.jsonl.take() {
        a.out = Format::Jsonl;
        a.output = (j.as_os_str() != "-").then_some(j);
    }
    let tui = tui_wanted(&a);
    let sink = if tui && a.output.is_none() {
        None
    } else {
        Some(super::text_sink(a.output.as_deref(), a.out, a.raw, true)?)
    };
    // The paper preset's noise depends on the rate; the board's rate is the one asked for
    // or, until the board says, 1000 Hz.
    let (estimator, send_results_hz) = a.estimator.config(f64::from(a.set_rate.unwrap_or(1000)))?;
    let opts = RunOptions {
        framing,
        log_can_frames: a.candump.is_some(),
        seconds: a.seconds,
        board_file,
        set_rate_hz: a.set_rate,
        estimator,
        send_results_hz,
        give_up_after_s: a.give_up_after,
    };
    let mut recorder = match &a.record {
        None => None,
        Some(p) => Some(recorder(&a, p, &opts)?),
    };
    let mut udp = match &a.udp_json {
        Some(t) => Some(
            crate::sink::udp::UdpJsonSink::new(t, a.udp_batch)
                .with_context(|| format!("--udp-json {t}"))?,
        ),
        None => None,
    };
    let candump = match &a.candump {
        Some(p) => Some(crate::sink::candump::Candump::new(
            std::io::BufWriter::new(
                std::fs::File::create(p)
                    .with_context(|| format!("cannot create {}", p.display()))?,
            ),
            &iface,
        )),
        None => None,
    };
    let (controller, calls) = crate::pipeline::control::channel();
    let mut foxglove = match &a.foxglove {
        Some(addr) => Some(foxglove_server(&a, addr, controller.clone()).await?),
        None => None,
    };
    let mut mqtt = match &a.mqtt {
        Some(url) => Some(mqtt_output(
            &a,
            url,
            &opts,
            a.mqtt_commands.then(|| controller.clone()),
        )?),
        None => None,
    };
    // The outputs: one line each.
    let (stop, shutdown) = super::shutdown_channel();
    let mut out = crate::pipeline::Fanout::new();
    if let Some(s) = sink {
        out.add(s);
    }
    add_views(&mut out, &a, tui, stop)?;
    if let Some(r) = recorder.as_mut() {
        out.add(r);
    }
    if let Some(u) = udp.as_mut() {
        out.add(u);
    }
    if let Some(c) = candump {
        out.add(c);
    }
    // A serial link that goes away (USB unplugged, a pty whose simulator restarted) is
    // opened again at the same path; SocketCAN interfaces report bus-off instead.
    let serial = a.uart.clone().or_else(|| a.slcan.clone());
    let mut reopen = move || -> std::io::Result<Box<dyn Link>> {
        match &serial {
            Some(spec) => Ok(Box::new(uart::open(spec)?.0)),
            None => Err(std::io::Error::other("not a serial link")),
        }
    };
    let reopen: Option<crate::pipeline::Reopen<'_, Box<dyn Link>>> =
        (a.uart.is_some() || a.slcan.is_some()).then_some(&mut reopen);
    if let Some(f) = foxglove.as_mut() {
        out.add(f);
    }
    if let Some(m) = mqtt.as_mut() {
        out.add(m);
    }
    let stats = crate::pipeline::Run::new(&opts, &mut out)
        .with_control(calls)
        .live(link, reopen, shutdown)
        .await;
    drop(out);
    if let Some(f) = foxglove.as_mut() {
        f.shutdown().await;
    }
    if let Some(m) = mqtt.filter(|m| m.refused().is_none()) {
        close_mqtt(m).await;
    }
    if let Some(r) = &recorder {
        report_files(r);
    }
    eprintln!("gyrobridge run: final: {}", super::stats_line(&stats));
    if let Some(u) = &udp {
        eprintln!(
            "gyrobridge run: udp: {} datagrams sent, {} refused",
            u.datagrams, u.send_errors
        );
    }
    report_can_tx_dropped(&place, &stats, can_tx_dropped, a.json_stats)?;
    if let Some(e) = stats.error {
        anyhow::bail!("{place}: {e}");
    }
    match a.max_loss {
        Some(max) => check_loss(&place, max, &stats),
        None => Ok(()),
    }
}

/// Gives `--mqtt`'s queue 5 s to reach the broker, and says what it lost or left.
async fn close_mqtt(m: crate::sink::mqtt::MqttOutput) {
    let dropped = m.mqtt_dropped();
    let left = m.close(std::time::Duration::from_secs(5)).await;
    if left > 0 || dropped > 0 {
        eprintln!(
            "gyrobridge run: mqtt: {dropped} messages dropped while the broker was away, {left} not delivered at the end"
        );
    }
}

/// A recording rotated into several files: their names, in order, on stderr.
fn report_files(r: &crate::session::RotatingRecorder) {
    if r.files.len() > 1 {
        eprintln!(
            "gyrobridge run: recorded {} messages in {} files: {}",
            r.messages(),
            r.files.len(),
            r.files
                .iter()
                .map(|f| f.display().to_string())
                .collect::<Vec<_>>()
                .join(" ")
        );
    }
}

/// The end of a run on stderr: a warning for SocketCAN frames the kernel would not queue,
/// and with `json_stats` the final counters as one JSON object (on SocketCAN with
/// `can_tx_dropped` too).
fn report_can_tx_dropped(
    place: &str,
    stats: &crate::pipeline::RunStats,
    can_tx_dropped: TxDropped,
    json_stats: bool,
) -> anyhow::Result<()> {
    let dropped = can_tx_dropped.map(|n| n.load(std::sync::atomic::Ordering::Relaxed));
    if let Some(n) = dropped.filter(|n| *n > 0) {
        eprintln!(
            "gyrobridge run: warning: {n} frames (results, commands) the kernel would not queue on {place} were dropped (a full transmit queue: ENOBUFS)"
        );
    }
    if !json_stats {
        return Ok(());
    }
    match dropped {
        // SocketCAN: its transport's count too.
        Some(n) => {
            let mut v = serde_json::to_value(stats)?;
            if let Some(o) = v.as_object_mut() {
                o.insert("can_tx_dropped".into(), n.into());
            }
            eprintln!("{}", serde_json::to_string(&v)?);
        }
        None => eprintln!("{}", serde_json::to_string(stats)?),
    }
    Ok(())
}

/// `--max-loss`: exit 3 when more than `max` of the board's samples were lost (frames lost
/// over samples received plus lost).
fn check_loss(place: &str, max: f64, stats: &crate::pipeline::RunStats) -> anyhow::Result<()> {
    let lost = stats.link.frames_lost;
    let share = lost as f64 / (lost + stats.samples).max(1) as f64;
    if share <= max {
        return Ok(());
    }
    Err(super::Exit {
        code: super::EXIT_LOSS,
        message: format!(
            "{place}: {:.3} % of the board's samples lost ({lost} of {}), over --max-loss {:.3} %",
            100.0 * share,
            lost + stats.samples,
            100.0 * max
        ),
    }
    .into())
}

/// `--tui` and a terminal on stdout: the dashboard takes it (else the plain status line, and
/// the person is told why).
fn tui_wanted(a: &RunArgs) -> bool {
    use std::io::IsTerminal;
    if !a.tui {
        return false;
    }
    let tty = std::io::stdout().is_terminal();
    if !tty {
        eprintln!("gyrobridge run: --tui: stdout is not a terminal; the plain status line");
    }
    tty
}

/// `--mqtt`'s output: the bench's name, the password from the environment or a file.
fn mqtt_output(
    a: &RunArgs,
    url: &str,
    opts: &RunOptions,
    commands: Option<crate::pipeline::control::Controller>,
) -> anyhow::Result<crate::sink::mqtt::MqttOutput> {
    let bench = match &a.bench {
        Some(b) => b.clone(),
        None => std::fs::read_to_string("/etc/hostname")
            .ok()
            .map(|h| h.trim().to_string())
            .filter(|h| !h.is_empty())
            .or_else(|| std::env::var("COMPUTERNAME").ok())
            .unwrap_or_else(|| "bench".into()),
    };
    let credentials = match &a.mqtt_user {
        None => None,
        Some(u) => {
            let password = match &a.mqtt_password_file {
                Some(f) => crate::input::config_text(f)
                    .with_context(|| format!("--mqtt-password-file {}", f.display()))?
                    .lines()
                    .next()
                    .unwrap_or("")
                    .to_string(),
                None => std::env::var("GYROBRIDGE_MQTT_PASSWORD").map_err(|_| {
                    anyhow::anyhow!(
                        "--mqtt-user {u}: give the password in GYROBRIDGE_MQTT_PASSWORD or --mqtt-password-file"
                    )
                })?,
            };
            Some((u.clone(), password))
        }
    };
    let run_id = u64::try_from(crate::pipeline::host_now_ns()).unwrap_or(0);
    let mut session = serde_json::to_value(session_meta(a, opts)?)?;
    if let Some(o) = session.as_object_mut() {
        o.insert("run".into(), run_id.into());
        o.insert("bench".into(), bench.clone().into());
    }
    let m = crate::sink::mqtt::MqttOutput::start(crate::sink::mqtt::MqttSetup {
        url: url.to_string(),
        bench: bench.clone(),
        batch_ms: a.mqtt_batch_ms,
        buffer_s: a.mqtt_buffer_s,
        raw: a.mqtt_raw,
        credentials,
        session_json: session.to_string(),
        run_id,
        tls: crate::sink::mqtt::Tls {
            ca: a.mqtt_ca.clone(),
            cert: a.mqtt_cert.clone(),
            key: a.mqtt_key.clone(),
        },
        commands,
    })
    .map_err(|e| anyhow::anyhow!("--mqtt: {e}"))?;
    eprintln!(
        "gyrobridge run: publishing to {url} as bench {bench} (topics {}/{bench}/...)",
        crate::sink::mqtt::ROOT
    );
    Ok(m)
}

/// `--foxglove`'s server: the run's services, and the estimator's settings as parameters.
async fn foxglove_server(
    a: &RunArgs,
    addr: &str,
    controller: crate::pipeline::control::Controller,
) -> anyhow::Result<crate::sink::foxglove::FoxgloveServer> {
    use clap::ValueEnum;
    let e = &a.estimator;
    let name = |v: Option<clap::builder::PossibleValue>| {
        v.map_or_else(String::new, |v| v.get_name().to_string())
    };
    let mut parameters = vec![
        (
            "estimator".to_string(),
            name(e.estimator.to_possible_value()),
        ),
        (
            "noise_model".to_string(),
            match &e.noise_model {
                Some(p) => p.display().to_string(),
                None => format!("preset {}", name(e.noise_preset.to_possible_value())),
            },
        ),
        ("isolate".to_string(), (!e.no_isolate).to_string()),
    ];
    // Only the settings the estimator uses (adaptive spans its own jerk PSDs).
    let uses = |kinds: &[EstimatorArg]| kinds.contains(&e.estimator);
    if uses(&[EstimatorArg::Optimal, EstimatorArg::PaperDynamic]) {
        parameters.push(("jerk_psd_deg2_per_s5".to_string(), e.jerk_psd.to_string()));
    }
    if uses(&[EstimatorArg::Optimal, EstimatorArg::Adaptive]) {
        parameters.push(("drift_prior_dps".to_string(), e.drift_prior.to_string()));
    }
    if uses(&[EstimatorArg::PaperStatic, EstimatorArg::PaperDynamic]) {
        parameters.push(("paper_rho".to_string(), e.paper_rho.to_string()));
    }
    if let Some(s) = e.static_start {
        parameters.push(("static_start_s".to_string(), s.to_string()));
    }
    if let Some(hz) = e.send_results {
        parameters.push(("send_results_hz".to_string(), hz.to_string()));
    }
    let f = crate::sink::foxglove::FoxgloveServer::start(crate::sink::foxglove::Setup {
        addr: addr.to_string(),
        services: Some(controller),
        parameters,
        playback: None,
    })
    .await
    .with_context(|| format!("--foxglove {addr}"))?;
    eprintln!(
        "gyrobridge run: Foxglove WebSocket on ws://{} (open it in the app: Open connection, Foxglove WebSocket)",
        f.local_addr()
    );
    Ok(f)
}

/// What a person watching sees: `--monitor`'s server, then the dashboard (`tui`; its `q`
/// sends `stop`) or the status line.
fn add_views(
    out: &mut crate::pipeline::Fanout<'_>,
    a: &RunArgs,
    tui: bool,
    stop: std::sync::Arc<tokio::sync::watch::Sender<bool>>,
) -> anyhow::Result<()> {
    let estimator = {
        use clap::ValueEnum;
        a.estimator
            .estimator
            .to_possible_value()
            .map_or_else(String::new, |v| v.get_name().to_string())
    };
    if let Some(addr) = &a.monitor {
        let m = crate::sink::tui::MonitorServer::bind(addr, &estimator)
            .with_context(|| format!("--monitor {addr}"))?;
        eprintln!("gyrobridge run: monitor on {}", m.local_addr());
        out.add(m);
    }
    if tui {
        out.add(crate::sink::tui::Tui::start(&estimator, stop));
    } else {
        out.add(super::StatusLine::new(a.quiet));
    }
    Ok(())
}
