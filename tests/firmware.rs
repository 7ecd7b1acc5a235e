//! The board's real code in the loop: the reference firmware (firmware/, on the protocol
//! crate the bridge uses) built for a Cortex-M3, booted in QEMU (`lm3s6965evb`) with its UART
//! on a pseudo-terminal, bridged by gyrobridge. Skips, saying why, where qemu-system-arm or the
//! thumbv7m-none-eabi target is missing; `.ci/run` installs both, so CI never skips it.

mod common;

use std::path::Path;
use std::process::Command;

use gyrobridge::cli::demo::{Qemu, boot_firmware};

/// One emulated board at a time: each QEMU keeps a host core busy, and this machine has two.
static ONE_QEMU: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Builds the firmware and boots it; the pty its UART0 is on. Err (why) where the tools are
/// missing.
fn boot() -> Result<(Qemu, String), String> {
    if Command::new("qemu-system-arm")
        .arg("--version")
        .output()
        .is_err()
    {
        return Err(
            "qemu-system-arm is not installed (Debian: apt-get install qemu-system-arm)".into(),
        );
    }
    let fw = Path::new(env!("CARGO_MANIFEST_DIR")).join("firmware");
    let build = Command::new(env!("CARGO"))
        .args(["build", "--release", "--quiet"])
        .current_dir(&fw)
        .env_remove("CARGO_TARGET_DIR")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&build.stderr);
    if !build.status.success()
        && err.contains("thumbv7m-none-eabi")
        && err.contains("target may not be installed")
    {
        return Err("the Rust target thumbv7m-none-eabi is not installed \
             (rustup target add thumbv7m-none-eabi)"
            .into());
    }
    assert!(build.status.success(), "firmware build failed:\n{err}");
    let elf = Path::new(env!("CARGO_MANIFEST_DIR")).join(gyrobridge::cli::demo::FIRMWARE_ELF);
    let (qemu, pty) = boot_firmware(&elf).unwrap();
    Ok((qemu, pty.display().to_string()))
}

/// One `gyrobridge run` against the firmware: its final statistics and its stderr.
fn bridge(pty: &str, args: &[&str]) -> (serde_json::Value, String) {
    let out = common::bin()
        .args([
            "run",
            "--uart",
            pty,
            "--json-stats",
            "--quiet",
            "--out",
            "jsonl",
            "--output",
            "/dev/null",
        ])
        .args(args)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "run {args:?} failed:\n{err}");
    (common::last_json(&out.stderr), err)
}

/// The firmware's counters as its status frame (code 256, sent after each start's ack) said
/// them: `results=.. bad_n=.. rx_err=.. crc=.. samples=.. dropped=..`.
fn firmware_counters(stderr: &str) -> std::collections::HashMap<String, u64> {
    let line = stderr
        .lines()
        .find(|l| l.contains("status info 256"))
        .unwrap_or_else(|| panic!("no counters status from the firmware:\n{stderr}"));
    line.split_whitespace()
        .filter_map(|kv| kv.split_once('='))
        .map(|(k, v)| (k.to_string(), v.parse().unwrap()))
        .collect()
}

fn u(v: &serde_json::Value, k: &str) -> u64 {
    v[k].as_u64()
        .unwrap_or_else(|| panic!("{k} missing in {v}"))
}

#[test]
fn the_bridge_runs_the_reference_firmware_in_an_emulated_mcu() {
    let _one = ONE_QEMU.lock().unwrap_or_else(|e| e.into_inner());
    let (_qemu, pty) = match boot() {
        Ok(b) => b,
        Err(why) => {
            eprintln!("SKIPPED: the firmware test needs {why}");
            return;
        }
    };
    // Results back at 100 Hz: QEMU's UART model takes one received byte per pass of QEMU's
    // own loop (about 12 kB/s on this machine), under the 48 kB/s of a result every sample.
    let rates = [(None, 1000u64), (Some("500"), 500)];
    let mut runs = Vec::new();
    for (set_rate, hz) in rates {
        let mut args = vec!["--seconds", "10", "--send-results", "100"];
        if let Some(r) = set_rate {
            args.extend(["--set-rate", r]);
        }
        let (stats, err) = bridge(&pty, &args);
        assert_eq!(stats["board_serial"], "QEMU-LM3S6965", "{stats}");
        assert_eq!(u(&stats, "board_rate_hz"), hz, "{stats}");
        assert_eq!(u(&stats, "crc_errors"), 0, "{stats}");
        assert!(stats["error"].is_null(), "{stats}");
        let samples = u(&stats, "samples");
        let want = 10 * hz;
        assert!(
            samples.abs_diff(want) * 20 < want,
            "{samples} samples in 10 s at {hz} Hz: {stats}"
        );
        assert!(u(&stats, "results_sent") >= 9 * 100, "{stats}");
        runs.push((stats, firmware_counters(&err)));
    }
    // A third, short run: its start's status has the firmware's counts after the second.
    let (_, err) = bridge(&pty, &["--seconds", "1", "--estimator", "none"]);
    runs.push((serde_json::Value::Null, firmware_counters(&err)));
    for k in 0..2 {
        let (stats, before) = &runs[k];
        let after = &runs[k + 1].1;
        let d = |key: &str| after[key] - before[key];
        // Every sample the firmware numbered was received or counted lost.
        assert_eq!(
            d("samples") + d("dropped"),
            u(stats, "samples") + u(stats, "frames_lost"),
            "run {k}: firmware {before:?} -> {after:?}, bridge {stats}"
        );
        // The firmware received every result frame the bridge sent, whole.
        assert_eq!(
            d("results"),
            u(stats, "results_sent"),
            "run {k}: {before:?} -> {after:?}, {stats}"
        );
        assert_eq!(
            d("rx_err") + d("crc") + d("bad_n"),
            0,
            "run {k}: {before:?} -> {after:?}"
        );
    }
}

#[test]
fn demo_board_firmware_bridges_the_emulated_board() {
    let _one = ONE_QEMU.lock().unwrap_or_else(|e| e.into_inner());
    // Built and booted as above (skipping the same way), then the demo's own QEMU.
    let (qemu, _) = match boot() {
        Ok(b) => b,
        Err(why) => {
            eprintln!("SKIPPED: demo --board-firmware needs {why}");
            return;
        }
    };
    drop(qemu);
    let out = common::bin()
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(["demo", "--board-firmware", "--seconds", "2", "--json"])
        .output()
        .unwrap();
    common::assert_ok(&out);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["board_serial"], "QEMU-LM3S6965", "{v}");
    assert!(v["samples"].as_u64().unwrap() > 1500, "{v}");
    assert_eq!(v["crc_errors"], 0, "{v}");
    assert!(v["results_sent"].as_u64().unwrap() > 100, "{v}");
}
