//! The terminal dashboard (`run --tui`) in a real terminal: tmux, 80 x 24, as a person at a
//! bench (or over ssh) sees it. Needs `tmux` (installed by .ci/run).

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

mod common;

/// A tmux server of its own (`-L`), so the test touches no one's sessions.
struct Tmux {
    socket: String,
}

impl Tmux {
    /// A server of its own named after `what`, running the gyrobridge binary with `args` in
    /// an 80 x 24 pane; the command's exit status goes to the file `status`.
    fn start(what: &str, args: &str, status: &Path) -> Tmux {
        let tmux = Tmux {
            socket: format!("gyrobridge-{what}-{}", std::process::id()),
        };
        let cmd = format!(
            "{} {args}; echo $? > {}",
            env!("CARGO_BIN_EXE_gyrobridge"),
            status.display()
        );
        let st = tmux
            .cmd()
            .args([
                "new-session",
                "-d",
                "-s",
                "bench",
                "-x",
                "80",
                "-y",
                "24",
                &cmd,
            ])
            .status()
            .unwrap();
        assert!(st.success());
        tmux
    }

    /// Presses `q` in the pane; returns the command's exit status (waits up to 10 s for it).
    fn quit(&self, status: &Path) -> String {
        let st = self
            .cmd()
            .args(["send-keys", "-t", "bench", "q"])
            .status()
            .unwrap();
        assert!(st.success());
        let t0 = Instant::now();
        while !std::fs::read_to_string(status).is_ok_and(|s| s.ends_with('\n'))
            && t0.elapsed() < Duration::from_secs(10)
        {
            std::thread::sleep(Duration::from_millis(50));
        }
        std::fs::read_to_string(status)
            .expect("the command ended after q")
            .trim()
            .to_string()
    }

    fn cmd(&self) -> Command {
        assert!(
            Command::new("tmux").arg("-V").output().is_ok(),
            "tmux not found: install it (apt-get install tmux; .ci/run does)"
        );
        let mut c = Command::new("tmux");
        c.args(["-L", &self.socket]);
        c
    }

    fn capture(&self) -> String {
        let out = self
            .cmd()
            .args(["capture-pane", "-p", "-t", "bench"])
            .output()
            .unwrap();
        String::from_utf8_lossy(&out.stdout).into_owned()
    }

    /// Waits up to `within` for the screen to satisfy `ok`; returns it and when it did.
    fn wait(&self, within: Duration, ok: impl Fn(&str) -> bool) -> (String, Option<Instant>) {
        let t0 = Instant::now();
        let mut screen = String::new();
        while t0.elapsed() < within {
            screen = self.capture();
            if ok(&screen) {
                return (screen, Some(Instant::now()));
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        (screen, None)
    }
}

impl Drop for Tmux {
    fn drop(&mut self) {
        let _ = self.cmd().arg("kill-server").stderr(Stdio::null()).status();
    }
}

#[test]
fn the_dashboard_shows_every_gyro_the_link_and_an_isolation_and_q_finishes_the_recording() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("gyro0");
    let session = dir.path().join("bench.mcap");
    let done = dir.path().join("exit-status");
    // Gyro 1 freezes 4 s in, for 3 s.
    let mut sim = common::sim(
        "uart",
        &link,
        &["--rate", "500", "--seed", "3", "--fault", "stuck@4+3:1"],
        Stdio::null(),
    );
    // The bridge in an 80 x 24 terminal; its exit status written where the test can see it.
    let tmux = Tmux::start(
        "tui",
        &format!(
            "run --uart {} --tui --record {}",
            link.display(),
            session.display()
        ),
        &done,
    );
    // The first sample on the screen: board time about 0.
    let (screen, first) = tmux.wait(Duration::from_secs(5), |s| s.contains("healthy"));
    let first = first.unwrap_or_else(|| panic!("no sample shown:\n{screen}"));
    // Every gyro row, the fused rate and the link line.
    let (screen, seen) = tmux.wait(Duration::from_secs(3), |s| {
        s.contains("g0 ") && s.contains("g1 ") && s.contains("g2 ") && s.contains("reconnects 0")
    });
    assert!(seen.is_some(), "no gyro rows and link line:\n{screen}");
    assert!(screen.contains("fused"), "{screen}");
    assert!(screen.contains("healthy"), "{screen}");
    assert!(screen.contains("crc 0"), "{screen}");
    // The handshake's round trip (start sent to its ack) on the link line.
    assert!(
        screen
            .split("rtt ")
            .nth(1)
            .and_then(|r| r.split(" ms").next())
            .is_some_and(|ms| ms
                .trim()
                .parse::<f64>()
                .is_ok_and(|v| v > 0.0 && v < 1000.0)),
        "{screen}"
    );
    assert!(screen.lines().count() <= 24, "{screen}");
    assert!(screen.lines().all(|l| l.chars().count() <= 80), "{screen}");
    // The stuck gyro shows as isolated within 1 s of its fault (4 s after the board's
    // first sample: the run started a little before that).
    let (screen, isolated_at) = tmux.wait(Duration::from_secs(8), |s| {
        s.lines()
            .any(|l| l.starts_with("g1 ") && l.contains("ISOLATED"))
    });
    let isolated_at = isolated_at.unwrap_or_else(|| panic!("g1 never isolated:\n{screen}"));
    eprintln!("{screen}");
    // Within 1 s of the fault at board time 4 s, give or take the 0.1 s redraw and the
    // screen polling (the first sample showed at board time 0 to 0.2 s).
    let after = isolated_at.duration_since(first).as_secs_f64();
    assert!(
        (3.7..5.3).contains(&after),
        "isolated {after:.2} s after the first sample showed:\n{screen}"
    );
    assert!(
        screen
            .lines()
            .any(|l| l.starts_with("g0 ") && l.contains("healthy")),
        "{screen}"
    );
    // Every gyro row and the fused row carry their sparkline.
    for row in ["g0 ", "g1 ", "g2 ", "fused"] {
        let line = screen.lines().find(|l| l.starts_with(row)).unwrap();
        assert!(
            line.chars().any(|c| "▁▂▃▄▅▆▇█".contains(c)),
            "no sparkline on {row:?}:\n{screen}"
        );
    }
    assert!(screen.contains("gyro 1 isolated"), "the notice:\n{screen}");
    // q quits: the run ends as on a signal, with status 0 and a finished recording.
    assert_eq!(tmux.quit(&done), "0");
    let v = info(&session);
    // Finished: read whole, nothing recovered from an unfinished file; the final
    // statistics in it, every sample accounted for.
    assert_eq!(v["recovered"], false, "{v}");
    let samples = v["messages"]["/gyro/samples"].as_u64().unwrap();
    assert!(samples > 2000, "{v}");
    assert_eq!(v["stats"]["samples"].as_u64(), Some(samples), "{v}");
    let _ = sim.kill();
    let _ = sim.wait();
}

/// `info --json` of a session.
fn info(session: &Path) -> serde_json::Value {
    let out = common::bin()
        .args(["info", "--json"])
        .arg(session)
        .output()
        .unwrap();
    common::assert_ok(&out);
    serde_json::from_slice(&out.stdout).unwrap()
}

/// `monitor` attaches to a bridge that runs (and records) with `--monitor`, shows its gyros
/// and link line, and `q` leaves it without stopping the bridge.
#[test]
fn monitor_attaches_to_a_running_bridge_and_q_leaves_it_running() {
    use std::io::BufRead;
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("gyro0");
    let session = dir.path().join("bench.mcap");
    let done = dir.path().join("monitor-status");
    let mut sim = common::sim(
        "uart",
        &link,
        &["--rate", "500", "--seed", "4"],
        Stdio::null(),
    );
    let mut bridge = common::bin()
        .args([
            "run",
            "--quiet",
            "--seconds",
            "6",
            "--monitor",
            "127.0.0.1:0",
        ])
        .arg("--uart")
        .arg(&link)
        .arg("--record")
        .arg(&session)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = std::io::BufReader::new(bridge.stderr.take().unwrap()).lines();
    let addr = loop {
        let l = lines
            .next()
            .expect("the bridge tells its monitor address")
            .unwrap();
        if let Some(a) = l.strip_prefix("gyrobridge run: monitor on ") {
            break a.to_string();
        }
    };
    std::thread::spawn(move || lines.for_each(drop));
    let tmux = Tmux::start("monitor", &format!("monitor {addr}"), &done);
    let (screen, seen) = tmux.wait(Duration::from_secs(5), |s| {
        ["g0 ", "g1 ", "g2 "]
            .iter()
            .all(|g| s.lines().any(|l| l.starts_with(g) && l.contains("healthy")))
            && s.contains("reconnects 0")
            && s.contains("estimator adaptive")
            && s.contains("SIM-")
            && s.contains(" +- ")
    });
    assert!(seen.is_some(), "the monitor shows no gyros:\n{screen}");
    eprintln!("{screen}");
    // Numbers and sparklines, not dashes: the samples and their estimates arrive.
    let (screen, seen) = tmux.wait(Duration::from_secs(2), |s| {
        ["g0 ", "g1 ", "g2 ", "fused"].iter().all(|g| {
            s.lines().any(|l| {
                l.starts_with(g) && !l.contains(" - ") && l.chars().any(|c| "▁▂▃▄▅▆▇█".contains(c))
            })
        })
    });
    assert!(seen.is_some(), "no samples on the monitor:\n{screen}");
    assert_eq!(tmux.quit(&done), "0");
    assert!(
        bridge.try_wait().unwrap().is_none(),
        "the bridge stopped with the monitor"
    );
    let st = bridge.wait().unwrap();
    assert!(st.success());
    let v = info(&session);
    assert_eq!(v["recovered"], false, "{v}");
    let _ = sim.kill();
    let _ = sim.wait();
}
