//! Sessions: record from the simulator over a pty, replay identically, info, export, and a
//! file recovered after kill -9.

use std::process::{Command, Stdio};
use std::time::Duration;

mod common;
use common::bin;

fn sim(dir: &std::path::Path, name: &str) -> (std::process::Child, std::path::PathBuf) {
    sim_with(dir, name, &["--seed", "4"], Stdio::null())
}

/// `sim uart --rate 1000 --once` with `extra` arguments on a fresh link under `dir`, once the
/// link exists.
fn sim_with(
    dir: &std::path::Path,
    name: &str,
    extra: &[&str],
    stderr: Stdio,
) -> (std::process::Child, std::path::PathBuf) {
    let link = dir.join(name);
    let args: Vec<&str> = ["--rate", "1000"]
        .into_iter()
        .chain(extra.iter().copied())
        .collect();
    (common::sim("uart", &link, &args, stderr), link)
}

fn mcap_in(dir: &std::path::Path) -> std::path::PathBuf {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|e| e == "mcap"))
        .expect("a .mcap file")
}

#[test]
fn a_recorded_session_replays_line_for_line_and_info_matches_the_live_stats() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    let (mut s, link) = sim(dir.path(), "g0");
    let live = dir.path().join("live.jsonl");
    let out = common::run_uart(
        &link,
        &[
            &"--seconds",
            &"3",
            &"--quiet",
            &"--json-stats",
            &"--record",
            &rec,
            &"--output",
            &live,
        ],
    );
    s.wait().unwrap();
    let stats: serde_json::Value = common::last_json(&out.stderr);
    let file = mcap_in(&rec);
    let name = file.file_name().unwrap().to_string_lossy().to_string();
    assert!(
        name.starts_with("gyro-") && name.len() == "gyro-2026-12-14_204204.mcap".len(),
        "{name}"
    );
    // Replay with the recorded configuration: the same lines.
    let replayed = dir.path().join("replay.jsonl");
    let out = bin()
        .arg("replay")
        .arg(&file)
        .arg("--output")
        .arg(&replayed)
        .output()
        .unwrap();
    common::assert_ok(&out);
    let a = std::fs::read_to_string(&live).unwrap();
    let b = std::fs::read_to_string(&replayed).unwrap();
    assert!(a.lines().count() >= 2900);
    assert_eq!(a, b, "replay differs from the live run");
    // Paced at 4x the recorded time: about 3 s / 4, and still the same lines.
    let t0 = std::time::Instant::now();
    let out = bin()
        .arg("replay")
        .arg(&file)
        .args(["--speed", "4"])
        .output()
        .unwrap();
    let paced_s = t0.elapsed().as_secs_f64();
    assert!(out.status.success());
    assert_eq!(
        String::from_utf8_lossy(&out.stdout),
        a,
        "paced replay differs"
    );
    assert!(
        paced_s >= 0.6,
        "a 3 s session at 4x took only {paced_s:.2} s"
    );
    // Another estimator on the same data: the same samples, other estimates.
    let out = bin()
        .arg("replay")
        .arg(&file)
        .args(["--estimator", "mean"])
        .output()
        .unwrap();
    assert!(out.status.success());
    let c = String::from_utf8_lossy(&out.stdout);
    assert_eq!(c.lines().count(), a.lines().count());
    assert_ne!(c.as_ref(), a.as_str());
    // info shows the live run's final counts.
    let out = bin().arg("info").arg(&file).arg("--json").output().unwrap();
    assert!(out.status.success());
    let info: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(info["recovered"], false);
    for k in ["samples", "frames", "crc_errors", "seq_gaps", "frames_lost"] {
        assert_eq!(info["stats"][k], stats[k], "{k}");
    }
    assert_eq!(info["messages"]["/gyro/samples"], stats["samples"]);
    // allan reads the session directly (its samples calibrated again).
    let out = bin()
        .arg("allan")
        .arg(&file)
        .args(["--json", "--bootstrap", "2"])
        .output()
        .unwrap();
    common::assert_ok(&out);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["gyros"].as_array().unwrap().len(), 3);
    let arw = v["gyros"][0]["arw_dpsh"].as_f64().unwrap();
    assert!(
        (arw / 0.30 - 1.0).abs() < 0.15,
        "ARW {arw} (the simulator's MPU-6000: 0.30)"
    );
    // export: a CSV row per sample, units in the header.
    let csv = dir.path().join("out.csv");
    let out = bin()
        .arg("export")
        .arg(&file)
        .arg("--csv")
        .arg(&csv)
        .output()
        .unwrap();
    common::assert_ok(&out);
    let text = std::fs::read_to_string(&csv).unwrap();
    assert!(text.lines().next().unwrap().contains("_dps"));
    assert_eq!(
        text.lines().count() as u64,
        stats["samples"].as_u64().unwrap() + 1
    );
    // allan reads that CSV (the one `run --out csv` writes) to the same figures as the
    // session itself (issue 15).
    let out = bin()
        .arg("allan")
        .arg(&csv)
        .args(["--json", "--bootstrap", "2"])
        .output()
        .unwrap();
    common::assert_ok(&out);
    let w: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(w["samples"], v["samples"]);
    assert_eq!(w["rate_hz"], v["rate_hz"]);
    assert_eq!(w["gyros"], v["gyros"]);
}

#[test]
fn after_kill_9_the_file_is_recovered_up_to_its_last_chunk() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("crash.mcap");
    let (mut s, link) = sim(dir.path(), "g1");
    let mut run = bin()
        .args(["run", "--uart"])
        .arg(&link)
        .args([
            "--seconds",
            "30",
            "--quiet",
            "--estimator",
            "none",
            "--record",
        ])
        .arg(&file)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_secs(5));
    run.kill().unwrap(); // SIGKILL
    run.wait().unwrap();
    s.kill().unwrap();
    s.wait().unwrap();
    let out = bin().arg("info").arg(&file).arg("--json").output().unwrap();
    common::assert_ok(&out);
    let info: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(info["recovered"], true);
    let samples = info["messages"]["/gyro/samples"].as_u64().unwrap();
    eprintln!("recovered {samples} samples after 5 s");
    assert!(
        samples >= 4000,
        "only {samples} samples recovered of about 5000"
    );
    // The recovered link reads replay into the same number of samples, none corrupt.
    let out = bin()
        .arg("replay")
        .arg(&file)
        .args(["--json-stats"])
        .output()
        .unwrap();
    common::assert_ok(&out);
    let replayed = String::from_utf8_lossy(&out.stdout).lines().count() as u64;
    assert!(replayed >= samples, "{replayed} < {samples}");
    let stats: serde_json::Value = common::last_json(&out.stderr);
    assert_eq!(stats["link"]["crc_errors"], 0);
}

#[test]
fn the_udp_json_stream_carries_every_sample_with_a_timestamp_and_named_fields() {
    let dir = tempfile::tempdir().unwrap();
    let listener = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    listener
        .set_read_timeout(Some(Duration::from_millis(500)))
        .unwrap();
    let port = listener.local_addr().unwrap().port();
    let (mut s, link) = sim(dir.path(), "g2");
    let run = bin()
        .args(["run", "--uart"])
        .arg(&link)
        .args(["--seconds", "2", "--quiet", "--json-stats", "--output"])
        .arg(dir.path().join("out.jsonl"))
        .args(["--udp-json", &format!("127.0.0.1:{port}")])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // By default one bare object per datagram (every PlotJuggler reads those).
    let mut objects = Vec::new();
    let mut buf = vec![0u8; 65536];
    while let Ok(n) = listener.recv(&mut buf) {
        let v: serde_json::Value = serde_json::from_slice(&buf[..n]).unwrap();
        assert!(v.is_object(), "a bare object per datagram: {v}");
        objects.push(v);
    }
    let out = run.wait_with_output().unwrap();
    s.wait().unwrap();
    let stats: serde_json::Value = common::last_json(&out.stderr);
    assert_eq!(objects.len() as u64, stats["samples"].as_u64().unwrap());
    let t: Vec<f64> = objects
        .iter()
        .map(|o| o["timestamp"].as_f64().unwrap())
        .collect();
    assert!(t.windows(2).all(|w| w[0] < w[1]));
    assert!(t[0] > 1.6e9, "UNIX seconds");
    assert_eq!(objects[0]["rate_dps"].as_object().unwrap().len(), 3);
    assert!(objects[0]["fused_dps"].is_number());

    // `--udp-batch 20`: arrays of up to 20 samples, every sample still there.
    let (mut s, link) = sim(dir.path(), "g2b");
    let run = bin()
        .args(["run", "--uart"])
        .arg(&link)
        .args(["--seconds", "2", "--quiet", "--json-stats", "--output"])
        .arg(dir.path().join("out2.jsonl"))
        .args([
            "--udp-json",
            &format!("127.0.0.1:{port}"),
            "--udp-batch",
            "20",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let (mut samples, mut datagrams) = (0, 0);
    while let Ok(n) = listener.recv(&mut buf) {
        datagrams += 1;
        let v: serde_json::Value = serde_json::from_slice(&buf[..n]).unwrap();
        let batch = v.as_array().expect("a batch is an array");
        assert!(batch.len() <= 20);
        samples += batch.len();
    }
    let out = run.wait_with_output().unwrap();
    s.wait().unwrap();
    let stats: serde_json::Value = common::last_json(&out.stderr);
    assert_eq!(samples as u64, stats["samples"].as_u64().unwrap());
    assert!(datagrams * 10 < samples, "batched: {datagrams} datagrams");
}

#[test]
fn a_rotated_recording_loses_no_sample_and_its_parts_replay_as_the_live_run() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rot");
    let (mut s, link) = sim(dir.path(), "g3");
    let live = dir.path().join("live.jsonl");
    let out = bin()
        .args(["run", "--uart"])
        .arg(&link)
        .args([
            "--seconds",
            "3.5",
            "--quiet",
            "--json-stats",
            "--rotate-s",
            "1",
            "--record",
        ])
        .arg(&rec)
        .arg("--output")
        .arg(&live)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    s.wait().unwrap();
    let stats: serde_json::Value = serde_json::from_str(err.lines().last().unwrap()).unwrap();
    // The run names its files in order.
    let files: Vec<std::path::PathBuf> = err
        .lines()
        .find_map(|l| l.split_once(" files: ").map(|(_, f)| f.to_string()))
        .expect("a list of files")
        .split(' ')
        .map(std::path::PathBuf::from)
        .collect();
    assert!((3..=5).contains(&files.len()), "{files:?}");
    let mut on_disk: Vec<_> = std::fs::read_dir(&rec)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    on_disk.sort();
    assert_eq!(
        on_disk, files,
        "files on disk, in name order, are the run's files"
    );
    // Every sample is in exactly one file, each file stands alone (metadata, board).
    let mut samples = 0;
    for f in &files {
        let out = bin().arg("info").arg(f).arg("--json").output().unwrap();
        common::assert_ok(&out);
        let info: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(info["recovered"], false);
        assert!(
            info["board"].is_object(),
            "{}: no board record",
            f.display()
        );
        samples += info["messages"]["/gyro/samples"].as_u64().unwrap_or(0);
    }
    assert_eq!(samples, stats["samples"].as_u64().unwrap());
    // The parts in order replay as the live run, line for line.
    let out = bin().arg("replay").args(&files).output().unwrap();
    common::assert_ok(&out);
    let live = std::fs::read_to_string(&live).unwrap();
    assert_eq!(String::from_utf8_lossy(&out.stdout), live);
    // A later part stands alone (issue 15): its own board record calibrates it, every
    // sample it holds comes out with the live run's rates, and the user is told.
    let by_seq: std::collections::HashMap<u64, serde_json::Value> = live
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .map(|v| (v["seq"].as_u64().unwrap(), v["rate_dps"].clone()))
        .collect();
    let out = bin().arg("replay").arg(&files[1]).output().unwrap();
    common::assert_ok(&out);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("calibrated with the board it records"),
        "{err}"
    );
    let info = bin()
        .arg("info")
        .arg(&files[1])
        .arg("--json")
        .output()
        .unwrap();
    let info: serde_json::Value = serde_json::from_slice(&info.stdout).unwrap();
    let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(
        lines.len() as u64,
        info["messages"]["/gyro/samples"].as_u64().unwrap()
    );
    assert!(lines.len() > 500, "{} samples", lines.len());
    for v in &lines {
        let seq = v["seq"].as_u64().unwrap();
        assert_eq!(v["rate_dps"], by_seq[&seq], "seq {seq}");
    }
    // allan takes every part at once.
    let out = bin()
        .arg("allan")
        .args(&files)
        .args(["--json", "--bootstrap", "0"])
        .output()
        .unwrap();
    common::assert_ok(&out);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["samples"], stats["samples"]);
}

#[test]
fn a_session_served_back_as_a_board_gives_the_recorded_samples_again() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("s.mcap");
    let (mut s, link) = sim(dir.path(), "g4");
    let live = dir.path().join("live.jsonl");
    common::run_uart(
        &link,
        &[
            &"--seconds",
            &"2",
            &"--quiet",
            &"--raw",
            &"--record",
            &file,
            &"--output",
            &live,
        ],
    );
    s.wait().unwrap();
    // The recording as a board on a new pty; a fresh bridge reads it.
    let link2 = dir.path().join("played");
    let board = bin()
        .arg("replay")
        .arg(&file)
        .args(["--serve", "uart", "--once", "--json-stats", "--link"])
        .arg(&link2)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    for _ in 0..200 {
        if link2.exists() {
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let again = dir.path().join("again.jsonl");
    let out = bin()
        .args(["run", "--uart"])
        .arg(&link2)
        .args(["--seconds", "3", "--quiet", "--raw", "--output"])
        .arg(&again)
        .output()
        .unwrap();
    common::assert_ok(&out);
    let st = board.wait_with_output().unwrap();
    common::assert_ok(&st);
    let fields = |path: &std::path::Path| -> Vec<(serde_json::Value, serde_json::Value)> {
        std::fs::read_to_string(path)
            .unwrap()
            .lines()
            .map(|l| {
                let v: serde_json::Value = serde_json::from_str(l).unwrap();
                (v["counts"].clone(), v["rate_dps"].clone())
            })
            .collect()
    };
    let (a, b) = (fields(&live), fields(&again));
    assert!(a.len() >= 1900, "{} live samples", a.len());
    assert!(a[0].0.is_array(), "raw counts in the output");
    assert_eq!(a, b, "the played-back board sent other samples");
}

/// SIGINT and SIGTERM end a run the normal way: the board is stopped and the link drained,
/// so every sample the board sent is in the output and in the session, and the file is
/// finished.
#[test]
fn nothing_received_is_lost_on_sigint_or_sigterm() {
    for (i, sig) in ["INT", "TERM"].into_iter().enumerate() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("sig.mcap");
        let jsonl = dir.path().join("out.jsonl");
        let (sim, link) = sim_with(
            dir.path(),
            &format!("g{i}"),
            &["--seed", "8", "--json-stats"],
            Stdio::piped(),
        );
        let run = bin()
            .args([
                "run",
                "--quiet",
                "--json-stats",
                "--seconds",
                "60",
                "--uart",
            ])
            .arg(&link)
            .arg("--record")
            .arg(&file)
            .arg("--jsonl")
            .arg(&jsonl)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        std::thread::sleep(Duration::from_millis(2500));
        let k = Command::new("kill")
            .arg(format!("-{sig}"))
            .arg(run.id().to_string())
            .status()
            .unwrap();
        assert!(k.success());
        let out = run.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "SIG{sig}: {err}");
        let stats: serde_json::Value = serde_json::from_str(err.lines().last().unwrap()).unwrap();
        let sim_out = sim.wait_with_output().unwrap();
        let sim_err = String::from_utf8_lossy(&sim_out.stderr);
        let sim_stats: serde_json::Value =
            serde_json::from_str(sim_err.lines().last().unwrap()).unwrap();
        let samples = stats["samples"].as_u64().unwrap();
        assert!(samples > 1500, "SIG{sig}: {samples}");
        assert_eq!(
            sim_stats["samples_sent"].as_u64(),
            Some(samples),
            "SIG{sig}"
        );
        let lines = std::fs::read_to_string(&jsonl).unwrap().lines().count() as u64;
        assert_eq!(lines, samples, "SIG{sig}: every sample in the output");
        let info = bin().arg("info").arg(&file).arg("--json").output().unwrap();
        let info: serde_json::Value = serde_json::from_slice(&info.stdout).unwrap();
        assert_eq!(info["recovered"], false, "SIG{sig}: the file was finished");
        assert_eq!(
            info["messages"]["/gyro/samples"].as_u64(),
            Some(samples),
            "SIG{sig}: every sample in the session"
        );
    }
}

/// Sessions recorded by gyrobridge 0.1 before the event-stream rebuild (tests/fixtures: a
/// UART and an SLCAN session of 1 s at 200 Hz, with what that version's `replay` and
/// `export` wrote) read, replay and export the same today.
/// `a` equals the recorded `b` to 1e-9 relative (an estimator's output computed another way).
fn near(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * (1.0 + b.abs())
}

/// A replayed line equals the recorded one: every field exactly, except the estimator's
/// outputs, which may differ in rounding (1e-9 relative) when the same filter is computed
/// another way (the uniform array's split, `estimate/split.rs`).
fn assert_same_line(got: &serde_json::Value, want: &serde_json::Value, at: &str) {
    const ESTIMATES: [&str; 5] = [
        "fused_dps",
        "fused_sigma_dps",
        "drift_dps",
        "drift_sigma_dps",
        "nis",
    ];
    fn close(g: &serde_json::Value, w: &serde_json::Value) -> bool {
        match (g, w) {
            (serde_json::Value::Array(a), serde_json::Value::Array(b)) => {
                a.len() == b.len() && a.iter().zip(b).all(|(x, y)| close(x, y))
            }
            (serde_json::Value::Number(a), serde_json::Value::Number(b)) => {
                near(a.as_f64().unwrap(), b.as_f64().unwrap())
            }
            (a, b) => a == b,
        }
    }
    let (g, w) = (got.as_object().unwrap(), want.as_object().unwrap());
    let mut keys: Vec<_> = g.keys().collect();
    keys.sort();
    let mut want_keys: Vec<_> = w.keys().collect();
    want_keys.sort();
    assert_eq!(keys, want_keys, "{at}: fields");
    for key in keys {
        if ESTIMATES.contains(&key.as_str()) {
            assert!(
                close(&g[key], &w[key]),
                "{at}: {key}: {} vs {}",
                g[key],
                w[key]
            );
        } else {
            assert_eq!(g[key], w[key], "{at}: {key}");
        }
    }
}

/// An exported CSV equals the recorded one: the same header and cells, the estimator's
/// columns to 1e-9 relative (see [`assert_same_line`]).
fn assert_same_csv(got: &str, want: &str, kind: &str) {
    let (mut g, mut w) = (got.lines(), want.lines());
    let header = g.next().unwrap();
    assert_eq!(header, w.next().unwrap(), "{kind}: CSV header");
    let columns: Vec<&str> = header.split(',').collect();
    let estimate = |c: &str| c.starts_with("fused") || c.ends_with("_drift_dps") || c == "nis";
    assert_eq!(
        got.lines().count(),
        want.lines().count(),
        "{kind}: CSV rows"
    );
    for (row, (gl, wl)) in g.zip(w).enumerate() {
        for ((c, a), b) in columns.iter().zip(gl.split(',')).zip(wl.split(',')) {
            if estimate(c) && a != b {
                let (a, b): (f64, f64) = (a.parse().unwrap(), b.parse().unwrap());
                assert!(near(a, b), "{kind}: CSV row {} {c}: {a} vs {b}", row + 2);
            } else {
                assert_eq!(a, b, "{kind}: CSV row {} {c}", row + 2);
            }
        }
    }
}

#[test]
fn sessions_recorded_by_the_earlier_version_replay_and_export_the_same() {
    let fx = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
    let dir = tempfile::tempdir().unwrap();
    // Numbers compared as numbers (`25` and `25.0` are one temperature).
    fn numbers(v: serde_json::Value) -> serde_json::Value {
        match v {
            serde_json::Value::Number(n) => serde_json::json!(n.as_f64().unwrap()),
            serde_json::Value::Array(a) => a.into_iter().map(numbers).collect(),
            serde_json::Value::Object(o) => o.into_iter().map(|(k, v)| (k, numbers(v))).collect(),
            v => v,
        }
    }
    let lines = |text: &str| -> Vec<serde_json::Value> {
        text.lines()
            .map(|l| numbers(serde_json::from_str(l).unwrap()))
            .collect()
    };
    for kind in ["uart", "slcan"] {
        let session = fx.join(format!("{kind}-v0.1.mcap"));
        let out = bin().arg("replay").arg(&session).output().unwrap();
        assert!(out.status.success(), "{kind}: replay failed");
        let want = std::fs::read_to_string(fx.join(format!("{kind}-replay.jsonl"))).unwrap();
        let got = lines(&String::from_utf8(out.stdout).unwrap());
        assert_eq!(got.len(), want.lines().count(), "{kind}: sample count");
        for (k, (g, w)) in got.iter().zip(lines(&want)).enumerate() {
            assert_same_line(g, &w, &format!("{kind}: line {}", k + 1));
        }
        let csv = dir.path().join(format!("{kind}.csv"));
        let mut export = bin();
        export.arg("export").arg(&session).arg("--csv").arg(&csv);
        let log = dir.path().join(format!("{kind}.log"));
        if kind == "slcan" {
            export.arg("--candump").arg(&log);
        }
        assert!(export.status().unwrap().success(), "{kind}: export failed");
        assert_same_csv(
            &std::fs::read_to_string(&csv).unwrap(),
            &std::fs::read_to_string(fx.join(format!("{kind}.csv"))).unwrap(),
            kind,
        );
        if kind == "slcan" {
            assert_eq!(
                std::fs::read_to_string(&log).unwrap(),
                std::fs::read_to_string(fx.join("slcan.log")).unwrap(),
                "exported candump log"
            );
        }
        let info = bin()
            .arg("info")
            .arg(&session)
            .arg("--json")
            .output()
            .unwrap();
        let info: serde_json::Value = serde_json::from_slice(&info.stdout).unwrap();
        assert_eq!(info["recovered"], false, "{kind}");
        assert_eq!(
            info["messages"]["/gyro/samples"].as_u64().unwrap() as usize,
            got.len(),
            "{kind}: info counts the replayed samples"
        );
    }
}

/// The fields of a recorded session's messages are the ones the README lists for each
/// topic (names with their units), no more, and every listed field is in the channel's
/// schema.
#[test]
fn recorded_fields_are_the_ones_the_readme_lists() {
    let readme = include_str!("../README.md");
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("s.mcap");
    let (mut s, link) = sim_with(
        dir.path(),
        "gf",
        &["--seed", "9", "--fault", "reorder@0.5", "--drop", "0.01"],
        Stdio::null(),
    );
    let ok = bin()
        .args(["run", "--uart"])
        .arg(&link)
        .args(["--seconds", "1.5", "--quiet", "--record"])
        .arg(&rec)
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(ok.success());
    s.wait().unwrap();
    // README: "- `/gyro/samples` fields: `seq`, `board_time_ns` (ns), ..."
    let listed = |topic: &str| -> Vec<String> {
        let line = readme
            .lines()
            .find(|l| l.starts_with(&format!("- `{topic}` fields:")))
            .unwrap_or_else(|| panic!("README lists no fields for {topic}"));
        line.split('`')
            .skip(3)
            .step_by(2)
            .map(str::to_string)
            .collect()
    };
    let bytes = std::fs::read(&rec).unwrap();
    let mut seen: std::collections::BTreeMap<String, std::collections::BTreeSet<String>> =
        Default::default();
    let mut schemas = std::collections::BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
        let keys = seen.entry(m.channel.topic.clone()).or_default();
        keys.extend(v.as_object().unwrap().keys().cloned());
        if let Some(s) = &m.channel.schema {
            schemas.insert(
                m.channel.topic.clone(),
                serde_json::from_slice::<serde_json::Value>(&s.data).unwrap(),
            );
        }
    }
    for topic in [
        "/gyro/samples",
        "/estimate",
        "/results",
        "/link/raw",
        "/log",
    ] {
        let list = listed(topic);
        let keys = &seen[topic];
        for k in keys {
            assert!(list.contains(k), "{topic}: field {k} is not in the README");
        }
        for k in &list {
            assert!(
                schemas[topic]["properties"].get(k).is_some(),
                "{topic}: README field {k} is not in the schema"
            );
        }
    }
    let samples = &seen["/gyro/samples"];
    assert!(
        samples.contains("late") && samples.contains("lost_before"),
        "{samples:?}"
    );
}

/// A finished session with one damaged chunk (its length field overwritten, as a flipped
/// high bit would): `replay`, `info` and `export` read every sample outside that chunk,
/// name the damage and exit 1; `export --mcap` writes a clean copy that reads as whole.
#[test]
fn a_damaged_chunk_is_skipped_counted_and_the_rest_read() {
    let fx = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
    let dir = tempfile::tempdir().unwrap();
    let mut bytes = std::fs::read(fx.join("uart-v0.1.mcap")).unwrap();
    // The third chunk (the first two hold the channels and the handshake), of four: its
    // length to 2^62.
    let mut at = 8;
    let mut chunks = Vec::new();
    while chunks.len() < 3 {
        if bytes[at] == 0x06 {
            chunks.push(at);
        }
        at += 9 + u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap()) as usize;
    }
    let chunk = chunks[2];
    bytes[chunk + 8] = 0x40;
    let damaged = dir.path().join("damaged.mcap");
    std::fs::write(&damaged, &bytes).unwrap();

    let key = |l: &str| {
        let v: serde_json::Value = serde_json::from_str(l).unwrap();
        // Board time counts from the first sample read, so it is not compared.
        (v["seq"].clone(), v["rate_dps"].to_string())
    };
    let want: Vec<_> = std::fs::read_to_string(fx.join("uart-replay.jsonl"))
        .unwrap()
        .lines()
        .map(key)
        .collect();
    let out = bin().arg("replay").arg(&damaged).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("damaged") && err.contains(&format!("byte {chunk}")),
        "{err}"
    );
    let got: Vec<_> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(key)
        .collect();
    // The samples before and after the damaged chunk, as recorded; those in it only are
    // missing.
    assert!(
        got.len() > 50 && got.len() < want.len(),
        "{} of {}",
        got.len(),
        want.len()
    );
    let k = got.iter().zip(&want).take_while(|(g, w)| g == w).count();
    assert_eq!(
        got[k..],
        want[want.len() - (got.len() - k)..],
        "the samples after it"
    );

    let info = bin()
        .arg("info")
        .arg(&damaged)
        .arg("--json")
        .output()
        .unwrap();
    assert_eq!(info.status.code(), Some(1));
    let info: serde_json::Value = serde_json::from_slice(&info.stdout).unwrap();
    assert_eq!(info["skipped"].as_array().unwrap().len(), 1, "{info}");
    assert_eq!(info["recovered"], false, "the file was finished: {info}");

    let clean = dir.path().join("clean.mcap");
    let export = bin()
        .arg("export")
        .arg(&damaged)
        .arg("--mcap")
        .arg(&clean)
        .output()
        .unwrap();
    assert_eq!(export.status.code(), Some(1));
    let again = bin().arg("replay").arg(&clean).output().unwrap();
    assert!(
        again.status.success(),
        "{}",
        String::from_utf8_lossy(&again.stderr)
    );
    let again: Vec<_> = String::from_utf8(again.stdout)
        .unwrap()
        .lines()
        .map(key)
        .collect();
    assert_eq!(again, got, "the clean copy holds what was readable");
}

/// The peak resident memory (VmHWM) of `child` while it runs, in bytes, sampled every 2 ms
/// until it exits; with its exit status.
fn peak_rss_bytes(mut child: std::process::Child) -> (u64, std::process::ExitStatus) {
    let status_path = format!("/proc/{}/status", child.id());
    let mut peak = 0u64;
    loop {
        if let Ok(text) = std::fs::read_to_string(&status_path)
            && let Some(kb) = text
                .lines()
                .find_map(|l| l.strip_prefix("VmHWM:"))
                .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
        {
            peak = peak.max(kb * 1024);
        }
        if let Some(status) = child.try_wait().unwrap() {
            return (peak, status);
        }
        std::thread::sleep(Duration::from_millis(2));
    }
}

#[test]
fn a_long_session_replays_in_bounded_memory() {
    use gyrobridge::pipeline::{Event, Output};
    // A long UART session: the link bytes of a recorded one, played over and over (the
    // board's sequence restarts at each copy), in 4 KiB reads: 64 MiB of link reads.
    let fixture =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/uart-v0.1.mcap");
    let short = gyrobridge::session::read(&fixture).unwrap();
    let bytes: Vec<u8> = short
        .raw
        .iter()
        .flat_map(|r| r.data.iter().copied())
        .collect();
    let meta = short.meta.clone().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let long = dir.path().join("long.mcap");
    let mut rec = gyrobridge::session::McapRecorder::create(&long, &meta).unwrap();
    const RAW_BYTES: usize = 64 << 20;
    let copies = RAW_BYTES.div_ceil(bytes.len());
    let stream: Vec<u8> = bytes.repeat(copies);
    for (i, read) in stream.chunks(4096).enumerate() {
        let now_s = i as f64 * 1e-3;
        rec.event(&Event::LinkRead {
            rx_ns: 1_800_000_000_000_000_000 + i as i64 * 1_000_000,
            now_s,
            bytes: read,
        })
        .unwrap();
    }
    rec.finish().unwrap();
    drop(stream);
    let file_bytes = std::fs::metadata(&long).unwrap().len();
    let err = dir.path().join("stderr");
    let child = bin()
        .arg("replay")
        .arg(&long)
        .args([
            "--estimator",
            "none",
            "--json-stats",
            "--output",
            "/dev/null",
        ])
        .stderr(std::fs::File::create(&err).unwrap())
        .spawn()
        .unwrap();
    let (peak, status) = peak_rss_bytes(child);
    let err = std::fs::read(&err).unwrap();
    assert!(
        status.success(),
        "replay failed: {status}: {}",
        String::from_utf8_lossy(&err)
    );
    // Every copy's samples came through (the first copy's count, times the copies, but for
    // the part of the last copy past the end of the reads).
    let once = short.counts["/gyro/samples"];
    let stats = common::last_json(&err);
    let samples = stats["samples"].as_u64().unwrap();
    assert!(
        samples >= once * (copies as u64 - 1) && samples <= once * copies as u64,
        "{samples} samples from {copies} copies of {once}"
    );
    let out = bin().arg("info").arg(&long).arg("--json").output().unwrap();
    common::assert_ok(&out);
    let info: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(info["link_reads"], stream_reads(RAW_BYTES, bytes.len()));
    eprintln!(
        "{} MiB of link reads in a {} MiB file replayed at a peak of {} MiB resident ({once} samples per copy, {copies} copies)",
        RAW_BYTES >> 20,
        file_bytes >> 20,
        peak >> 20
    );
    // Held whole, the reads alone would take 64 MiB.
    assert!(peak < 40 << 20, "peak resident memory {} MiB", peak >> 20);
}

/// The 4 KiB reads of `copies` of a `len`-byte stream long enough for `raw` bytes.
fn stream_reads(raw: usize, len: usize) -> u64 {
    (raw.div_ceil(len) * len).div_ceil(4096) as u64
}

/// `run --estimator adaptive` live over a pty at 1 kHz, through rate steps of 10 deg/s:
/// a result for every sample, the recorded session replays to the same lines, and the fused
/// rate both averages at rest (under a tenth of the array mean's sample-to-sample scatter;
/// `optimal` under its default tuning: 0.17) and
/// follows each step within 30 samples.
#[test]
fn adaptive_runs_live_follows_steps_and_replays_line_for_line() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("adaptive.mcap");
    let (mut s, link) = sim_with(
        dir.path(),
        "g-adaptive",
        &["--seed", "6", "--profile", "steps:1:0,10"],
        Stdio::null(),
    );
    let live = dir.path().join("live.jsonl");
    let out = common::run_uart(
        &link,
        &[
            &"--seconds",
            &"4",
            &"--quiet",
            &"--json-stats",
            &"--estimator",
            &"adaptive",
            &"--record",
            &rec,
            &"--output",
            &live,
        ],
    );
    s.wait().unwrap();
    let stats = common::last_json(&out.stderr);
    assert_eq!(stats["results_sent"], stats["samples"], "{stats}");
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(&live)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert!(lines.len() > 3500, "{} lines", lines.len());
    let mean: Vec<f64> = lines
        .iter()
        .map(|l| {
            let r = l["rate_dps"].as_array().unwrap();
            r.iter().map(|v| v.as_f64().unwrap()).sum::<f64>() / r.len() as f64
        })
        .collect();
    let fused: Vec<f64> = lines
        .iter()
        .map(|l| l["fused_dps"].as_f64().unwrap())
        .collect();
    // The true level of each sample (0 or 10 deg/s; the array mean's noise is ~0.1 deg/s).
    let level: Vec<f64> = mean.iter().map(|m| (m / 10.0).round() * 10.0).collect();
    let changes: Vec<usize> = (1..level.len())
        .filter(|&k| level[k] != level[k - 1])
        .collect();
    assert!(changes.len() >= 3, "steps seen at {changes:?}");
    let near_change = |k: usize| changes.iter().any(|&c| k + 5 >= c && k < c + 30);
    let scatter = |x: &[f64]| {
        let d: Vec<f64> = (1..x.len())
            .filter(|&k| !near_change(k))
            .map(|k| x[k] - x[k - 1])
            .collect();
        (d.iter().map(|v| v * v).sum::<f64>() / d.len() as f64).sqrt()
    };
    let (sf, sm) = (scatter(&fused), scatter(&mean));
    assert!(sf < 0.1 * sm, "fused scatter {sf} deg/s, array mean's {sm}");
    for &c in &changes {
        let k = c + 30;
        if k + 100 < mean.len() {
            let local = mean[k..k + 100].iter().sum::<f64>() / 100.0;
            assert!(
                (fused[k] - local).abs() < 0.5,
                "30 samples after the step at {c}: fused {} against {local}",
                fused[k]
            );
        }
    }
    let out = bin().arg("replay").arg(&rec).output().unwrap();
    common::assert_ok(&out);
    assert_eq!(
        String::from_utf8_lossy(&out.stdout),
        std::fs::read_to_string(&live).unwrap(),
        "replay differs from the live run"
    );
}
