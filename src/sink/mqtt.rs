//! `run --mqtt`: the run published to an MQTT 5 broker (rumqttc), an [`Output`].
//!
//! Topics under `gyrobridge/v1/<bench>/`:
//! - `status` (retained): `online`; `offline` as the last will, so a dead bench shows at once
//!   (the broker tells it 1.5 keep-alives, [`KEEP_ALIVE_S`], after the bridge went silent)
//!   and on a clean end;
//! - `session` (retained): the run's metadata (the `gyrobridge` record of a session file)
//!   with its `run` id; `board` (retained): the board as the bridge uses it;
//! - `samples`, `estimate`, `results` and, with `raw`, `raw` (the link reads, what
//!   `collect` records and replays): batches, one message per `batch_ms`, each
//!   `{"bench", "run", "batch", "records": [...]}` with `batch` counting from 0 per topic and
//!   run, the records those of a session file ([`crate::pipeline::record`]);
//! - `stats` (about 1 Hz: the run's counters and `mqtt_dropped`), `log` (notices:
//!   `{"t_ns", "text"}`);
//! - `gyrobridge/v1/schema/<topic>` (retained): the JSON schema of a record of each topic.
//!
//! Nothing here blocks the run: messages go to a bounded outbox that a task of its own
//! publishes (QoS 1) while the broker is there; a message leaves it for good only when the
//! broker acknowledged it (a connection that drops sends the unacknowledged again, in
//! order: a duplicate is possible, a loss is not). While it is not, the outbox holds
//! `buffer_s` of messages and the client reconnects with backoff; the oldest batches past
//! that are dropped and counted (`mqtt_dropped`, and a notice on `log`), never silently. The
//! retained messages are published again on every (re)connection (a broker restarted
//! without persistence has lost them).

use crate::pipeline::control::Request;
use crate::pipeline::record::{
    EstimateFields, EstimateRecord, LinkReadRecord, LogRecord, Named, ResultRecord, SampleRecord,
};
use crate::pipeline::{Event, Output};
use base64::Engine as _;
use rumqttc::v5::mqttbytes::QoS;
use rumqttc::v5::mqttbytes::v5::{ConnectReturnCode, LastWill, Packet, Publish, PublishProperties};
use rumqttc::v5::{AsyncClient, ConnectionError, Event as MqttEvent, MqttOptions};
use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The topic tree's root and version.
pub const ROOT: &str = "gyrobridge/v1";

/// Keep-alive asked of the broker, s: a bench that dies shows `offline` within 1.5 of these.
pub const KEEP_ALIVE_S: u64 = 5;

/// How the bridge publishes.
#[derive(Debug, Clone)]
pub struct MqttSetup {
    /// The broker: `mqtt://HOST[:PORT]` (port 1883 by default).
    pub url: String,
    /// The bench's name (one topic level: no `/`, `+`, `#`).
    pub bench: String,
    /// One message per batched topic this often, ms.
    pub batch_ms: u64,
    /// What the outbox holds while the broker is away, s of messages.
    pub buffer_s: f64,
    /// Publish the raw link reads (`raw`), which `collect` records.
    pub raw: bool,
    /// User name and password, if the broker asks for them.
    pub credentials: Option<(String, String)>,
    /// The run's metadata (the session file's `gyrobridge` record), JSON.
    pub session_json: String,
    /// The run's id (its start, UNIX ns): a new id is a new session for `collect`.
    pub run_id: u64,
    /// TLS files for an `mqtts://` broker.
    pub tls: Tls,
    /// Take commands from `<bench>/cmd/{start,stop,rate,zero-rate,reset}` into this run.
    pub commands: Option<crate::pipeline::control::Controller>,
}

/// TLS for `mqtts://`: the CA that signed the broker's certificate, and the client's own
/// certificate and key (PEM files) where the broker asks for one.
#[derive(Debug, Clone, Default)]
pub struct Tls {
    /// The CA certificate(s), PEM.
    pub ca: Option<std::path::PathBuf>,
    /// The client certificate, PEM (with `key`).
    pub cert: Option<std::path::PathBuf>,
    /// The client key, PEM (with `cert`).
    pub key: Option<std::path::PathBuf>,
}

/// The client options of a broker URL (`mqtt://HOST[:PORT]`, 1883; `mqtts://HOST[:PORT]`,
/// 8883, with `tls`), keep-alive [`KEEP_ALIVE_S`], packets up to 16 MiB.
pub fn options(url: &str, client_id: String, tls: &Tls) -> Result<MqttOptions, String> {
    let (host, port, secure) = parse_url(url)?;
    let mut opts = MqttOptions::new(client_id, host, port);
    opts.set_keep_alive(Duration::from_secs(KEEP_ALIVE_S));
    // Large batches (32 gyros, 50 ms) fit.
    opts.set_max_packet_size(Some(16 << 20));
    if secure {
        let read = |what: &str, p: &std::path::Path| {
            crate::input::config_text(p)
                .map(String::into_bytes)
                .map_err(|e| format!("{what} {}: {e}", p.display()))
        };
        let ca = match &tls.ca {
            Some(p) => read("--mqtt-ca", p)?,
            None => {
                return Err(format!(
                    "{url}: mqtts:// needs --mqtt-ca FILE (the CA that signed the broker's certificate, PEM)"
                ));
            }
        };
        let client_auth = match (&tls.cert, &tls.key) {
            (Some(c), Some(k)) => Some((read("--mqtt-cert", c)?, read("--mqtt-key", k)?)),
            (None, None) => None,
            _ => return Err("--mqtt-cert and --mqtt-key go together".into()),
        };
        // ring as rustls's crypto, once per process (a second install is refused: harmless).
        // rustls marks ring deprecated for lacking post-quantum key exchange; aws-lc-rs, its
        // default, needs cmake and doubles the build, and a lab broker's TLS does without.
        #[allow(deprecated)]
        let provider = rustls::crypto::ring::default_provider();
        let _ = provider.install_default();
        opts.set_transport(rumqttc::Transport::tls(ca, client_auth, None));
    } else if tls.ca.is_some() || tls.cert.is_some() {
        return Err(format!(
            "{url}: --mqtt-ca and --mqtt-cert are for mqtts:// brokers"
        ));
    }
    Ok(opts)
}

/// Why a connection error cannot be mended by retrying (a refused password, an untrusted
/// certificate), as one line; `None` when it may pass (the broker away).
pub fn fatal(url: &str, e: &ConnectionError) -> Option<String> {
    match e {
        ConnectionError::ConnectionRefused(code) => {
            let why = match code {
                ConnectReturnCode::BadUserNamePassword => "bad user name or password",
                ConnectReturnCode::NotAuthorized => {
                    "not authorized (a wrong user name or password, or no access)"
                }
                ConnectReturnCode::Banned => "banned",
                ConnectReturnCode::BadAuthenticationMethod => "bad authentication method",
                _ => return None,
            };
            Some(format!("{url}: the broker refused the connection: {why}"))
        }
        ConnectionError::Tls(t) => {
            let text = t.to_string();
            let lower = text.to_lowercase();
            (lower.contains("certificate")
                || lower.contains("issuer")
                || lower.contains("dns name"))
            .then(|| format!("{url}: TLS: the broker's certificate is not trusted: {text}"))
        }
        _ => None,
    }
}

/// A broker address: host, port and whether it is `mqtts://`.
pub fn parse_url(url: &str) -> Result<(String, u16, bool), String> {
    let (rest, secure) = match (url.strip_prefix("mqtt://"), url.strip_prefix("mqtts://")) {
        (Some(r), _) => (r, false),
        (_, Some(r)) => (r, true),
        _ => {
            return Err(format!(
                "{url}: an MQTT broker is mqtt://HOST[:PORT] or mqtts://HOST[:PORT]"
            ));
        }
    };
    let rest = rest.trim_end_matches('/');
    let (host, port) = match rest.rsplit_once(':') {
        Some((h, p)) if !h.ends_with(']') || h.starts_with('[') => (
            h,
            p.parse::<u16>()
                .map_err(|_| format!("{url}: port {p:?} is not a number 0 to 65535"))?,
        ),
        _ => (rest, if secure { 8883 } else { 1883 }),
    };
    let host = host.trim_start_matches('[').trim_end_matches(']');
    if host.is_empty() {
        return Err(format!("{url}: no host"));
    }
    Ok((host.to_string(), port, secure))
}

/// Whether `name` can be one topic level (a bench name).
pub fn check_bench(name: &str) -> Result<(), String> {
    if name.is_empty() || name.contains(['/', '+', '#']) || name.len() > 64 {
        return Err(format!(
            "--bench {name:?}: one topic level of at most 64 characters, without / + #"
        ));
    }
    Ok(())
}

/// One message for the broker.
struct Msg {
    topic: String,
    payload: Vec<u8>,
    retain: bool,
    /// When it was queued (the outbox holds `buffer_s` of them).
    at: Instant,
}

/// What the run, the publishing task and the connection task share.
struct Shared {
    outbox: Mutex<VecDeque<Msg>>,
    /// Handed to the client, not yet acknowledged by the broker (PUBACKs come in order):
    /// back to the outbox's front if the connection drops.
    inflight: Mutex<VecDeque<Msg>>,
    /// Retained messages, published again on every connection: topic and payload.
    retained: Mutex<Vec<(String, Vec<u8>)>>,
    wake: tokio::sync::Notify,
    connected: AtomicBool,
    dropped: AtomicU64,
    /// A refusal that retrying cannot mend (a wrong password): the run ends with it.
    fatal: Mutex<Option<String>>,
    /// The run is over: publish what is left, then disconnect.
    closing: AtomicBool,
}

/// A batch being gathered for one topic.
#[derive(Default)]
struct Batch {
    /// Serialised records, comma-separated.
    records: Vec<u8>,
    count: usize,
    /// The next batch number of this topic.
    next: u64,
}

/// The MQTT output.
pub struct MqttOutput {
    setup: MqttSetup,
    prefix: String,
    shared: Arc<Shared>,
    client: AsyncClient,
    names: Vec<String>,
    samples: Batch,
    estimate: Batch,
    results: Batch,
    raw: Batch,
    batch_started: Option<Instant>,
    /// Drops already told on `log`.
    dropped_told: u64,
    tasks: Vec<tokio::task::JoinHandle<()>>,
}

impl MqttOutput {
    /// Connects (in the background: the run starts at once) and publishes the retained
    /// status, session and schemas. Call within a tokio runtime.
    pub fn start(setup: MqttSetup) -> Result<MqttOutput, String> {
        check_bench(&setup.bench)?;
        let prefix = format!("{ROOT}/{}", setup.bench);
        let mut opts = options(
            &setup.url,
            format!("gyrobridge-{}-{}", setup.bench, std::process::id()),
            &setup.tls,
        )?;
        opts.set_last_will(LastWill::new(
            format!("{prefix}/status"),
            "offline",
            QoS::AtLeastOnce,
            true,
            None,
        ));
        if let Some((u, p)) = &setup.credentials {
            opts.set_credentials(u.clone(), p.clone());
        }
        let (client, eventloop) = AsyncClient::new(opts, 256);
        let shared = Arc::new(Shared {
            outbox: Mutex::new(VecDeque::new()),
            inflight: Mutex::new(VecDeque::new()),
            retained: Mutex::new(Vec::new()),
            wake: tokio::sync::Notify::new(),
            connected: AtomicBool::new(false),
            dropped: AtomicU64::new(0),
            fatal: Mutex::new(None),
            closing: AtomicBool::new(false),
        });
        let mut retained = vec![
            (format!("{prefix}/status"), b"online".to_vec()),
            (
                format!("{prefix}/session"),
                setup.session_json.clone().into_bytes(),
            ),
        ];
        for (topic, name, schema) in schemas() {
            let _ = name;
            retained.push((format!("{ROOT}/schema/{topic}"), schema.into_bytes()));
        }
        *shared.retained.lock().expect("not poisoned") = retained;
        let tasks = vec![
            tokio::spawn(connection(
                eventloop,
                shared.clone(),
                setup.url.clone(),
                setup
                    .commands
                    .clone()
                    .map(|c| (c, client.clone(), prefix.clone())),
            )),
            tokio::spawn(publisher(client.clone(), shared.clone())),
        ];
        Ok(MqttOutput {
            setup,
            prefix,
            shared,
            client,
            names: Vec::new(),
            samples: Batch::default(),
            estimate: Batch::default(),
            results: Batch::default(),
            raw: Batch::default(),
            batch_started: None,
            dropped_told: 0,
            tasks,
        })
    }

    /// The broker's refusal that ended the run, if it did.
    pub fn refused(&self) -> Option<String> {
        self.shared.fatal.lock().expect("not poisoned").clone()
    }

    /// Messages dropped from the outbox so far (the broker away longer than it holds).
    pub fn mqtt_dropped(&self) -> u64 {
        self.shared.dropped.load(Ordering::Relaxed)
    }

    /// Queues a message; past `buffer_s` of messages the oldest unretained ones go.
    fn queue(&self, topic: String, payload: Vec<u8>, retain: bool) {
        let now = Instant::now();
        let mut q = self.shared.outbox.lock().expect("not poisoned");
        let keep = Duration::from_secs_f64(self.setup.buffer_s.max(0.0));
        while q
            .front()
            .is_some_and(|m| !m.retain && now.duration_since(m.at) > keep)
        {
            q.pop_front();
            self.shared.dropped.fetch_add(1, Ordering::Relaxed);
        }
        q.push_back(Msg {
            topic,
            payload,
            retain,
            at: now,
        });
        drop(q);
        self.shared.wake.notify_one();
    }

    /// A retained message: kept for every reconnection, and queued now.
    fn retain(&self, topic: String, payload: Vec<u8>) {
        {
            let mut r = self.shared.retained.lock().expect("not poisoned");
            match r.iter_mut().find(|(t, _)| *t == topic) {
                Some(slot) => slot.1 = payload.clone(),
                None => r.push((topic.clone(), payload.clone())),
            }
        }
        // Unconnected: the connection publishes every retained message when it comes.
        if self.shared.connected.load(Ordering::Relaxed) {
            self.queue(topic, payload, true);
        }
    }

    fn add<T: serde::Serialize>(batch: &mut Batch, rec: &T) -> std::io::Result<()> {
        if batch.count > 0 {
            batch.records.push(b',');
        }
        serde_json::to_writer(&mut batch.records, rec).map_err(std::io::Error::other)?;
        batch.count += 1;
        Ok(())
    }

    /// Publishes the batches gathered (each topic's that has records).
    fn send_batches(&mut self) {
        self.batch_started = None;
        let run = self.setup.run_id;
        let bench = serde_json::to_string(&self.setup.bench).unwrap_or_default();
        let mut out = Vec::new();
        for (name, b) in [
            ("samples", &mut self.samples),
            ("estimate", &mut self.estimate),
            ("results", &mut self.results),
            ("raw", &mut self.raw),
        ] {
            if b.count == 0 {
                continue;
            }
            let mut payload = Vec::with_capacity(b.records.len() + 96);
            payload.extend_from_slice(
                format!(
                    "{{\"bench\":{bench},\"run\":{run},\"batch\":{},\"records\":[",
                    b.next
                )
                .as_bytes(),
            );
            payload.extend_from_slice(&b.records);
            payload.extend_from_slice(b"]}");
            b.next += 1;
            b.records.clear();
            b.count = 0;
            out.push((format!("{}/{name}", self.prefix), payload));
        }
        for (t, p) in out {
            self.queue(t, p, false);
        }
    }

    fn batched(&mut self) {
        let started = *self.batch_started.get_or_insert_with(Instant::now);
        if started.elapsed() >= Duration::from_millis(self.setup.batch_ms) {
            self.send_batches();
        }
    }
}

/// The schemas published under `gyrobridge/v1/schema/`: the record of each topic.
pub fn schemas() -> Vec<(&'static str, &'static str, String)> {
    use crate::pipeline::record::schema;
    vec![
        (
            "samples",
            "gyrobridge.Sample",
            schema::<SampleRecord<Named<'static, f64>>>(),
        ),
        (
            "estimate",
            "gyrobridge.Estimate",
            schema::<EstimateRecord<Named<'static, f64>>>(),
        ),
        ("results", "gyrobridge.Result", schema::<ResultRecord>()),
        ("raw", "gyrobridge.LinkRead", schema::<LinkReadRecord>()),
        (
            "stats",
            "gyrobridge.Stats",
            schema::<crate::pipeline::RunStats>(),
        ),
        ("log", "gyrobridge.Log", schema::<LogRecord<'static>>()),
    ]
}

impl Output for MqttOutput {
    fn event(&mut self, ev: &Event<'_>) -> std::io::Result<()> {
        if let Some(e) = self.shared.fatal.lock().expect("not poisoned").clone() {
            return Err(std::io::Error::other(e));
        }
        match *ev {
            Event::LinkRead {
                rx_ns,
                now_s,
                bytes,
            } if self.setup.raw => {
                let r = LinkReadRecord {
                    rx_ns,
                    now_s,
                    data_b64: Some(base64::engine::general_purpose::STANDARD.encode(bytes)),
                    frames: None,
                };
                Self::add(&mut self.raw, &r)?;
                self.batched();
            }
            Event::Board(b) => {
                self.names = b.channels.iter().map(|c| c.name.clone()).collect();
                let json = serde_json::to_vec(b).map_err(std::io::Error::other)?;
                self.retain(format!("{}/board", self.prefix), json);
            }
            Event::Sample(s) => {
                let names = &self.names;
                let named = |v| Named { names, values: v };
                Self::add(&mut self.samples, &SampleRecord::of(s, named))?;
                if let Some(e) = &s.estimate {
                    let rec = EstimateRecord {
                        seq: s.seq,
                        host_time_ns: s.host_time_ns,
                        estimate: EstimateFields::of(e, named),
                    };
                    Self::add(&mut self.estimate, &rec)?;
                }
                self.batched();
            }
            Event::Result { result, .. } => {
                Self::add(&mut self.results, &ResultRecord::of(result))?;
                self.batched();
            }
            Event::Stats { t_ns, stats, .. } => {
                let mut v = serde_json::to_value(stats).map_err(std::io::Error::other)?;
                let dropped = self.mqtt_dropped();
                if let Some(o) = v.as_object_mut() {
                    o.insert("mqtt_dropped".into(), dropped.into());
                    o.insert("t_ns".into(), t_ns.into());
                }
                if dropped > self.dropped_told {
                    let text = format!(
                        "mqtt: {} messages dropped (the broker away longer than --mqtt-buffer-s {} s holds), {dropped} in all",
                        dropped - self.dropped_told,
                        self.setup.buffer_s
                    );
                    self.dropped_told = dropped;
                    tracing::warn!("{text}");
                    let log = serde_json::json!({ "t_ns": t_ns, "text": text });
                    self.queue(
                        format!("{}/log", self.prefix),
                        log.to_string().into_bytes(),
                        false,
                    );
                }
                self.queue(
                    format!("{}/stats", self.prefix),
                    v.to_string().into_bytes(),
                    false,
                );
            }
            Event::Notice { t_ns, .. } | Event::LinkLost { t_ns, .. } | Event::LinkUp { t_ns } => {
                if let Some(text) = ev.log_text() {
                    let log = serde_json::json!({ "t_ns": t_ns, "text": text });
                    self.queue(
                        format!("{}/log", self.prefix),
                        log.to_string().into_bytes(),
                        false,
                    );
                }
            }
            Event::LinkRead { .. } | Event::CanFrame { .. } => {}
        }
        Ok(())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.send_batches();
        Ok(())
    }

    fn finish(&mut self) -> std::io::Result<()> {
        self.send_batches();
        self.retain(format!("{}/status", self.prefix), b"offline".to_vec());
        self.shared.closing.store(true, Ordering::Relaxed);
        self.shared.wake.notify_one();
        Ok(())
    }

    fn dropped(&self) -> u64 {
        self.mqtt_dropped()
    }
}

impl MqttOutput {
    /// After the run: waits up to `wait` for the outbox to reach the broker, then
    /// disconnects. Returns the messages left unsent.
    pub async fn close(mut self, wait: Duration) -> usize {
        let until = Instant::now() + wait;
        loop {
            let left = self.shared.outbox.lock().expect("not poisoned").len()
                + self.shared.inflight.lock().expect("not poisoned").len();
            if left == 0 || Instant::now() >= until {
                break;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        // A command's answer (the stop that ended the run) is published from a task of its
        // own: a moment for it before the disconnect.
        tokio::time::sleep(Duration::from_millis(150)).await;
        let _ = self.client.disconnect().await;
        tokio::time::sleep(Duration::from_millis(100)).await;
        for t in self.tasks.drain(..) {
            t.abort();
        }
        self.shared.outbox.lock().expect("not poisoned").len()
            + self.shared.inflight.lock().expect("not poisoned").len()
    }
}

/// Publishes the outbox in order while connected.
async fn publisher(client: AsyncClient, shared: Arc<Shared>) {
    loop {
        let next = if shared.connected.load(Ordering::Relaxed) {
            shared.outbox.lock().expect("not poisoned").pop_front()
        } else {
            None
        };
        let Some(m) = next else {
            // Woken by a new message or a (re)connection; a poll at least every 50 ms.
            let _ = tokio::time::timeout(Duration::from_millis(50), shared.wake.notified()).await;
            continue;
        };
        let (topic, payload, retain) = (m.topic.clone(), m.payload.clone(), m.retain);
        shared.inflight.lock().expect("not poisoned").push_back(m);
        if client
            .publish(topic, QoS::AtLeastOnce, retain, payload)
            .await
            .is_err()
        {
            return;
        }
    }
}

/// Drives the connection: reconnects with backoff (50 ms doubling to 2 s), republishes the
/// retained messages on every connection, and ends the run on a refusal that retrying
/// cannot mend.
async fn connection(
    mut eventloop: rumqttc::v5::EventLoop,
    shared: Arc<Shared>,
    url: String,
    commands: Option<(crate::pipeline::control::Controller, AsyncClient, String)>,
) {
    let mut wait = Duration::from_millis(50);
    let mut ever = false;
    loop {
        match eventloop.poll().await {
            Ok(MqttEvent::Incoming(Packet::Publish(p))) => {
                if let Some((c, client, prefix)) = &commands {
                    command(c, client, prefix, &p);
                }
            }
            Ok(MqttEvent::Incoming(Packet::ConnAck(_))) => {
                wait = Duration::from_millis(50);
                if let Some((_, client, prefix)) = &commands {
                    // Asked afresh on every connection (the session is never resumed).
                    let _ = client.try_subscribe(format!("{prefix}/cmd/+"), QoS::AtLeastOnce);
                }
                if ever {
                    tracing::info!("{url}: connected again");
                }
                ever = true;
                let retained = shared.retained.lock().expect("not poisoned").clone();
                let mut q = shared.outbox.lock().expect("not poisoned");
                for (topic, payload) in retained.into_iter().rev() {
                    q.push_front(Msg {
                        topic,
                        payload,
                        retain: true,
                        at: Instant::now(),
                    });
                }
                drop(q);
                shared.connected.store(true, Ordering::Relaxed);
                shared.wake.notify_one();
            }
            Ok(MqttEvent::Incoming(Packet::PubAck(..))) => {
                shared.inflight.lock().expect("not poisoned").pop_front();
            }
            Ok(_) => {}
            Err(e) => {
                shared.connected.store(false, Ordering::Relaxed);
                // What the broker did not acknowledge is published again, in order (the
                // client's own copies go with its session, which is never resumed).
                {
                    let mut q = shared.outbox.lock().expect("not poisoned");
                    let mut inflight = shared.inflight.lock().expect("not poisoned");
                    while let Some(m) = inflight.pop_back() {
                        q.push_front(m);
                    }
                }
                if let Some(why) = fatal(&url, &e) {
                    *shared.fatal.lock().expect("not poisoned") = Some(why);
                    return;
                }
                if shared.closing.load(Ordering::Relaxed)
                    && matches!(e, ConnectionError::RequestsDone)
                {
                    return;
                }
                tracing::debug!("{url}: {e}; connecting again in {wait:?}");
                tokio::time::sleep(wait).await;
                wait = (wait * 2).min(Duration::from_secs(2));
            }
        }
    }
}

/// The request of a command topic's last level (`rate` is set_rate, `zero-rate` zero_rate,
/// `reset` reset_estimator), from its JSON payload.
pub fn command_request(name: &str, payload: &[u8]) -> Result<Request, String> {
    let as_request = match name {
        "start" | "stop" => name,
        "rate" => "set_rate",
        "zero-rate" => "zero_rate",
        "reset" => "reset_estimator",
        _ => {
            return Err(format!(
                "no command {name:?} (start, stop, rate, zero-rate, reset)"
            ));
        }
    };
    Request::from_json(as_request, payload)
}

/// A command from the broker: sent to the run, answered on its response topic (MQTT 5), or
/// else on `<topic>/ack`, with its correlation data, once the run (the board) answers.
fn command(
    c: &crate::pipeline::control::Controller,
    client: &AsyncClient,
    prefix: &str,
    p: &Publish,
) {
    let topic = String::from_utf8_lossy(&p.topic).to_string();
    let Some(name) = topic.strip_prefix(&format!("{prefix}/cmd/")) else {
        return;
    };
    let props = p.properties.clone().unwrap_or_default();
    let reply_to = props
        .response_topic
        .unwrap_or_else(|| format!("{topic}/ack"));
    let out = PublishProperties {
        correlation_data: props.correlation_data,
        content_type: Some("application/json".into()),
        ..Default::default()
    };
    let request = command_request(name, &p.payload);
    let (c, client) = (c.clone(), client.clone());
    tokio::spawn(async move {
        let reply = match request {
            Ok(r) => c.call(r).await,
            Err(e) => crate::pipeline::control::Reply::failed(e),
        };
        let body = serde_json::to_vec(&reply).unwrap_or_default();
        let _ = client
            .publish_with_properties(reply_to, QoS::AtLeastOnce, false, body, out)
            .await;
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn broker_urls_and_bench_names_are_checked() {
        assert_eq!(
            parse_url("mqtt://localhost").unwrap(),
            ("localhost".into(), 1883, false)
        );
        assert_eq!(
            parse_url("mqtt://10.0.0.2:1884/").unwrap(),
            ("10.0.0.2".into(), 1884, false)
        );
        assert_eq!(
            parse_url("mqtt://[::1]:9").unwrap(),
            ("::1".into(), 9, false)
        );
        assert_eq!(
            parse_url("mqtts://lab").unwrap(),
            ("lab".into(), 8883, true)
        );
        assert!(parse_url("http://x").unwrap_err().contains("mqtts://"));
        let e = options("mqtts://lab", "c".into(), &Tls::default()).unwrap_err();
        assert!(e.contains("--mqtt-ca"), "{e}");
        assert!(parse_url("mqtt://x:port").unwrap_err().contains("port"));
        assert!(check_bench("rack-3").is_ok());
        assert!(
            check_bench("a/b").is_err() && check_bench("").is_err() && check_bench("#").is_err()
        );
    }
}
