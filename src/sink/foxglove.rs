//! `run --foxglove` and `replay --foxglove`: the run as a Foxglove WebSocket server (the
//! official `foxglove` crate's server, subprotocol `foxglove.sdk.v1`), an [`Output`].
//!
//! Channels: the recorded session's topics and JSON schemas (`/gyro/samples`, `/estimate`,
//! `/link/stats`, `/results`: the same records, [`crate::pipeline::record`]), `/board` (the
//! board as JSON; latched: a client that subscribes late gets it at once) and `/log` as
//! `foxglove.Log` (JSON) so the app's Log panel shows the notices. A sample's log time is
//! its board time mapped to host time; everything else is logged at its host time.
//!
//! Services (live runs, [`Services`]): `start`, `stop`, `set_rate`, `zero_rate` and
//! `reset_estimator`, each a [`crate::pipeline::control::Request`] to the run loop, answered with the board's
//! acknowledgement. Parameters: the estimator and its tuning, read-only. Replays add the
//! playback capability ([`Playback`]).

use crate::pipeline::control::{Controller, Request};
use crate::pipeline::record::{EstimateFields, EstimateRecord, Named, ResultRecord, SampleRecord};
use crate::pipeline::{Event, Notice, Output, RunStats};
use foxglove::websocket::service::{Responder, Service, ServiceSchema};
use foxglove::websocket::{
    Capability, ChannelView, Client, Parameter, PlaybackControlRequest, PlaybackState,
    ServerListener,
};
use foxglove::{ChannelBuilder, Context, PartialMetadata, RawChannel, Schema, WebSocketServer};
use std::sync::{Arc, Mutex};

/// The Foxglove app's default port.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";

/// Messages queued per client before the oldest are dropped (a slow client loses messages,
/// never the bridge's time): four seconds of samples and estimates at 1 kHz.
pub const BACKLOG_MESSAGES: usize = 8192;

/// The JSON schema of `foxglove.Log` (Foxglove's published schema, JSON encoding).
const LOG_SCHEMA: &str = r#"{"title":"foxglove.Log","description":"A log message","type":"object","properties":{"timestamp":{"type":"object","title":"time","properties":{"sec":{"type":"integer","minimum":0},"nsec":{"type":"integer","minimum":0,"maximum":999999999}},"description":"Timestamp of log message"},"level":{"title":"foxglove.LogLevel","description":"Log level","oneOf":[{"title":"UNKNOWN","const":0},{"title":"DEBUG","const":1},{"title":"INFO","const":2},{"title":"WARNING","const":3},{"title":"ERROR","const":4},{"title":"FATAL","const":5}]},"message":{"type":"string","description":"Log message"},"name":{"type":"string","description":"Process or node name"},"file":{"type":"string","description":"Filename"},"line":{"type":"integer","minimum":0,"description":"Line number in the file"}}}"#;

/// The schema of `/board`: the board description as the bridge uses it (board info merged
/// with board.toml), the same JSON a recording's `board` metadata holds.
const BOARD_SCHEMA: &str = r#"{"title":"gyrobridge.Board","type":"object","description":"The board: serial, sample and tick rates (Hz), ADC, and per channel its name, scale factor (mV per deg/s) and null voltage (V)"}"#;

/// What the run's services send requests to (a live run; none in a replay).
pub type Services = Controller;

/// How a replay answers the app's playback controls: the request in, the new state out
/// (see [`foxglove::websocket::ServerListener::on_playback_control_request`]).
pub type Playback = Arc<dyn Fn(PlaybackControlRequest) -> Option<PlaybackState> + Send + Sync>;

/// How the server is set up.
pub struct Setup {
    /// `HOST:PORT` to listen on (port 0: any free port).
    pub addr: String,
    /// Take service calls into this run (live runs).
    pub services: Option<Services>,
    /// Read-only parameters shown in the app: name and value (text).
    pub parameters: Vec<(String, String)>,
    /// Playback control over this time range (UNIX ns) (replays).
    pub playback: Option<(u64, u64, Playback)>,
}

/// The channels, by topic.
struct Channels {
    samples: Arc<RawChannel>,
    estimate: Arc<RawChannel>,
    stats: Arc<RawChannel>,
    board: Arc<RawChannel>,
    log: Arc<RawChannel>,
    results: Arc<RawChannel>,
}

/// What the server's callbacks share with the output.
struct Shared {
    /// The last board message (JSON), sent to each client that subscribes to `/board`.
    board: Mutex<Option<Vec<u8>>>,
    board_channel: Arc<RawChannel>,
    playback: Option<Playback>,
}

impl ServerListener for Shared {
    fn on_subscribe(&self, client: Client, channel: ChannelView) {
        if channel.id() != self.board_channel.id() {
            return;
        }
        let board = self.board.lock().expect("not poisoned").clone();
        if let Some(b) = board {
            self.board_channel.log_to_sink(&b, client.sink_id());
        }
    }

    fn on_playback_control_request(&self, r: PlaybackControlRequest) -> Option<PlaybackState> {
        self.playback.as_ref().and_then(|p| p(r))
    }
}

/// Answers `get parameters` with fixed values and refuses changes (they are read-only).
struct ReadOnly(Vec<Parameter>);

impl foxglove::websocket::ParameterHandler for ReadOnly {
    fn get(
        &self,
        _client: foxglove::websocket::AnyClient,
        names: Vec<String>,
        _request_id: Option<String>,
        responder: foxglove::websocket::GetParametersResponder,
    ) {
        let all = self
            .0
            .iter()
            .filter(|p| names.is_empty() || names.contains(&p.name));
        responder.respond(all.cloned().collect());
    }

    fn set(
        &self,
        _client: foxglove::websocket::AnyClient,
        parameters: Vec<Parameter>,
        _request_id: Option<String>,
        responder: foxglove::websocket::SetParametersResponder,
    ) {
        // Nothing changes: the values as they are.
        let asked: Vec<&str> = parameters.iter().map(|p| p.name.as_str()).collect();
        responder.respond(
            self.0
                .iter()
                .filter(|p| asked.contains(&p.name.as_str()))
                .cloned()
                .collect(),
        );
    }
}

/// The server and its output.
pub struct FoxgloveServer {
    handle: Option<foxglove::WebSocketServerHandle>,
    ch: Channels,
    shared: Arc<Shared>,
    /// Gyro names, for the per-gyro objects.
    names: Vec<String>,
    /// Events logged before this UNIX time (ns) are not sent (a replay fast-forwarding to a
    /// seek target).
    mute_before_ns: i64,
    addr: std::net::SocketAddr,
    buf: Vec<u8>,
    /// A playback state to tell the clients with the next event (replays).
    state: Arc<Mutex<Option<PlaybackState>>>,
    /// The channels' context (the server and the channels hold it weakly).
    _ctx: Arc<Context>,
}

fn channel(
    ctx: &Arc<Context>,
    topic: &str,
    name: &str,
    schema: String,
) -> std::io::Result<Arc<RawChannel>> {
    ChannelBuilder::new(topic)
        .message_encoding("json")
        .schema(Schema::new(name, "jsonschema", schema.into_bytes()))
        .context(ctx)
        .build_raw()
        .map_err(std::io::Error::other)
}

impl FoxgloveServer {
    /// Starts the server on the current tokio runtime.
    pub async fn start(setup: Setup) -> std::io::Result<FoxgloveServer> {
        let (host, port) = split_addr(&setup.addr)?;
        let ctx = Context::new();
        let topics: std::collections::HashMap<&str, (&str, String)> =
            crate::pipeline::record::channels()
                .into_iter()
                .map(|(t, n, s)| (t, (n, s)))
                .collect();
        let recorded = |topic: &str| {
            let (name, s) = topics[topic].clone();
            channel(&ctx, topic, name, s)
        };
        let ch = Channels {
            samples: recorded("/gyro/samples")?,
            estimate: recorded("/estimate")?,
            stats: recorded("/link/stats")?,
            results: recorded("/results")?,
            board: channel(&ctx, "/board", "gyrobridge.Board", BOARD_SCHEMA.into())?,
            log: channel(&ctx, "/log", "foxglove.Log", LOG_SCHEMA.into())?,
        };
        let (playback_range, playback) = match setup.playback {
            Some((from, to, p)) => (Some((from, to)), Some(p)),
            None => (None, None),
        };
        let shared = Arc::new(Shared {
            board: Mutex::new(None),
            board_channel: ch.board.clone(),
            playback,
        });
        let mut caps = vec![];
        let mut server = WebSocketServer::new()
            .name(format!("gyrobridge {}", env!("CARGO_PKG_VERSION")))
            .bind(host, port)
            .context(&ctx)
            .message_backlog_size(BACKLOG_MESSAGES)
            .listener(shared.clone())
            .tokio_runtime(&tokio::runtime::Handle::current());
        if let Some(c) = setup.services {
            caps.push(Capability::Services);
            server = server.services(services(&c)).supported_encodings(["json"]);
        }
        if !setup.parameters.is_empty() {
            let params = setup
                .parameters
                .iter()
                .map(|(k, v)| Parameter::string(k.clone(), v.clone()))
                .collect();
            server = server.parameter_handler(Arc::new(ReadOnly(params)));
        }
        if let Some((from, to)) = playback_range {
            caps.push(Capability::PlaybackControl);
            server = server.playback_time_range(from, to);
        }
        let handle = server
            .capabilities(caps)
            .start()
            .await
            .map_err(|e| std::io::Error::other(format!("{}: {e}", setup.addr)))?;
        let addr = std::net::SocketAddr::new(
            host.parse().unwrap_or(std::net::Ipv4Addr::LOCALHOST.into()),
            handle.port(),
        );
        Ok(FoxgloveServer {
            handle: Some(handle),
            ch,
            shared,
            names: Vec::new(),
            mute_before_ns: i64::MIN,
            addr,
            buf: Vec::with_capacity(1024),
            state: Arc::default(),
            _ctx: ctx,
        })
    }

    /// Where it listens.
    pub fn local_addr(&self) -> std::net::SocketAddr {
        self.addr
    }

    /// Connected clients now.
    pub fn clients(&self) -> usize {
        self.handle.as_ref().map_or(0, |h| h.client_count())
    }

    /// Events logged before UNIX time `t_ns` are not sent (a replay seeking forward).
    pub fn mute_before(&mut self, t_ns: i64) {
        self.mute_before_ns = t_ns;
    }

    /// Where a replay puts the playback state to tell the clients: sent with the next
    /// event (the run holds the server meanwhile).
    pub fn state_slot(&self) -> Arc<Mutex<Option<PlaybackState>>> {
        self.state.clone()
    }

    /// Tells the clients the playback state and time (replays).
    pub fn playback_state(&self, state: PlaybackState) {
        if let Some(h) = &self.handle {
            h.broadcast_time(state.current_time);
            h.broadcast_playback_state(state);
        }
    }

    /// Stops the server: the last answers and messages get a moment to leave (at most
    /// half a second), then the clients are closed.
    pub async fn shutdown(&mut self) {
        let Some(h) = self.handle.take() else { return };
        tokio::time::sleep(std::time::Duration::from_millis(100)).await;
        let _ = tokio::time::timeout(std::time::Duration::from_millis(400), h.stop().wait()).await;
    }

    fn log<T: serde::Serialize>(
        buf: &mut Vec<u8>,
        ch: &RawChannel,
        t_ns: i64,
        rec: &T,
    ) -> std::io::Result<()> {
        if !ch.has_sinks() {
            return Ok(());
        }
        buf.clear();
        serde_json::to_writer(&mut *buf, rec).map_err(std::io::Error::other)?;
        ch.log_with_meta(
            buf,
            PartialMetadata {
                log_time: Some(u64::try_from(t_ns).unwrap_or(0)),
            },
        );
        Ok(())
    }

    fn sample(&mut self, s: &crate::pipeline::CalibratedSample) -> std::io::Result<()> {
        let names = &self.names;
        let named = |v| Named { names, values: v };
        Self::log(
            &mut self.buf,
            &self.ch.samples,
            s.host_time_ns,
            &SampleRecord::of(s, named),
        )?;
        if let Some(e) = &s.estimate {
            let rec = EstimateRecord {
                seq: s.seq,
                host_time_ns: s.host_time_ns,
                estimate: EstimateFields::of(e, named),
            };
            Self::log(&mut self.buf, &self.ch.estimate, s.host_time_ns, &rec)?;
        }
        Ok(())
    }

    fn board(&mut self, b: &crate::board::Board, t_ns: i64) -> std::io::Result<()> {
        self.names = b.channels.iter().map(|c| c.name.clone()).collect();
        let json = serde_json::to_vec(b).map_err(std::io::Error::other)?;
        *self.shared.board.lock().expect("not poisoned") = Some(json.clone());
        if self.ch.board.has_sinks() {
            self.ch.board.log_with_meta(
                &json,
                PartialMetadata {
                    log_time: Some(u64::try_from(t_ns).unwrap_or(0)),
                },
            );
        }
        Ok(())
    }

    fn notice(&mut self, t_ns: i64, level: u8, text: &str) -> std::io::Result<()> {
        let t = u64::try_from(t_ns).unwrap_or(0);
        let rec = serde_json::json!({
            "timestamp": { "sec": t / 1_000_000_000, "nsec": t % 1_000_000_000 },
            "level": level,
            "message": text,
            "name": "gyrobridge",
            "file": "",
            "line": 0,
        });
        Self::log(&mut self.buf, &self.ch.log, t_ns, &rec)
    }

    fn stats(&mut self, t_ns: i64, s: &RunStats) -> std::io::Result<()> {
        Self::log(&mut self.buf, &self.ch.stats, t_ns, s)
    }
}

/// `foxglove.Log` levels: INFO 2, WARNING 3, ERROR 4.
fn level_of(ev: &Event<'_>) -> u8 {
    match ev {
        Event::LinkLost { .. } => 4,
        Event::Notice { notice, .. } => match notice {
            Notice::Board | Notice::Control { .. } => 2,
            Notice::Status(s) => match s.level {
                crate::protocol::Level::Info => 2,
                crate::protocol::Level::Warning => 3,
                crate::protocol::Level::Error => 4,
            },
            Notice::NoAnswer(_) => 4,
            _ => 3,
        },
        _ => 2,
    }
}

/// Time of an event's message, UNIX ns (a sample: its board time mapped to host time).
fn time_of(ev: &Event<'_>) -> Option<i64> {
    Some(match ev {
        Event::Sample(s) => s.host_time_ns,
        Event::LinkRead { rx_ns, .. } => *rx_ns,
        Event::Result { t_ns, .. }
        | Event::Notice { t_ns, .. }
        | Event::Stats { t_ns, .. }
        | Event::CanFrame { t_ns, .. }
        | Event::LinkLost { t_ns, .. }
        | Event::LinkUp { t_ns } => *t_ns,
        Event::Board(_) => return None,
    })
}

impl Output for FoxgloveServer {
    fn event(&mut self, ev: &Event<'_>) -> std::io::Result<()> {
        let t_ns = time_of(ev).unwrap_or_else(crate::pipeline::host_now_ns);
        if let Event::LinkRead { .. } = ev {
            let told = self.state.try_lock().ok().and_then(|mut s| s.take());
            if let Some(st) = told {
                self.playback_state(st);
            }
            return Ok(());
        }
        if let Event::Board(b) = ev {
            // Latched whatever the time: a client seeking past it still needs it.
            return self.board(b, t_ns);
        }
        if t_ns < self.mute_before_ns {
            return Ok(());
        }
        match ev {
            Event::Sample(s) => self.sample(s),
            Event::Result { result, .. } => Self::log(
                &mut self.buf,
                &self.ch.results,
                t_ns,
                &ResultRecord::of(result),
            ),
            Event::Stats { stats, .. } => self.stats(t_ns, stats),
            Event::Notice { .. } | Event::LinkLost { .. } | Event::LinkUp { .. } => {
                match ev.log_text() {
                    Some(text) => self.notice(t_ns, level_of(ev), &text),
                    None => Ok(()),
                }
            }
            Event::LinkRead { .. } | Event::CanFrame { .. } | Event::Board(_) => Ok(()),
        }
    }
}

/// `HOST:PORT` (or `:PORT`, or `PORT`: on 127.0.0.1).
fn split_addr(addr: &str) -> std::io::Result<(&str, u16)> {
    let (host, port) = match addr.rsplit_once(':') {
        Some((h, p)) => (if h.is_empty() { "127.0.0.1" } else { h }, p),
        None => ("127.0.0.1", addr),
    };
    let host = host.trim_start_matches('[').trim_end_matches(']');
    let port = port.parse().map_err(|_| {
        std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!("{addr}: not HOST:PORT (a port is 0 to 65535)"),
        )
    })?;
    Ok((host, port))
}

/// The request and response schema of a service (JSON).
fn service_schema(name: &str, request: &str) -> ServiceSchema {
    let response = r#"{"type":"object","properties":{"ok":{"type":"boolean","description":"done: the board acknowledged it with ok, or the bridge did it"},"ack":{"type":"string","description":"the board's acknowledgement status: ok, busy, bad argument, unknown command"},"message":{"type":"string"}},"required":["ok","message"]}"#;
    ServiceSchema::new(format!("gyrobridge.{name}"))
        .with_request(
            "json",
            Schema::new(
                format!("gyrobridge.{name}.Request"),
                "jsonschema",
                request.as_bytes().to_vec(),
            ),
        )
        .with_response(
            "json",
            Schema::new(
                format!("gyrobridge.{name}.Response"),
                "jsonschema",
                response.as_bytes().to_vec(),
            ),
        )
}

/// The run's services, each a request to the run loop.
fn services(c: &Controller) -> Vec<Service> {
    let empty = r#"{"type":"object","properties":{}}"#;
    let specs: [(&str, &str); 5] = [
        ("start", empty),
        ("stop", empty),
        (
            "set_rate",
            r#"{"type":"object","properties":{"hz":{"type":"integer","minimum":1,"description":"sample rate, Hz"}},"required":["hz"]}"#,
        ),
        (
            "zero_rate",
            r#"{"type":"object","properties":{"seconds":{"type":"number","exclusiveMinimum":0,"description":"how long the array is held still, s of board time"}},"required":["seconds"]}"#,
        ),
        ("reset_estimator", empty),
    ];
    specs
        .into_iter()
        .map(|(name, req)| {
            let c = c.clone();
            Service::builder(name, service_schema(name, req)).handler(Handler {
                name,
                controller: c,
            })
        })
        .collect()
}

/// One service: the request parsed, sent to the run loop, answered when the run answers.
struct Handler {
    name: &'static str,
    controller: Controller,
}

impl foxglove::websocket::service::Handler for Handler {
    fn call(&self, request: foxglove::websocket::service::Request, responder: Responder) {
        let req = match Request::from_json(self.name, request.payload()) {
            Ok(r) => r,
            Err(e) => return responder.respond_err(e),
        };
        let Some(rx) = self.controller.send(req) else {
            return responder.respond_err("the run is not taking requests".into());
        };
        tokio::spawn(async move {
            match rx.await {
                Ok(r) if r.ok => match serde_json::to_vec(&r) {
                    Ok(body) => responder.respond_ok(body),
                    Err(e) => responder.respond_err(e.to_string()),
                },
                Ok(r) => responder.respond_err(match r.ack {
                    Some(a) => format!("board answered {a}: {}", r.message),
                    None => r.message,
                }),
                Err(_) => responder.respond_err("the run ended before answering".into()),
            }
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn addresses_take_a_host_or_default_to_loopback() {
        assert_eq!(split_addr("0.0.0.0:9000").unwrap(), ("0.0.0.0", 9000));
        assert_eq!(split_addr("8765").unwrap(), ("127.0.0.1", 8765));
        assert_eq!(split_addr(":0").unwrap(), ("127.0.0.1", 0));
        assert_eq!(split_addr("[::1]:1").unwrap(), ("::1", 1));
        assert!(split_addr("host:port").is_err());
    }
}
