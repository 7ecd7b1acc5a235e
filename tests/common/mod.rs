//! What the integration tests share: the binary, the simulator on a fresh link, the final
//! statistics line, a command that must succeed. Each test file uses a part of it.
#![allow(dead_code)]

use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::time::Duration;

/// The gyrobridge binary built for these tests.
pub fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_gyrobridge"))
}

/// Waits (up to 2 s) for a simulator's link to appear.
pub fn wait_for(link: &Path) {
    for _ in 0..100 {
        if link.exists() {
            return;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Starts `gyrobridge sim KIND --once ARGS --link LINK` (stdout discarded, stderr as given)
/// and returns once the link exists.
pub fn sim(kind: &str, link: &Path, args: &[&str], stderr: Stdio) -> Child {
    let child = bin()
        .args(["sim", kind, "--once"])
        .args(args)
        .arg("--link")
        .arg(link)
        .stdout(Stdio::null())
        .stderr(stderr)
        .spawn()
        .unwrap();
    wait_for(link);
    child
}

/// The last line of `stderr` as JSON (the `--json-stats` line).
pub fn last_json(stderr: &[u8]) -> serde_json::Value {
    let text = String::from_utf8_lossy(stderr);
    let line = text.lines().last().unwrap_or_default();
    serde_json::from_str(line).unwrap_or_else(|e| panic!("{e}: {text}"))
}

/// Asserts the command succeeded, showing its stderr when it did not.
pub fn assert_ok(out: &Output) {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Runs `gyrobridge run --uart LINK ARGS...` to its end, asserts it succeeded and returns
/// its output.
pub fn run_uart(link: &Path, args: &[&dyn AsRef<std::ffi::OsStr>]) -> Output {
    let out = bin()
        .args(["run", "--uart"])
        .arg(link)
        .args(args.iter().map(|a| a.as_ref()))
        .output()
        .unwrap();
    assert_ok(&out);
    out
}
