//! CLI tests on the built binary: the commands as a user types them.

use std::io::{BufRead, BufReader};
use std::process::Stdio;

mod common;
use common::{bin, last_json};

/// Starts `sim uart` on a fresh link path; returns the child and the path.
fn start_sim(extra: &[&str]) -> (std::process::Child, std::path::PathBuf, tempfile::TempDir) {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("gyro0");
    let mut child = bin()
        .args(["sim", "uart", "--once", "--json-stats", "--link"])
        .arg(&link)
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut first = String::new();
    BufReader::new(child.stdout.as_mut().unwrap())
        .read_line(&mut first)
        .unwrap();
    assert!(first.starts_with("/dev/pts/"), "sim printed {first:?}");
    assert!(link.exists());
    (child, link, dir)
}

#[test]
fn sim_and_run_stream_calibrated_jsonl_with_exact_accounting() {
    let (sim, link, _dir) = start_sim(&["--rate", "1000", "--seed", "1"]);
    let out = bin()
        .args(["run", "--uart"])
        .arg(&link)
        .args(["--seconds", "3", "--out", "jsonl", "--json-stats"])
        .output()
        .unwrap();
    common::assert_ok(&out);
    let stats = last_json(&out.stderr);
    let samples = stats["samples"].as_u64().unwrap();
    assert!((2970..=3030).contains(&samples), "{samples}");
    assert_eq!(stats["crc_errors"], 0);
    assert_eq!(stats["seq_gaps"], 0);
    let lines: Vec<serde_json::Value> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len() as u64, samples);
    for k in [
        "seq",
        "board_time_ns",
        "host_time_ns",
        "rx_time_ns",
        "rate_dps",
    ] {
        assert!(lines[0].get(k).is_some(), "missing {k}: {}", lines[0]);
    }
    assert_eq!(lines[0]["rate_dps"].as_array().unwrap().len(), 3);
    let sim_out = sim.wait_with_output().unwrap();
    assert!(sim_out.status.success());
    let sim_stats = last_json(&sim_out.stderr);
    assert_eq!(sim_stats["samples_sent"].as_u64().unwrap(), samples);
    assert_eq!(
        sim_stats["frames_sent"].as_u64().unwrap(),
        stats["frames"].as_u64().unwrap()
    );
}

#[test]
fn faults_are_counted_and_every_frame_accounted_for() {
    let (sim, link, _dir) = start_sim(&["--corrupt", "1e-3", "--drop", "1e-3", "--seed", "4"]);
    let out = common::run_uart(&link, &[&"--quiet", &"--json-stats", &"--seconds", &"3"]);
    let s = last_json(&out.stderr);
    let sim_stats = last_json(&sim.wait_with_output().unwrap().stderr);
    let received = s["frames"].as_u64().unwrap();
    let lost = s["frames_lost"].as_u64().unwrap();
    let first = s["seq_first"].as_u64().unwrap();
    assert_eq!(
        received + lost + first,
        sim_stats["frames_sent"].as_u64().unwrap()
    );
    assert!(s["crc_errors"].as_u64().unwrap() + s["framing_errors"].as_u64().unwrap() > 0);
    assert!(sim_stats["frames_corrupted"].as_u64().unwrap() > 0);
}

#[test]
fn an_unplugged_board_is_reconnected_and_every_frame_accounted_for() {
    // The pty closes at 1 s (the bridge sees a hang-up) and a new one appears under the same
    // link path 0.5 s later; the bridge keeps running and opens it again.
    let (sim, link, _dir) =
        start_sim(&["--seed", "2", "--unplug-at", "1", "--replug-after", "0.5"]);
    let out = bin()
        .args(["run", "--quiet", "--json-stats", "--seconds", "3", "--uart"])
        .arg(&link)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains("link lost") && err.contains("link reconnected"),
        "{err}"
    );
    let s = last_json(&out.stderr);
    let sim_out = sim.wait_with_output().unwrap();
    let sim_stats = last_json(&sim_out.stderr);
    assert_eq!(s["reconnects"], 1);
    assert!(s["error"].is_null(), "{s}");
    // Frames sent while unplugged are counted lost (one gap), none go missing silently.
    let (received, lost) = (
        s["frames"].as_u64().unwrap(),
        s["frames_lost"].as_u64().unwrap(),
    );
    assert_eq!(received + lost, sim_stats["frames_sent"].as_u64().unwrap());
    assert!(
        (400..=700).contains(&lost),
        "{lost} frames lost in a 0.5 s unplug at 1 kHz"
    );
    assert_eq!(s["seq_gaps"], 1);
    // A sample written right after the replug waits for the bridge to come back: the
    // longest round trip bounds the time from the new device to the reconnection.
    let worst_us = sim_stats["round_trip_us"]["max"].as_f64().unwrap();
    assert!(
        worst_us < 1e6,
        "reconnected {worst_us} us after the new device appeared"
    );
}

#[test]
fn a_stalled_link_trips_the_watchdog_and_the_bridge_goes_on() {
    // The board falls silent for 2.5 s with the pty open: after 2 s without a byte the
    // watchdog reopens the link and handshakes again; the stream resumes.
    let (sim, link, _dir) = start_sim(&["--seed", "3", "--stall-at", "0.5", "--stall-for", "2.5"]);
    let out = bin()
        .args(["run", "--quiet", "--json-stats", "--seconds", "4", "--uart"])
        .arg(&link)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("stalled: no data for 2.0 s"), "{err}");
    let s = last_json(&out.stderr);
    let sim_stats = last_json(&sim.wait_with_output().unwrap().stderr);
    assert_eq!(s["reconnects"], 1, "{s}");
    let (received, lost) = (
        s["frames"].as_u64().unwrap(),
        s["frames_lost"].as_u64().unwrap(),
    );
    assert_eq!(received + lost, sim_stats["frames_sent"].as_u64().unwrap());
    assert!(
        s["samples"].as_u64().unwrap() > 1000,
        "the stream resumed: {s}"
    );
}

#[test]
fn csv_output_to_a_file_has_a_header_with_channel_names() {
    let (sim, link, dir) = start_sim(&["--gyros", "2"]);
    let board = dir.path().join("board.toml");
    std::fs::write(
        &board,
        "[[channel]]\nname = \"left\"\n[[channel]]\nname = \"right\"\n",
    )
    .unwrap();
    let csv = dir.path().join("out.csv");
    let out = bin()
        .args([
            "run",
            "--quiet",
            "--seconds",
            "1",
            "--out",
            "csv",
            "--estimator",
            "none",
            "--uart",
        ])
        .arg(&link)
        .arg("--board")
        .arg(&board)
        .arg("--output")
        .arg(&csv)
        .output()
        .unwrap();
    common::assert_ok(&out);
    sim.wait_with_output().unwrap();
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next().unwrap(),
        "seq,board_time_ns,host_time_ns,rx_time_ns,left_dps,right_dps,temperature_c"
    );
    assert!(lines.count() > 900);
}

#[test]
fn a_wrong_key_in_board_toml_is_named_with_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let board = dir.path().join("board.toml");
    std::fs::write(&board, "[[channel]]\nname = \"a\"\nscale_factr = 4.4\n").unwrap();
    let out = bin()
        .args(["run", "--uart", "/dev/null-no-such", "--board"])
        .arg(&board)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(&format!("{}:3: key `scale_factr`", board.display())),
        "{err}"
    );
}

#[test]
fn bad_usage_exits_2_and_a_missing_port_exits_1_with_one_line() {
    let out = bin().args(["run", "--seconds", "x"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let out = bin()
        .args(["run", "--uart", "/dev/no-such-port"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains("/dev/no-such-port"), "{err}");
}

#[test]
fn demo_prints_its_summary() {
    let out = bin().args(["demo", "--seconds", "1"]).output().unwrap();
    common::assert_ok(&out);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("truth: every channel's mean is within 4 standard errors"),
        "{text}"
    );
    assert!(text.contains("0 CRC errors, 0 gaps"), "{text}");
}

#[test]
fn allan_reports_parameters_correlations_and_curves_and_names_bad_cells() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("rec.csv");
    let out = bin()
        .args([
            "sim",
            "csv",
            "--preset",
            "array",
            "--rho-white",
            "0.4",
            "--rate",
            "200",
        ])
        .args(["--seconds", "120", "--output"])
        .arg(&csv)
        .output()
        .unwrap();
    common::assert_ok(&out);
    let model = dir.path().join("model.toml");
    let out = bin()
        .arg("allan")
        .arg(&csv)
        .arg("--json")
        .arg("--model")
        .arg(&model)
        .output()
        .unwrap();
    common::assert_ok(&out);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let g = &v["gyros"][0];
    for k in [
        "arw_dpsh",
        "bias_instability_dph",
        "rrw_dphsh",
        "noise_density_rad_s_sqrthz",
    ] {
        assert!(g[k].is_number(), "missing {k}");
    }
    // The array preset: ARW 6 deg/sqrt(h), white correlation 0.4.
    let arw = g["arw_dpsh"].as_f64().unwrap();
    assert!((arw / 6.0 - 1.0).abs() < 0.05, "ARW {arw}");
    let rho = v["white_correlation"][0][1].as_f64().unwrap();
    assert!((rho - 0.4).abs() < 0.05, "rho {rho}");
    // Every parameter has a 95 % interval around its value (bootstrap copies by default).
    assert_eq!(v["bootstrap_copies"], 20);
    let ci = g["arw_dpsh_ci95"].as_array().unwrap();
    assert!(ci[0].as_f64().unwrap() <= arw && arw <= ci[1].as_f64().unwrap());
    let pair = &v["correlations"][0];
    let ci = pair["white_ci95"].as_array().unwrap();
    let w = pair["white"].as_f64().unwrap();
    assert!(ci[0].as_f64().unwrap() <= w && w <= ci[1].as_f64().unwrap());
    let p = &g["curve"][0];
    assert!(p["adev_lo_dps"].as_f64() < p["adev_dps"].as_f64());
    assert!(p["adev_hi_dps"].as_f64() > p["adev_dps"].as_f64());
    // No bias instability fitted from two minutes of this preset: no Gauss-Markov term.
    assert!(
        g["bias_instability_tau_s"].is_null() || g["bias_instability_dph"].as_f64() > Some(0.0)
    );
    // The model file is read by the simulator without edits.
    let out = bin()
        .args(["sim", "csv", "--seconds", "1", "--noise-model"])
        .arg(&model)
        .arg("--output")
        .arg(dir.path().join("again.csv"))
        .output()
        .unwrap();
    common::assert_ok(&out);
    // Octave curve with the total deviation; a PNG plot (and SVG); another name is refused.
    let png = dir.path().join("allan.png");
    let svg = dir.path().join("allan.svg");
    let out = bin()
        .arg("allan")
        .arg(&csv)
        .args(["--json", "--bootstrap", "0", "--taus", "octave", "--plot"])
        .arg(&png)
        .output()
        .unwrap();
    common::assert_ok(&out);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let curve = v["gyros"][0]["curve"].as_array().unwrap();
    assert!(curve.len() >= 10, "{} octave points", curve.len());
    for w in curve.windows(2) {
        let ratio = w[1]["tau_s"].as_f64().unwrap() / w[0]["tau_s"].as_f64().unwrap();
        assert!((ratio - 2.0).abs() < 1e-9, "octave step {ratio}");
    }
    let tot = curve[0]["totdev_dps"].as_f64().unwrap();
    let adev = curve[0]["adev_dps"].as_f64().unwrap();
    assert!(
        (tot / adev - 1.0).abs() < 0.01,
        "totdev {tot} vs adev {adev} at the first tau"
    );
    let bytes = std::fs::read(&png).unwrap();
    assert!(bytes.starts_with(b"\x89PNG\r\n\x1a\n") && bytes.len() > 10_000);
    let out = bin()
        .arg("allan")
        .arg(&csv)
        .args(["--bootstrap", "0", "--plot"])
        .arg(&svg)
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(text.starts_with("<svg") && text.contains("Allan deviation, deg/h"));
    let out = bin()
        .arg("allan")
        .arg(&csv)
        .args(["--bootstrap", "0", "--plot", "x.jpg"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("x.jpg: plots are written as .svg or .png")
    );
    // A bad cell is named by line and column.
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines: Vec<&str> = text.lines().collect();
    lines[5] = "0.02,1.0,oops,1.0";
    std::fs::write(&csv, lines.join("\n")).unwrap();
    let out = bin().arg("allan").arg(&csv).output().unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("rec.csv:6: column 3 `g1`"), "{err}");
}

#[test]
fn calibrate_recovers_scale_factor_and_null_from_a_rate_table_session() {
    // The simulated table steps every 3 s; the session starts a little after the board
    // powers up, so each segment keeps 1 s of margin on both sides.
    let (sim, link, dir) =
        start_sim(&["--scale-factor", "4.1", "--profile", "steps:3:0,60,-60,120"]);
    let csv = dir.path().join("table.csv");
    let out = bin()
        .args([
            "run",
            "--quiet",
            "--seconds",
            "12",
            "--out",
            "csv",
            "--raw",
            "--estimator",
            "none",
            "--uart",
        ])
        .arg(&link)
        .arg("--output")
        .arg(&csv)
        .output()
        .unwrap();
    common::assert_ok(&out);
    sim.wait_with_output().unwrap();
    let out = bin()
        .arg("calibrate")
        .arg(&csv)
        .args(["--segment", "0.6,1.9,0", "--segment", "3.6,4.9,60"])
        .args([
            "--segment",
            "6.6,7.9,-60",
            "--segment",
            "9.6,10.9,120",
            "--json",
        ])
        .output()
        .unwrap();
    common::assert_ok(&out);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let ch = v["channels"].as_array().unwrap();
    assert_eq!(ch.len(), 3);
    for (i, c) in ch.iter().enumerate() {
        let sf = c["scale_factor_mv_per_dps"].as_f64().unwrap();
        let null = c["null_v"].as_f64().unwrap();
        assert!((sf - 4.1).abs() < 1e-3, "gyro {i}: scale factor {sf}");
        // The simulator's true nulls: 2.5 + 0.012 i.
        assert!(
            (null - (2.5 + 0.012 * i as f64)).abs() < 1e-4,
            "gyro {i}: null {null}"
        );
        assert!(c["nonlinearity_pct_fs"].as_f64().unwrap() < 0.05);
    }
    // Four segments at only two distinct rates determine a line, not a quadratic term: it
    // is left out and the user told why (issue 15), in the JSON, the file and on stderr.
    let two_rates = ["0.6,1.2,0", "1.3,1.9,0", "3.6,4.2,60", "4.3,4.9,60"];
    let mut cmd = bin();
    cmd.arg("calibrate").arg(&csv);
    for s in two_rates {
        cmd.args(["--segment", s]);
    }
    let board = dir.path().join("board.toml");
    let out = cmd
        .arg("--json")
        .arg("--output")
        .arg(&board)
        .output()
        .unwrap();
    common::assert_ok(&out);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("quadratic term not fitted: the segments hold 2 distinct rates"),
        "{err}"
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for c in v["channels"].as_array().unwrap() {
        assert!(c["quadratic_v_per_dps2"].is_null(), "{c}");
        assert!(
            c["left_out"][0]
                .as_str()
                .unwrap()
                .contains("2 distinct rates")
        );
        assert!((c["scale_factor_mv_per_dps"].as_f64().unwrap() - 4.1).abs() < 1e-3);
    }
    let text = std::fs::read_to_string(&board).unwrap();
    assert!(
        !text.contains("quadratic term 0") && !text.contains("V/(deg/s)^2"),
        "{text}"
    );
    assert!(text.contains("quadratic term not fitted"), "{text}");
}

/// Every fault kind of a UART link over 60 s (bus-off is CAN's: tests/can.rs): the bridge
/// keeps running, received + counted lost = sent, every gyro fault is isolated within 1 s of
/// its first faulty sample and taken back after, and the events are in the output and the
/// session.
#[test]
fn every_fault_over_a_minute_is_survived_counted_and_isolated() {
    // Random damage is kept rare: a frame lost right before the board reset cannot be seen
    // by anyone (the sequence numbers start again), so accounting is exact only without one.
    let faults = [
        "garbage@3",
        "duplicate@5",
        "reorder@7",
        "reset@16",
        "stuck@24+2:1",
        "bias-jump@32:2=0.5",
        "noise-burst@40+2:3=1",
        "dead@48+2:0",
    ];
    let mut args: Vec<&str> = vec!["--gyros", "4", "--seed", "5", "--corrupt", "2e-6"];
    args.extend(["--drop", "2e-4", "--stall-at", "9", "--stall-for", "2.5"]);
    args.extend(["--unplug-at", "13", "--replug-after", "0.5"]);
    for f in &faults {
        args.extend(["--fault", f]);
    }
    let (sim, link, dir) = start_sim(&args);
    let jsonl = dir.path().join("out.jsonl");
    let session = dir.path().join("faults.mcap");
    let out = bin()
        .args([
            "run",
            "--quiet",
            "--json-stats",
            "--seconds",
            "58",
            "--uart",
        ])
        .arg(&link)
        .arg("--jsonl")
        .arg(&jsonl)
        .arg("--record")
        .arg(&session)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let s = last_json(&out.stderr);
    let sim_out = sim.wait_with_output().unwrap();
    let sim_err = String::from_utf8_lossy(&sim_out.stderr).to_string();
    let sim_stats = last_json(&sim_out.stderr);
    assert!(s["error"].is_null(), "{s}");
    // Accounting: every sequence number the board used was received or counted lost.
    let (received, lost) = (
        s["frames"].as_u64().unwrap(),
        s["frames_lost"].as_u64().unwrap(),
    );
    assert_eq!(
        received + lost,
        sim_stats["frames_sent"].as_u64().unwrap(),
        "{s}\n{sim_stats}"
    );
    let inj = &sim_stats["injected"];
    for k in ["garbage_bursts", "duplicated", "reordered", "resets"] {
        assert_eq!(inj[k], 1, "{k}: {inj}");
    }
    assert_eq!(inj["gyro_faults"], 4, "{inj}");
    assert_eq!(
        (s["duplicates"].as_u64(), s["reordered"].as_u64()),
        (Some(1), Some(1))
    );
    assert_eq!(s["seq_resets"], 1, "{s}");
    assert_eq!(s["reconnects"], 2, "stall and unplug: {s}");
    // The garbage fails COBS or the CRC (whichever), and the decoder resyncs.
    assert!(s["resyncs"].as_u64().unwrap() >= 1, "the garbage: {s}");
    assert_eq!(s["gyro_isolations"], 4, "{s}\n{err}");
    assert_eq!(s["gyro_readmissions"], 4, "{s}\n{err}");
    assert_eq!(s["gyros_isolated"], serde_json::json!([]), "{s}");
    // Lines: gaps flagged where they are, the late sample marked, board time forward.
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(&jsonl)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len() as u64, s["samples"].as_u64().unwrap());
    let late: Vec<&serde_json::Value> = lines.iter().filter(|l| l["late"] == true).collect();
    assert_eq!(late.len(), 1);
    assert!(
        late[0].get("fused_dps").is_none(),
        "no estimate for a late sample"
    );
    let flagged: u64 = lines
        .iter()
        .map(|l| l["lost_before"].as_u64().unwrap_or(0))
        .sum();
    assert!(
        flagged >= 2500,
        "the stall and the unplug lose ~3000 frames: {flagged}"
    );
    let mut last: Option<&serde_json::Value> = None;
    for l in lines.iter().filter(|l| l["late"] != true) {
        let t = l["board_time_ns"].as_u64().unwrap();
        if let Some(p) = last {
            let t0 = p["board_time_ns"].as_u64().unwrap();
            assert!(t > t0, "board time went back from {p}\nto {l}\n{err}");
        }
        last = Some(l);
    }
    // Isolation within 1 s of the first faulty sample (the sim names its sequence number;
    // every gyro fault comes after the reset, so the last line with that seq is the one).
    for (gyro, spec) in [
        (1, "stuck@24+2:1"),
        (2, "bias-jump@32:2"),
        (3, "noise-burst@40+2:3"),
        (0, "dead@48+2:0"),
    ] {
        let seq: u64 = sim_err
            .lines()
            .find_map(|l| {
                l.split(&format!("fault {spec} started before sample seq "))
                    .nth(1)
            })
            .unwrap_or_else(|| panic!("{spec} not logged: {sim_err}"))
            .trim()
            .parse()
            .unwrap();
        let start = lines
            .iter()
            .rposition(|l| l["seq"].as_u64() == Some(seq))
            .unwrap_or_else(|| panic!("seq {seq} not received"));
        let t0 = lines[start]["board_time_ns"].as_u64().unwrap();
        let isolated = lines[start..]
            .iter()
            .find(|l| {
                l["isolated"]
                    .as_array()
                    .is_some_and(|a| a.contains(&serde_json::json!(gyro)))
            })
            .unwrap_or_else(|| panic!("gyro {gyro} never isolated"));
        let dt = (isolated["board_time_ns"].as_u64().unwrap() - t0) as f64 * 1e-9;
        assert!(
            dt < 1.0,
            "gyro {gyro} ({spec}) isolated {dt} s after its fault"
        );
        assert!(isolated["drift_dps"][gyro].is_null());
    }
    // The events are in the session's log.
    let bytes = std::fs::read(&session).unwrap();
    let log: Vec<String> = mcap::MessageStream::new(&bytes)
        .unwrap()
        .filter_map(|m| m.ok())
        .filter(|m| m.channel.topic == "/log")
        .map(|m| String::from_utf8_lossy(&m.data).to_string())
        .collect();
    for what in ["isolated", "taken back", "board reset", "link lost"] {
        assert!(
            log.iter().any(|l| l.contains(what)),
            "{what} not in /log: {log:?}"
        );
    }
}

/// A stdout whose reader stops (`run ... | sleep 30`, issue 14, item 1): SIGINT still ends
/// the run at once, the session holds every sample, and what stdout did not take is counted
/// (`output_dropped`), never a hang.
#[test]
fn a_stopped_stdout_reader_neither_hangs_the_run_nor_empties_the_recording() {
    let (sim, link, dir) = start_sim(&["--seed", "5"]);
    let rec = dir.path().join("s.mcap");
    let mut run = bin()
        .args(["run", "--quiet", "--json-stats", "--raw", "--uart"])
        .arg(&link)
        .arg("--record")
        .arg(&rec)
        // Piped and never read: the pipe fills within a second.
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_secs(3));
    let t0 = std::time::Instant::now();
    let k = std::process::Command::new("kill")
        .args(["-INT", &run.id().to_string()])
        .status()
        .unwrap();
    assert!(k.success());
    let status = loop {
        if let Some(s) = run.try_wait().unwrap() {
            break s;
        }
        assert!(
            t0.elapsed() < std::time::Duration::from_secs(8),
            "the bridge ignored SIGINT with its stdout full"
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    };
    let took = t0.elapsed().as_secs_f64();
    let out = run.wait_with_output().unwrap();
    assert!(status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    // The stop acknowledged at once; the stuck stdout given 1 s to drain. A loaded machine
    // may take longer: the bound only says "no hang".
    assert!(took < 6.0, "SIGINT took {took:.1} s");
    let stats = last_json(&out.stderr);
    assert!(stats["output_dropped"].as_u64().unwrap() > 0, "{stats}");
    let _ = sim.wait_with_output();
    let info = bin().arg("info").arg(&rec).arg("--json").output().unwrap();
    let info: serde_json::Value = serde_json::from_slice(&info.stdout).unwrap();
    let recorded = info["messages"]["/gyro/samples"].as_u64().unwrap();
    assert_eq!(recorded, stats["samples"].as_u64().unwrap(), "{info}");
    assert!(recorded > 2500, "{recorded} samples recorded in 3 s");
}

/// Issue 14, item 5: a command never writes over its own input, and a file it makes is put
/// in place only when complete.
#[test]
fn commands_refuse_to_overwrite_their_input_and_leave_no_half_written_file() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let s = d.join("s.mcap");
    std::fs::copy(
        concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/uart-v0.1.mcap"),
        &s,
    )
    .unwrap();
    std::fs::create_dir(d.join("sub")).unwrap();
    let before = std::fs::read(&s).unwrap();
    let refused = |args: &[&str], why: &str| {
        let out = bin().current_dir(d).args(args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} succeeded");
        assert!(err.contains(why), "{args:?}: {err}");
    };
    let input = "that is the input";
    refused(&["export", "s.mcap", "--csv", "s.mcap"], input);
    refused(&["export", "s.mcap", "--mcap", "./sub/../s.mcap"], input);
    refused(&["replay", "s.mcap", "--output", "s.mcap"], input);
    refused(
        &["export", "s.mcap", "--csv", "o.csv", "--candump", "o.csv"],
        "give each output its own file",
    );
    let r = d.join("r.csv");
    std::fs::write(&r, "time_s,a\n0,1\n").unwrap();
    refused(&["allan", "r.csv", "--model", "r.csv"], input);
    refused(&["calibrate", "r.csv", "--output", "r.csv"], input);
    refused(
        &[
            "run",
            "--uart",
            "/nonexistent",
            "--record",
            "x.mcap",
            "--output",
            "x.mcap",
        ],
        "give each output its own file",
    );
    assert_eq!(
        std::fs::read(&s).unwrap(),
        before,
        "the session was touched"
    );
    assert_eq!(std::fs::read_to_string(&r).unwrap(), "time_s,a\n0,1\n");
    // A damaged session that stops `export --mcap` leaves the old output as it was.
    let bad = d.join("bad.mcap");
    std::fs::write(&bad, b"not an MCAP file at all").unwrap();
    let out = d.join("out.mcap");
    std::fs::write(&out, b"keep").unwrap();
    let st = bin()
        .current_dir(d)
        .args(["export", "bad.mcap", "--mcap", "out.mcap"])
        .output()
        .unwrap();
    assert!(!st.status.success());
    assert_eq!(std::fs::read(&out).unwrap(), b"keep");
    // A good export is in place, and nothing temporary is left beside it.
    let ok = bin()
        .current_dir(d)
        .args(["export", "s.mcap", "--csv", "s.csv", "--mcap", "copy.mcap"])
        .output()
        .unwrap();
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    assert!(
        std::fs::read_to_string(d.join("s.csv"))
            .unwrap()
            .starts_with("seq,")
    );
    let left: Vec<_> = std::fs::read_dir(d)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".part"))
        .collect();
    assert!(left.is_empty(), "{left:?}");
}

/// Issue 14 (panics): a float from outside is checked at the edge, with a message naming
/// the flag; nothing panics (exit 101).
#[test]
fn nan_infinite_and_negative_numbers_are_refused_naming_the_flag() {
    let session = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/uart-v0.1.mcap");
    for args in [
        &["run", "--uart", "/nonexistent", "--seconds", "nan"][..],
        &["run", "--uart", "/nonexistent", "--seconds", "inf"],
        &["run", "--uart", "/nonexistent", "--seconds", "1e300"],
        &["run", "--uart", "/nonexistent", "--seconds=-1"],
        &["run", "--uart", "/nonexistent", "--paper-rho", "5"],
        &["run", "--uart", "/nonexistent", "--jerk-psd=-1"],
        &["replay", session, "--speed", "1e-300"],
        &[
            "sim",
            "uart",
            "--link",
            "/nonexistent/x",
            "--clock-ppm",
            "nan",
        ],
        &[
            "calibrate",
            "x.csv",
            "--segment",
            "1,4,nan",
            "--segment",
            "5,8,10",
        ],
    ] {
        let out = bin().args(args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && out.status.code() != Some(101),
            "{args:?}: exit {:?}: {err}",
            out.status.code()
        );
        let flag = args.iter().rev().find(|a| a.starts_with("--")).unwrap();
        let flag = flag.split('=').next().unwrap();
        assert!(
            err.contains(flag) && !err.contains("panicked"),
            "{args:?}: {err}"
        );
    }
}

/// Issue 14 (input files): a FIFO, a device or an oversized configuration file is refused
/// at once, never read for ever.
#[test]
fn fifos_devices_and_huge_config_files_are_refused_at_once() {
    let dir = tempfile::tempdir().unwrap();
    let fifo = dir.path().join("board.toml");
    assert!(
        std::process::Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap()
            .success()
    );
    let big = dir.path().join("model.toml");
    std::fs::write(&big, vec![b'#'; 2 << 20]).unwrap();
    let fifo_s = fifo.to_str().unwrap();
    let big_s = big.to_str().unwrap();
    for (args, why) in [
        (
            &["run", "--uart", "/nonexistent", "--board", fifo_s][..],
            "not a regular file",
        ),
        (
            &["run", "--uart", "/nonexistent", "--board", "/dev/zero"],
            "not a regular file",
        ),
        (&["allan", "/dev/zero"], "not a regular file"),
        (&["info", fifo_s], "not a regular file"),
        (
            &[
                "sim",
                "uart",
                "--link",
                "/nonexistent/x",
                "--noise-model",
                big_s,
            ],
            "configuration file",
        ),
    ] {
        let mut child = bin()
            .args(args)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let t0 = std::time::Instant::now();
        let status = loop {
            if let Some(s) = child.try_wait().unwrap() {
                break s;
            }
            if t0.elapsed() > std::time::Duration::from_secs(20) {
                let _ = child.kill();
                panic!("{args:?} hung");
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        };
        let mut err = String::new();
        std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut err).unwrap();
        assert!(!status.success(), "{args:?}");
        assert!(err.contains(why), "{args:?}: {err}");
    }
}

/// Issue 15, item 6: `--max-loss` fails a run that lost more than its share of samples with
/// exit 3 (after the run, its counters printed), and passes one within it; `--help` lists
/// every exit code.
#[test]
fn max_loss_fails_a_lossy_run_with_exit_3() {
    for (max, code) in [("0.01", 3), ("0.5", 0)] {
        let (mut sim, link, _dir) = start_sim(&["--drop", "0.05", "--seed", "4"]);
        let out = bin()
            .args([
                "run",
                "--quiet",
                "--json-stats",
                "--seconds",
                "2",
                "--max-loss",
                max,
            ])
            .arg("--uart")
            .arg(&link)
            .output()
            .unwrap();
        let _ = sim.wait();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(code), "--max-loss {max}: {err}");
        assert!(
            err.contains("\"frames_lost\""),
            "the counters are printed first: {err}"
        );
        if code == 3 {
            assert!(err.contains("over --max-loss 1.000 %"), "{err}");
        }
    }
    let help = bin().arg("--help").output().unwrap();
    let help = String::from_utf8_lossy(&help.stdout);
    for code in [
        "0  success",
        "1  failure",
        "2  bad usage",
        "3  run --max-loss",
    ] {
        assert!(help.contains(code), "{help}");
    }
}

/// Issue 15, item 2: with `--give-up-after`, a board that went away and does not come back
/// ends the run (exit 1, naming it) instead of a reconnection for ever.
#[test]
fn give_up_after_ends_a_run_whose_board_went_away() {
    let (mut sim, link, _dir) =
        start_sim(&["--seed", "2", "--unplug-at", "1", "--replug-after", "30"]);
    let t = std::time::Instant::now();
    let out = bin()
        .args(["run", "--quiet", "--give-up-after", "1", "--uart"])
        .arg(&link)
        .output()
        .unwrap();
    let took = t.elapsed().as_secs_f64();
    let _ = sim.kill();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("not back after 1 s (--give-up-after)"),
        "{err}"
    );
    assert!(took < 5.0, "took {took} s");
}

/// Issue 15: a reader that closes our stdout (`| head -1`) ends `info`, `replay` and `run`
/// quietly, exit 0 (`info` panicked, `run` and `replay` failed with "Broken pipe"); the
/// run's session is finished.
#[test]
fn a_closed_stdout_ends_a_command_quietly() {
    let fx = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/uart-v0.1.mcap");
    let first_line_then_close = |cmd: &mut std::process::Command| {
        let mut child = cmd
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let mut line = String::new();
        BufReader::new(child.stdout.take().unwrap())
            .read_line(&mut line)
            .unwrap();
        // The reader goes away here (dropped).
        let out = child.wait_with_output().unwrap();
        (
            line,
            out.status.code(),
            String::from_utf8_lossy(&out.stderr).to_string(),
        )
    };
    let (line, code, err) = first_line_then_close(bin().arg("info").arg(&fx).arg("--json"));
    assert_eq!((line.trim(), code), ("{", Some(0)), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    let (line, code, err) = first_line_then_close(bin().arg("replay").arg(&fx));
    assert!(line.starts_with("{\"seq\""), "{line}");
    assert_eq!(code, Some(0), "{err}");
    let (_sim, link, dir) = start_sim(&["--seed", "3"]);
    let rec = dir.path().join("s.mcap");
    let (line, code, err) = first_line_then_close(
        bin()
            .args(["run", "--quiet", "--seconds", "30", "--record"])
            .arg(&rec)
            .arg("--uart")
            .arg(&link),
    );
    assert!(line.starts_with("{\"seq\""), "{line}");
    assert_eq!(code, Some(0), "{err}");
    let info = bin().arg("info").arg(&rec).arg("--json").output().unwrap();
    let info: serde_json::Value = serde_json::from_slice(&info.stdout).unwrap();
    assert_eq!(info["recovered"], false, "the session is finished: {info}");
}

#[test]
fn a_rate_the_line_cannot_carry_is_warned_and_its_lost_samples_counted() {
    // 32 gyros at 1 kHz need 114 kB/s; 921600 baud carries 92 kB/s.
    let (sim, link, _dir) = start_sim(&["--gyros", "32", "--rate", "1000", "--seed", "2"]);
    let out = common::run_uart(&link, &[&"--quiet", &"--json-stats", &"--seconds", &"3"]);
    let s = last_json(&out.stderr);
    let sim_out = sim.wait_with_output().unwrap();
    let sim_err = String::from_utf8_lossy(&sim_out.stderr);
    assert!(
        sim_err.contains("carries at most 808 Hz"),
        "no warning with the largest rate: {sim_err}"
    );
    let sim_stats = last_json(&sim_out.stderr);
    let overruns = sim_stats["tx_overruns"].as_u64().unwrap();
    assert!(overruns > 300, "{overruns} overruns");
    // Every sample the board took is numbered: the ones the line could not carry are the
    // bridge's counted gaps, none unaccounted.
    // (On a UART every frame is numbered: samples, board info and acks.)
    let received = s["frames"].as_u64().unwrap();
    let lost = s["frames_lost"].as_u64().unwrap();
    assert!(s["seq_gaps"].as_u64().unwrap() > 0);
    let span = s["seq_last"].as_u64().unwrap() - s["seq_first"].as_u64().unwrap() + 1;
    assert_eq!(received + lost, span, "{s}");
    let sent = sim_stats["frames_sent"].as_u64().unwrap();
    assert!(sent - span <= 20, "{sent} taken, {span} seen");
    assert!(
        lost.abs_diff(overruns) <= 20,
        "{lost} lost, {overruns} overruns"
    );
}

#[test]
fn a_count_outside_the_adcs_range_is_flagged_and_not_calibrated() {
    // A 16-bit unipolar ADC (0 ..= 65535) whose gyro 1 sends 70000 for 50 ms.
    let (sim, link, _dir) = start_sim(&[
        "--adc-bits",
        "16",
        "--seed",
        "3",
        "--fault",
        "raw-count@1+0.05:1=70000",
    ]);
    let out = bin()
        .args(["run", "--uart"])
        .arg(&link)
        .args(["--seconds", "2", "--json-stats"])
        .output()
        .unwrap();
    common::assert_ok(&out);
    sim.wait_with_output().unwrap();
    let stats = last_json(&out.stderr);
    let bad = stats["counts_out_of_range"].as_u64().unwrap();
    assert!((40..=60).contains(&bad), "{bad} samples out of range");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("gyro 1 count 70000 is outside the ADC's 0 ..= 65535"),
        "{err}"
    );
    let lines: Vec<serde_json::Value> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let flagged: Vec<&serde_json::Value> = lines
        .iter()
        .filter(|l| l.get("out_of_range").is_some())
        .collect();
    assert_eq!(flagged.len() as u64, bad);
    for l in &flagged {
        assert_eq!(l["out_of_range"], serde_json::json!([1]), "{l}");
        assert!(l["rate_dps"][1].is_null(), "{l}");
        assert!(
            l["rate_dps"][0].is_f64() && l["rate_dps"][2].is_f64(),
            "{l}"
        );
        assert!(
            l.get("fused_dps").is_none(),
            "an estimate from a bad count: {l}"
        );
    }
    // Nothing else is off: no rate anywhere near what 70000 counts would give.
    for l in &lines {
        for r in l["rate_dps"].as_array().unwrap() {
            assert!(r.is_null() || r.as_f64().unwrap().abs() < 100.0, "{l}");
        }
    }
}

#[test]
fn messages_name_every_choice_and_no_rust_names_show() {
    // `run` with no link names all three.
    let out = bin().args(["run", "--seconds", "1"]).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("--uart") && err.contains("--slcan") && err.contains("--can"),
        "{err}"
    );
    // A session's link for people, not a Rust debug print.
    let fixture = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/slcan-v0.1.mcap"
    );
    let out = bin().args(["info", fixture]).output().unwrap();
    common::assert_ok(&out);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("link SLCAN (base 0x100, 1000 kbit/s)"),
        "{text}"
    );
    assert!(
        !text.contains("Slcan {") && !text.contains("bitrate_index"),
        "{text}"
    );
    // The demo's banner: the preset and profile as the command line writes them.
    let out = bin().args(["demo", "--seconds", "0.5"]).output().unwrap();
    common::assert_ok(&out);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("preset mpu6000, profile static:10") && !err.contains("Mpu6000"),
        "{err}"
    );
    // `sim can` where SocketCAN is missing says how to get vcan (on a machine that has it
    // and lets us create the interface, the simulator starts instead: nothing to check).
    let out = bin()
        .args(["sim", "can", "--iface", "gbtest0", "--seconds", "0.2"])
        .output()
        .unwrap();
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("modprobe vcan"), "{err}");
    }
}

/// Issue 15, leaving it running: run's options from gyrobridge.toml in the working
/// directory, GYROBRIDGE_* variables over it, the command line over both; a key that is not
/// an option names the file and line (exit 2).
#[test]
fn run_options_come_from_the_config_file_the_environment_and_the_command_line_in_that_order() {
    let (sim, link, dir) = start_sim(&["--rate", "500", "--seed", "2"]);
    let cfg = format!(
        "# a bench\n[run]\nuart = {:?}\nseconds = 0.6\nquiet = true\njson-stats = true\nestimator = \"none\"\n",
        link.display().to_string()
    );
    std::fs::write(dir.path().join("gyrobridge.toml"), cfg).unwrap();
    let elapsed = |out: &std::process::Output| -> f64 {
        let err = String::from_utf8_lossy(&out.stderr);
        let stats: serde_json::Value = serde_json::from_str(err.lines().last().unwrap()).unwrap();
        stats["elapsed_s"].as_f64().unwrap()
    };
    // The file alone, but the environment's seconds.
    let out = bin()
        .arg("run")
        .current_dir(dir.path())
        .env("GYROBRIDGE_SECONDS", "1.8")
        .output()
        .unwrap();
    common::assert_ok(&out);
    sim.wait_with_output().unwrap();
    let t = elapsed(&out);
    assert!(
        (1.6..2.8).contains(&t),
        "GYROBRIDGE_SECONDS=1.8 over the file's 0.6: {t} s"
    );
    let first = String::from_utf8_lossy(&out.stdout);
    let first: serde_json::Value = serde_json::from_str(first.lines().next().unwrap()).unwrap();
    assert!(
        first.get("fused_dps").is_none(),
        "the file's estimator = none"
    );
    // The command line over both.
    let (sim, link2, _d) = start_sim(&["--rate", "500", "--seed", "3"]);
    let out = bin()
        .args(["run", "--seconds", "0.6", "--uart"])
        .arg(&link2)
        .current_dir(dir.path())
        .env("GYROBRIDGE_SECONDS", "1.8")
        .output()
        .unwrap();
    common::assert_ok(&out);
    sim.wait_with_output().unwrap();
    let t = elapsed(&out);
    assert!(t < 1.5, "--seconds 0.6 over the environment's 1.8: {t} s");
    // A key that is not an option.
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "[run]\nseconds = 1\ngive-up = 3\n").unwrap();
    let out = bin().args(["run", "--config"]).arg(&bad).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("bad.toml:3: `give-up` is not a run option"),
        "{err}"
    );
}

/// Shell completions that bash parses, and manual pages that groff renders without a
/// warning, both from the clap definition (so they cannot drift from --help).
#[test]
fn completions_and_man_pages_load_in_bash_and_groff() {
    let out = bin().args(["completions", "bash"]).output().unwrap();
    common::assert_ok(&out);
    let script = String::from_utf8(out.stdout).unwrap();
    assert!(script.contains("--give-up-after") && script.contains("--max-loss"));
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("gyrobridge.bash");
    std::fs::write(&path, &script).unwrap();
    let check = std::process::Command::new("bash")
        .arg("-n")
        .arg(&path)
        .output()
        .unwrap();
    common::assert_ok(&check);
    for page in [None, Some("run")] {
        let out = bin().arg("man").args(page).output().unwrap();
        common::assert_ok(&out);
        let Ok(mut groff) = std::process::Command::new("groff")
            .args(["-man", "-Tutf8", "-ww", "-rHY=0", "-P-cbou"])
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
        else {
            panic!("groff is needed (Debian: groff-base, installed by .ci/run)");
        };
        std::io::Write::write_all(groff.stdin.as_mut().unwrap(), &out.stdout).unwrap();
        let shown = groff.wait_with_output().unwrap();
        common::assert_ok(&shown);
        assert_eq!(String::from_utf8_lossy(&shown.stderr), "", "groff warned");
        let text = String::from_utf8_lossy(&shown.stdout);
        match page {
            None => assert!(text.contains("completions") && text.contains("Exit codes")),
            Some(_) => assert!(
                text.contains("give-up-after") && text.contains("GYROBRIDGE_GIVE_UP_AFTER"),
                "{text}"
            ),
        }
    }
    let out = bin().args(["man", "nosuch"]).output().unwrap();
    assert!(!out.status.success());
}

/// The example systemd unit verifies (systemd-analyze) and its bench configuration runs.
#[test]
fn the_example_systemd_unit_verifies_and_its_bench_config_runs() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/systemd");
    let dir = tempfile::tempdir().unwrap();
    let unit = std::fs::read_to_string(root.join("gyrobridge@.service"))
        .unwrap()
        .replace(
            "/usr/local/bin/gyrobridge",
            env!("CARGO_BIN_EXE_gyrobridge"),
        );
    std::fs::write(dir.path().join("gyrobridge@.service"), unit).unwrap();
    let verify = std::process::Command::new("systemd-analyze")
        .arg("verify")
        .arg(dir.path().join("gyrobridge@bench1.service"))
        .output()
        .expect("systemd-analyze (Debian: systemd)");
    common::assert_ok(&verify);
    assert_eq!(
        String::from_utf8_lossy(&verify.stderr),
        "",
        "systemd-analyze warned"
    );
    // Its configuration, with the board and the directory of this machine.
    let (sim, link, sdir) = start_sim(&["--rate", "500", "--seed", "4"]);
    let rec = sdir.path().join("rec");
    std::fs::create_dir(&rec).unwrap();
    let out = bin()
        .arg("run")
        .arg("--config")
        .arg(root.join("bench.toml"))
        .arg("--uart")
        .arg(&link)
        .args(["--seconds", "0.8", "--record"])
        .arg(format!("{}/", rec.display()))
        .output()
        .unwrap();
    common::assert_ok(&out);
    sim.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    let stats: serde_json::Value = serde_json::from_str(err.lines().last().unwrap()).unwrap();
    assert!(stats["samples"].as_u64().unwrap() > 200, "{err}");
    assert_eq!(
        std::fs::read_dir(&rec).unwrap().count(),
        1,
        "one session file"
    );
}

/// Issue 15, serial line options: `run --parity even --stop-bits 2 --flow software` sets the
/// line so (stop bits and flow control read back from the pty's own termios), and `--dtr off` on a pseudo-terminal,
/// which has no modem lines, is said, not failed on.
#[test]
fn serial_line_options_set_the_line_and_a_pty_without_modem_lines_is_told() {
    use nix::sys::termios::{ControlFlags, InputFlags, tcgetattr};
    let pty = nix::pty::openpty(None, None).unwrap();
    let slave = nix::unistd::ttyname(&pty.slave).unwrap();
    let run = bin()
        .args(["run", "--seconds", "2", "--quiet", "--uart"])
        .arg(&slave)
        .args([
            "--parity",
            "even",
            "--stop-bits",
            "2",
            "--flow",
            "software",
            "--dtr",
            "off",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Our descriptor of the slave stays valid while the bridge holds it exclusively.
    let mut seen = None;
    for _ in 0..100 {
        let t = tcgetattr(&pty.slave).unwrap();
        if t.control_flags.contains(ControlFlags::CSTOPB) {
            seen = Some(t);
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    // Two stop bits; Linux's pty driver forces 8 bits without parity (pty.c), so parity
    // cannot be read back here.
    let t = seen.expect("the bridge set two stop bits on the line");
    assert!(
        t.input_flags.contains(InputFlags::IXON | InputFlags::IXOFF),
        "XON/XOFF"
    );
    assert!(!t.control_flags.contains(ControlFlags::CRTSCTS));
    let out = run.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("--dtr:") && err.contains("a pseudo-terminal, which has no modem lines"),
        "{err}"
    );
    drop(pty);
    let out = bin()
        .args([
            "run",
            "--uart",
            "/dev/null",
            "--flow",
            "hardware",
            "--rts",
            "on",
        ])
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&out.stderr).contains("--rts: with --flow hardware"));
}

/// The fused rate's rms after the first second, deg/s, of a `run --out csv` file.
fn fused_rms_dps(csv: &std::path::Path) -> f64 {
    let text = std::fs::read_to_string(csv).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let (t, f) = (
        header.iter().position(|c| *c == "board_time_ns").unwrap(),
        header.iter().position(|c| *c == "fused_dps").unwrap(),
    );
    let v: Vec<f64> = lines
        .map(|l| l.split(',').collect::<Vec<_>>())
        .filter(|c| c[t].parse::<f64>().unwrap() > 1e9)
        .map(|c| c[f].parse::<f64>().unwrap())
        .collect();
    (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
}

#[test]
fn calibrate_temperature_fits_a_chamber_ramp_and_the_bridge_compensates_with_it() {
    // A 40 degC ramp in 12 s at rest (MPU-6000 gyros: hundreds of deg/h per degC).
    let ramp = ["--temperature", "ramp:5,45,0.2", "--seed", "4"];
    let run = |link: &std::path::Path, csv: &std::path::Path, board: Option<&std::path::Path>| {
        let mut cmd = bin();
        cmd.args([
            "run",
            "--quiet",
            "--seconds",
            "14",
            "--out",
            "csv",
            "--uart",
        ])
        .arg(link)
        .arg("--output")
        .arg(csv);
        if let Some(b) = board {
            cmd.arg("--board").arg(b);
        }
        common::assert_ok(&cmd.output().unwrap());
    };
    let (sim, link, dir) = start_sim(&ramp);
    let raw = dir.path().join("ramp.csv");
    run(&link, &raw, None);
    let sim_err = String::from_utf8(sim.wait_with_output().unwrap().stderr).unwrap();
    // The coefficients the simulator gave its gyros.
    let truth: Vec<f64> = sim_err
        .lines()
        .filter_map(|l| l.split("bias_dph_per_c = ").nth(1))
        .map(|r| r.split(',').next().unwrap().parse().unwrap())
        .collect();
    assert_eq!(truth.len(), 3, "{sim_err}");
    let fit_file = dir.path().join("thermal.toml");
    let out = bin()
        .arg("calibrate")
        .arg(&raw)
        .args(["--temperature", "--block", "0.1", "--json", "--output"])
        .arg(&fit_file)
        .output()
        .unwrap();
    common::assert_ok(&out);
    let j: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for (g, t) in j["channels"].as_array().unwrap().iter().zip(&truth) {
        let c = &g["fit"]["bias_dph_per_c"];
        let (lo, hi) = (c["lo"].as_f64().unwrap(), c["hi"].as_f64().unwrap());
        assert!(lo <= *t && *t <= hi, "{g}: truth {t}");
        // Under a tenth of the MPU-6000's envelope (576 deg/h per degC) from 12 s of ramp.
        assert!(hi - lo < 57.6, "{g}: too wide");
        assert!(
            g["fit"]["scale_ppm_per_c"].is_null(),
            "no segment: no scale terms"
        );
    }
    // The same ramp again, bridged with the fitted model.
    let (sim, link, dir2) = start_sim(&ramp);
    let compensated = dir2.path().join("compensated.csv");
    run(&link, &compensated, Some(&fit_file));
    sim.wait_with_output().unwrap();
    let (before, after) = (fused_rms_dps(&raw), fused_rms_dps(&compensated));
    assert!(
        after <= before / 5.0,
        "fused rms {after} deg/s compensated against {before} uncompensated"
    );
}

/// A live run whose estimator cannot keep up says so (once a minute), naming the
/// estimator; a run that keeps up does not.
#[test]
fn a_run_that_falls_behind_the_board_warns() {
    let dir = tempfile::tempdir().unwrap();
    // 32 gyros that differ, with the bias instability as Gauss-Markov states: the default
    // estimator then runs 12 joint filters of 67 states (1.5 ms per sample in a release
    // build: far from 1 kHz).
    let mut model = String::new();
    for i in 0..32 {
        model.push_str(&format!(
            "[[gyro]]\narw_dpsh = {}\nbias_instability_dph = 4.6\nrrw_dphsh = 10.0\nbias_instability_tau_s = 50.0\n\n",
            0.3 + 0.01 * i as f64
        ));
    }
    let path = dir.path().join("model.toml");
    std::fs::write(&path, model).unwrap();
    let (sim, link, _sim_dir) = start_sim(&["--gyros", "32", "--rate", "1000", "--seed", "5"]);
    let out = bin()
        .args(["run", "--uart"])
        .arg(&link)
        .args([
            "--seconds",
            "3",
            "--quiet",
            "--output",
            "/dev/null",
            "--noise-model",
        ])
        .arg(&path)
        .output()
        .unwrap();
    drop(sim);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("falling behind") && err.contains("the adaptive estimator"),
        "{err}"
    );
    assert_eq!(err.matches("falling behind").count(), 1, "{err}");
    // The defaults at three gyros keep up.
    let (sim, link, _sim_dir) = start_sim(&["--rate", "1000", "--seed", "6"]);
    let out = bin()
        .args(["run", "--uart"])
        .arg(&link)
        .args(["--seconds", "3", "--quiet"])
        .output()
        .unwrap();
    drop(sim);
    common::assert_ok(&out);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("falling behind"), "{err}");
}
