//! `gyrobridge collect`: every bench on an MQTT broker recorded, one session file per bench
//! and run.
//!
//! Each bench publishes its run's metadata (`session`, retained) and, with `run --mqtt-raw`,
//! its link reads in numbered batches (`raw`). The collector plays the reads of each bench
//! through the same pipeline `replay` uses into a session recorder, so the file holds the
//! same channels and metadata as `run --record` and `info`, `replay`, `export` and `allan`
//! work on it unchanged. Batch numbers are accounted per bench and run as sequence numbers
//! are on a serial link: a duplicate (QoS 1 redelivery) is dropped, a gap counted and told.

use crate::pipeline::{Event, Output, Processor};
use crate::session::{McapRecorder, SessionMeta};
use crate::sink::mqtt::ROOT;
use anyhow::Context;
use base64::Engine as _;
use clap::Args;
use rumqttc::v5::mqttbytes::QoS;
use rumqttc::v5::mqttbytes::v5::{Packet, Publish};
use rumqttc::v5::{AsyncClient, Event as MqttEvent};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// `collect` arguments.
#[derive(Args, Debug)]
pub struct CollectArgs {
    /// The broker: `mqtt://HOST[:PORT]` or `mqtts://HOST[:PORT]` (with --mqtt-ca).
    #[arg(long, value_name = "URL")]
    pub mqtt: String,
    /// Record only the benches whose name matches (`*` matches any run of characters:
    /// `rack-*`); default every bench.
    #[arg(long, value_name = "PATTERN", default_value = "*")]
    pub bench: String,
    /// Write the sessions here: `<bench>-<run>.mcap`, one per bench and run.
    #[arg(long, value_name = "DIR")]
    pub record: PathBuf,
    /// End after this long, s (default: at Ctrl-C or SIGTERM).
    #[arg(long, value_name = "S", value_parser = super::values::time_s)]
    pub seconds: Option<f64>,
    /// The collector's MQTT client id: the broker keeps its subscription and queues its
    /// messages while it is away (a persistent session); give each collector its own.
    #[arg(long, value_name = "ID", default_value = "gyrobridge-collect")]
    pub client_id: String,
    /// User name for the broker; the password from GYROBRIDGE_MQTT_PASSWORD.
    #[arg(long, value_name = "USER")]
    pub mqtt_user: Option<String>,
    /// With an mqtts:// broker: the CA that signed its certificate (PEM).
    #[arg(long, value_name = "FILE")]
    pub mqtt_ca: Option<PathBuf>,
    /// With an mqtts:// broker that asks for one: this client's certificate (PEM).
    #[arg(long, value_name = "FILE", requires = "mqtt_key")]
    pub mqtt_cert: Option<PathBuf>,
    /// The key of --mqtt-cert (PEM).
    #[arg(long, value_name = "FILE", requires = "mqtt_cert")]
    pub mqtt_key: Option<PathBuf>,
    /// Print the final per-bench counts as one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// End once every bench seen has said `offline` (for a CI job or a test batch: each
    /// bench's `offline` comes after its last batch, so everything it sent is recorded).
    #[arg(long)]
    pub until_offline: bool,
}

/// One bench as the collector sees it.
#[derive(Default)]
struct Bench {
    status: String,
    /// The run's metadata (with its `run` id), from the retained `session` topic.
    meta: Option<(u64, SessionMeta)>,
    /// The session being written: its run, the recorder and the pipeline feeding it.
    rec: Option<Recording>,
    /// Raw batches of a run whose metadata has not come yet.
    waiting: Vec<(u64, u64, serde_json::Value)>,
    /// Counts over every run.
    duplicates: u64,
    gaps: u64,
    batches_lost: u64,
    samples: u64,
    isolated: Vec<usize>,
    rate_hz: f64,
    last_seen: Option<Instant>,
    files: Vec<PathBuf>,
}

struct Recording {
    run: u64,
    recorder: McapRecorder<std::io::BufWriter<std::fs::File>>,
    processor: Processor,
    next_batch: u64,
    t0: Instant,
}

/// Whether `name` matches `pattern` (`*`: any run of characters).
pub fn matches(pattern: &str, name: &str) -> bool {
    let parts: Vec<&str> = pattern.split('*').collect();
    if parts.len() == 1 {
        return pattern == name;
    }
    let (first, last) = (parts[0], parts[parts.len() - 1]);
    if !name.starts_with(first) || name.len() < first.len() + last.len() {
        return false;
    }
    let mut rest = &name[first.len()..name.len() - last.len()];
    if !name.ends_with(last) {
        return false;
    }
    for p in &parts[1..parts.len() - 1] {
        match rest.find(p) {
            Some(i) => rest = &rest[i + p.len()..],
            None => return false,
        }
    }
    true
}

impl Bench {
    /// A raw batch: its reads through the pipeline into this run's session.
    fn raw(
        &mut self,
        name: &str,
        dir: &Path,
        run: u64,
        batch: u64,
        v: serde_json::Value,
    ) -> anyhow::Result<()> {
        let meta = match &self.meta {
            Some((r, m)) if *r == run => m.clone(),
            _ => {
                self.hold(run, batch, v);
                return Ok(());
            }
        };
        if self.rec.as_ref().is_none_or(|r| r.run != run) {
            self.finish();
            let meta = &meta;
            let path = dir.join(format!("{name}-{run}.mcap"));
            let recorder = McapRecorder::create_free(&path, meta)
                .with_context(|| format!("{}", path.display()))?;
            let opts = super::replay::options(meta, None)?;
            let mut processor = Processor::new(&opts);
            processor.bridge.begin(0.0);
            processor.bridge.output().clear();
            eprintln!(
                "gyrobridge collect: {name}: run {run}: recording {}",
                recorder.path.display()
            );
            self.files.push(recorder.path.clone());
            self.rec = Some(Recording {
                run,
                recorder,
                processor,
                next_batch: 0,
                t0: Instant::now(),
            });
        }
        let r = self.rec.as_mut().expect("just made");
        if batch < r.next_batch {
            self.duplicates += 1;
            return Ok(());
        }
        if batch > r.next_batch {
            let lost = batch - r.next_batch;
            self.gaps += 1;
            self.batches_lost += lost;
            eprintln!(
                "gyrobridge collect: {name}: {lost} raw batches missing before batch {batch} (lost on the way; the session has a gap)"
            );
        }
        r.next_batch = batch + 1;
        let records = v["records"].as_array().cloned().unwrap_or_default();
        for rec in records {
            let rx_ns = rec["rx_ns"].as_i64().unwrap_or(0);
            let now_s = rec["now_s"].as_f64().unwrap_or(0.0);
            let Some(data) = rec["data_b64"]
                .as_str()
                .and_then(|s| base64::engine::general_purpose::STANDARD.decode(s).ok())
            else {
                continue;
            };
            r.recorder.event(&Event::LinkRead {
                rx_ns,
                now_s,
                bytes: &data,
            })?;
            r.processor.receive(&data, rx_ns, now_s, &mut r.recorder);
            r.processor.bridge.output().clear();
            if let Some(e) = r.processor.live.output_error.take() {
                return Err(e).with_context(|| format!("{}", r.recorder.path.display()));
            }
        }
        self.samples = r.processor.bridge.samples();
        Ok(())
    }

    fn hold(&mut self, run: u64, batch: u64, v: serde_json::Value) {
        if self.waiting.len() < 10_000 {
            self.waiting.push((run, batch, v));
        }
    }

    /// The session of the run before: its final statistics, and the file finished.
    fn finish(&mut self) {
        if let Some(mut r) = self.rec.take() {
            let st = r
                .processor
                .stats(r.t0.elapsed().as_secs_f64(), self.rate_hz);
            let _ = r.recorder.event(&Event::Stats {
                t_ns: crate::pipeline::host_now_ns(),
                stats: &st,
                last: true,
            });
            if let Err(e) = McapRecorder::finish(&mut r.recorder) {
                eprintln!("gyrobridge collect: {}: {e}", r.recorder.path.display());
            }
        }
    }
}

/// The table of benches.
fn table(benches: &BTreeMap<String, Bench>) -> String {
    let mut s = format!(
        "{:<16} {:<8} {:>9} {:>10} {:>6} {:>10} {:>9}\n",
        "bench", "status", "rate Hz", "samples", "gaps", "isolated", "last seen"
    );
    for (name, b) in benches {
        let seen = b.last_seen.map_or("-".to_string(), |t| {
            format!("{:.1} s", t.elapsed().as_secs_f64())
        });
        let iso = if b.isolated.is_empty() {
            "-".to_string()
        } else {
            b.isolated
                .iter()
                .map(|i| format!("g{i}"))
                .collect::<Vec<_>>()
                .join(",")
        };
        s.push_str(&format!(
            "{:<16} {:<8} {:>9.1} {:>10} {:>6} {:>10} {:>9}\n",
            name, b.status, b.rate_hz, b.samples, b.gaps, iso, seen
        ));
    }
    s
}

/// One message from the broker: the bench it is from updated (its status, session, stats;
/// its raw batches recorded); `true` when `--until-offline` is met.
fn on_publish(
    a: &CollectArgs,
    benches: &mut BTreeMap<String, Bench>,
    p: &Publish,
) -> anyhow::Result<bool> {
    let topic = String::from_utf8_lossy(&p.topic).to_string();
    let Some(rest) = topic.strip_prefix(&format!("{ROOT}/")) else {
        return Ok(false);
    };
    let Some((name, kind)) = rest.split_once('/') else {
        return Ok(false);
    };
    if name == "schema" || !matches(&a.bench, name) {
        return Ok(false);
    }
    let b = benches.entry(name.to_string()).or_default();
    b.last_seen = Some(Instant::now());
    match kind {
        "status" => {
            b.status = String::from_utf8_lossy(&p.payload).to_string();
            if a.until_offline
                && benches
                    .values()
                    .all(|b| b.status == "offline" && b.meta.is_some())
            {
                return Ok(true);
            }
        }
        "session" | "raw" => {
            let v: serde_json::Value = match serde_json::from_slice(&p.payload) {
                Ok(v) => v,
                Err(e) => {
                    eprintln!("gyrobridge collect: {name}: {kind}: not JSON: {e}");
                    return Ok(false);
                }
            };
            let run = v["run"].as_u64().unwrap_or(0);
            if kind == "raw" {
                let batch = v["batch"].as_u64().unwrap_or(0);
                b.raw(name, &a.record, run, batch, v)?;
                return Ok(false);
            }
            match serde_json::from_value::<SessionMeta>(v) {
                Ok(m) => {
                    b.meta = Some((run, m));
                    for (r, n, v) in std::mem::take(&mut b.waiting) {
                        b.raw(name, &a.record, r, n, v)?;
                    }
                }
                Err(e) => eprintln!("gyrobridge collect: {name}: session: {e}"),
            }
        }
        "stats" => {
            if let Ok(v) = serde_json::from_slice::<serde_json::Value>(&p.payload) {
                b.rate_hz = v["rate_hz"].as_f64().unwrap_or(0.0);
                b.isolated = v["gyros_isolated"]
                    .as_array()
                    .map(|x| {
                        x.iter()
                            .filter_map(|i| i.as_u64())
                            .map(|i| i as usize)
                            .collect()
                    })
                    .unwrap_or_default();
            }
        }
        _ => {}
    }
    Ok(false)
}

/// The broker connection `collect` asks for: a session the broker keeps (and queues for)
/// for a day while the collector is away, TLS and credentials as given.
fn broker_options(a: &CollectArgs) -> anyhow::Result<rumqttc::v5::MqttOptions> {
    let tls = crate::sink::mqtt::Tls {
        ca: a.mqtt_ca.clone(),
        cert: a.mqtt_cert.clone(),
        key: a.mqtt_key.clone(),
    };
    let mut opts = crate::sink::mqtt::options(&a.mqtt, a.client_id.clone(), &tls)
        .map_err(anyhow::Error::msg)?;
    opts.set_clean_start(false);
    // The broker keeps the subscription and queues messages for a day while we are away.
    opts.set_session_expiry_interval(Some(24 * 3600));
    if let Some(u) = &a.mqtt_user {
        let p = std::env::var("GYROBRIDGE_MQTT_PASSWORD").map_err(|_| {
            anyhow::anyhow!("--mqtt-user {u}: give the password in GYROBRIDGE_MQTT_PASSWORD")
        })?;
        opts.set_credentials(u.clone(), p);
    }
    Ok(opts)
}

/// Runs `collect`.
pub async fn main(a: CollectArgs) -> anyhow::Result<()> {
    let opts = broker_options(&a)?;
    std::fs::create_dir_all(&a.record)
        .with_context(|| format!("--record {}", a.record.display()))?;
    let (client, mut eventloop) = AsyncClient::new(opts, 64);
    let mut shutdown = super::shutdown_on_signals();
    let deadline = a
        .seconds
        .map(|s| Instant::now() + Duration::from_secs_f64(s));
    let mut benches: BTreeMap<String, Bench> = BTreeMap::new();
    let tty = {
        use std::io::IsTerminal;
        std::io::stderr().is_terminal()
    };
    let mut next_table = Instant::now() + Duration::from_secs(2);
    let mut wait = Duration::from_millis(50);
    loop {
        let until = deadline.unwrap_or_else(|| Instant::now() + Duration::from_secs(3600));
        let ev = tokio::select! {
            ev = eventloop.poll() => ev,
            _ = shutdown.changed() => break,
            _ = tokio::time::sleep_until(until.into()) => break,
        };
        match ev {
            Ok(MqttEvent::Incoming(Packet::ConnAck(_))) => {
                wait = Duration::from_millis(50);
                client
                    .subscribe(format!("{ROOT}/+/#"), QoS::AtLeastOnce)
                    .await
                    .context("subscribe")?;
                eprintln!(
                    "gyrobridge collect: connected to {}, subscribed to {ROOT}/+/#",
                    a.mqtt
                );
            }
            Ok(MqttEvent::Incoming(Packet::Publish(p))) => {
                if on_publish(&a, &mut benches, &p)? {
                    break;
                }
            }
            Ok(_) => {}
            Err(e) => {
                if let Some(why) = crate::sink::mqtt::fatal(&a.mqtt, &e) {
                    anyhow::bail!("{why}");
                }
                eprintln!(
                    "gyrobridge collect: {}: {e}; connecting again in {wait:?}",
                    a.mqtt
                );
                tokio::time::sleep(wait).await;
                wait = (wait * 2).min(Duration::from_secs(2));
            }
        }
        if Instant::now() >= next_table {
            next_table = Instant::now() + Duration::from_secs(if tty { 2 } else { 10 });
            let t = table(&benches);
            if tty {
                eprint!("\x1b[2J\x1b[H{t}");
            } else {
                eprint!("{t}");
            }
        }
    }
    let _ = client.disconnect().await;
    for b in benches.values_mut() {
        b.finish();
    }
    eprint!("{}", table(&benches));
    if a.json {
        let v: serde_json::Map<String, serde_json::Value> = benches
            .iter()
            .map(|(n, b)| {
                (
                    n.clone(),
                    serde_json::json!({
                        "status": b.status, "samples": b.samples, "gaps": b.gaps,
                        "batches_lost": b.batches_lost, "duplicates": b.duplicates,
                        "files": b.files,
                    }),
                )
            })
            .collect();
        let mut out = std::io::stdout();
        writeln!(out, "{}", serde_json::Value::Object(v))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::matches;

    #[test]
    fn bench_patterns_match_names() {
        assert!(matches("*", "rack-1"));
        assert!(matches("rack-*", "rack-1"));
        assert!(!matches("rack-*", "chamber-1"));
        assert!(matches("*-1", "rack-1"));
        assert!(matches("r*k*1", "rack-1"));
        assert!(matches("b1", "b1") && !matches("b1", "b10"));
    }
}
