//! A lab on a broker: a real Mosquitto started by each test (a free loopback port, its own
//! directory), sim -> `run --mqtt` -> `collect`, and the broker going away mid-run.
//! Needs the `mosquitto` binary (Debian package `mosquitto`; `.ci/run` installs it).

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

mod common;
use common::bin;

/// A Mosquitto of our own: persistent (a restart keeps the collector's session and what is
/// queued for it), loopback only. `user root`: started as root it would switch to its own
/// user, which cannot write our directory (as any other user the line is ignored).
struct Broker {
    child: Option<Child>,
    port: u16,
    conf: PathBuf,
}

impl Broker {
    fn start(dir: &Path) -> Broker {
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let conf = dir.join("mosquitto.conf");
        std::fs::write(
            &conf,
            format!(
                "listener {port} 127.0.0.1\nuser root\nallow_anonymous true\npersistence true\npersistence_location {}/\nmax_queued_messages 0\nautosave_interval 1\n",
                dir.display()
            ),
        )
        .unwrap();
        let mut b = Broker {
            child: None,
            port,
            conf,
        };
        b.up();
        b
    }

    /// Starts the broker and waits until it takes connections.
    fn up(&mut self) {
        let child = Command::new("mosquitto")
            .arg("-c")
            .arg(&self.conf)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("mosquitto (Debian package mosquitto) must be installed for these tests");
        self.child = Some(child);
        let t0 = Instant::now();
        while std::net::TcpStream::connect(("127.0.0.1", self.port)).is_err() {
            assert!(
                t0.elapsed() < Duration::from_secs(10),
                "mosquitto did not start"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Stops it as a service manager does (SIGTERM: it saves its state).
    fn down(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = Command::new("kill")
                .arg("-TERM")
                .arg(c.id().to_string())
                .status();
            let _ = c.wait();
        }
    }

    fn url(&self) -> String {
        format!("mqtt://127.0.0.1:{}", self.port)
    }
}

impl Drop for Broker {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn collector(b: &Broker, dir: &Path, seconds: f64) -> Child {
    bin()
        .args(["collect", "--mqtt", &b.url(), "--json", "--seconds"])
        .arg(seconds.to_string())
        .arg("--client-id")
        .arg(format!("collect-{}", b.port))
        .arg("--record")
        .arg(dir)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn replay_lines(path: &Path) -> Vec<String> {
    let out = bin().arg("replay").arg(path).output().unwrap();
    common::assert_ok(&out);
    String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(String::from)
        .collect()
}

fn collected(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    v.sort();
    v
}

/// `run --mqtt --mqtt-raw --record` for `seconds` against a fresh simulator; returns the
/// bridge's child (stderr piped) and its own recording.
fn bench(
    dir: &Path,
    b: &Broker,
    name: &str,
    seconds: f64,
    extra: &[&str],
) -> (Child, PathBuf, Child) {
    let link = dir.join(format!("{name}.link"));
    let sim = common::sim(
        "uart",
        &link,
        &["--rate", "1000", "--seed", "5"],
        Stdio::null(),
    );
    let own = dir.join(format!("{name}-own.mcap"));
    let run = bin()
        .args(["run", "--uart"])
        .arg(&link)
        .args([
            "--quiet",
            "--output",
            "/dev/null",
            "--mqtt-raw",
            "--bench",
            name,
        ])
        .args([
            "--mqtt",
            &b.url(),
            "--seconds",
            &seconds.to_string(),
            "--record",
        ])
        .arg(&own)
        .args(extra)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    (run, own, sim)
}

fn finish(c: Child) -> (String, String) {
    let out = c.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(out.status.success(), "{err}");
    (String::from_utf8_lossy(&out.stdout).to_string(), err)
}

#[test]
fn a_collected_session_replays_exactly_as_the_bridges_own_recording() {
    let dir = tempfile::tempdir().unwrap();
    let broker = Broker::start(dir.path());
    let out = dir.path().join("lab");
    let col = collector(&broker, &out, 7.0);
    std::thread::sleep(Duration::from_millis(800));
    let (run, own, mut sim) = bench(dir.path(), &broker, "rack-1", 3.0, &[]);
    finish(run);
    let _ = sim.wait();
    let (json, err) = finish(col);
    let files = collected(&out);
    assert_eq!(files.len(), 1, "{files:?}\n{err}");
    let a = replay_lines(&own);
    let b = replay_lines(&files[0]);
    assert!(a.len() >= 2900, "{}", a.len());
    assert_eq!(a, b, "the collected session replays as the bridge's own");
    let counts: serde_json::Value = serde_json::from_str(json.trim()).unwrap();
    let c = &counts["rack-1"];
    assert_eq!(c["gaps"], 0, "{counts}");
    assert_eq!(c["status"], "offline", "a clean end says offline: {counts}");
    assert!(err.contains("rack-1"), "the table names the bench: {err}");
    // `info` reads it as a session of its own.
    let info = bin().arg("info").arg(&files[0]).output().unwrap();
    common::assert_ok(&info);
    assert!(String::from_utf8_lossy(&info.stdout).contains("SIM-0001"));
}

#[test]
fn the_outbox_rides_out_a_broker_restart_and_counts_what_it_cannot_hold() {
    let dir = tempfile::tempdir().unwrap();
    let mut broker = Broker::start(dir.path());
    let out = dir.path().join("lab");
    let col = collector(&broker, &out, 24.0);
    std::thread::sleep(Duration::from_millis(800));
    // Bench a holds 60 s; bench b only 2 s: a 10 s outage costs b its oldest batches.
    let (run_a, own_a, mut sim_a) = bench(dir.path(), &broker, "a", 16.0, &[]);
    let (run_b, own_b, mut sim_b) =
        bench(dir.path(), &broker, "b", 16.0, &["--mqtt-buffer-s", "2"]);
    std::thread::sleep(Duration::from_secs(3));
    broker.down();
    std::thread::sleep(Duration::from_secs(10));
    broker.up();
    let (_, err_a) = finish(run_a);
    let (_, err_b) = finish(run_b);
    let _ = (sim_a.wait(), sim_b.wait());
    let (json, err) = finish(col);
    let counts: serde_json::Value = serde_json::from_str(json.trim()).unwrap();
    // Bench a: every sample there, no batch missing.
    let files = collected(&out);
    let of = |name: &str| {
        files
            .iter()
            .find(|p| {
                p.file_name()
                    .unwrap()
                    .to_string_lossy()
                    .starts_with(&format!("{name}-"))
            })
            .unwrap_or_else(|| panic!("no session of {name}: {files:?}\n{err}"))
            .clone()
    };
    assert_eq!(counts["a"]["gaps"], 0, "{counts}\n{err}");
    assert_eq!(
        replay_lines(&own_a),
        replay_lines(&of("a")),
        "bench a's outbox held the outage: {err_a}"
    );
    // Bench b: the drop counted by the bridge and the gap by the collector; what arrived is
    // the bridge's own samples, unchanged.
    assert!(
        err_b.contains("messages dropped while the broker was away"),
        "{err_b}"
    );
    assert!(
        counts["b"]["batches_lost"].as_u64().unwrap() > 0,
        "{counts}"
    );
    let own: Vec<String> = replay_lines(&own_b);
    let got = replay_lines(&of("b"));
    assert!(
        got.len() < own.len() && got.len() > own.len() / 4,
        "{} of {}",
        got.len(),
        own.len()
    );
    let seq = |l: &String| {
        serde_json::from_str::<serde_json::Value>(l).unwrap()["seq"]
            .as_u64()
            .unwrap()
    };
    let own_seqs: std::collections::HashSet<u64> = own.iter().map(seq).collect();
    assert!(got.iter().all(|l| own_seqs.contains(&seq(l))));
}
