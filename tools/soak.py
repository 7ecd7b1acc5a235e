#!/usr/bin/env python3
"""Soak: `sim uart` -> `run` at the highest sample rate a 3 Mbaud line carries (N = 16 gyros)
for a stated time, checking zero loss and flat memory, and measuring the bridge's CPU use.

    tools/soak.py --seconds 600          # the soak: zero loss, RSS growth <= 1 MB
    tools/soak.py --seconds 20 --bench   # the CPU bench only: CPU ms per 1000 samples
    tools/soak.py --seconds 20 --bench --gyros 32 --record [--estimator none]
                                         # (--run-arg=--send-results=0: any run option)

The bridge runs as a user runs it: the live estimator (adaptive, the default, with failing-gyro isolation),
JSON lines out (to /dev/null), results back to the board for every sample. Its resident set
size (VmRSS) and CPU time (utime + stime) are read from /proc every second. RSS growth is
measured from the end of the warm-up (the first 10 % of the run, at least 10 s, at most
60 s: buffers reach their working size) to the end. Exit status 1 when a check fails.
"""
import argparse, json, os, subprocess, sys, tempfile, time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.path.join(ROOT, "target", "release", "gyrobridge")
TCK = os.sysconf("SC_CLK_TCK")


def proc_cpu_s(pid):
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TCK


def proc_rss_kb(pid):
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    return 0


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=600.0)
    ap.add_argument("--gyros", type=int, default=16)
    ap.add_argument("--baud", type=int, default=3_000_000)
    ap.add_argument("--fill", type=float, default=0.97, help="share of the line's byte budget")
    ap.add_argument("--bench", action="store_true", help="report CPU only, no loss/RSS verdict")
    ap.add_argument("--estimator", default=None, help="run's --estimator (default: its own)")
    ap.add_argument("--record", action="store_true", help="also record the session (MCAP)")
    ap.add_argument("--run-arg", action="append", default=[], help="one more argument for run")
    ap.add_argument("--max-rss-growth-kb", type=float, default=1024.0)
    a = ap.parse_args()
    if not os.path.exists(BIN):
        subprocess.check_call(["cargo", "build", "--release", "--quiet"], cwd=ROOT)
    # Bytes of one sample frame with temperature (SPEC.md): 16 + 3 N + 2.
    frame = 16 + 3 * a.gyros + 2
    rate = int(a.fill * a.baud / 10 / frame)
    tmp = tempfile.mkdtemp(prefix="gyrobridge-soak-")
    link = os.path.join(tmp, "gyro0")
    sim = subprocess.Popen(
        [BIN, "sim", "uart", "--gyros", str(a.gyros), "--rate", str(rate), "--baud", str(a.baud),
         "--once", "--json-stats", "--link", link],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    for _ in range(200):
        if os.path.exists(link):
            break
        time.sleep(0.02)
    extra = ["--estimator", a.estimator] if a.estimator else []
    if a.record:
        extra += ["--record", os.path.join(tmp, "soak.mcap")]
    extra += a.run_arg
    run = subprocess.Popen(
        [BIN, "run", "--uart", f"{link}@{a.baud}", "--set-rate", str(rate), "--seconds",
         str(a.seconds), "--quiet", "--json-stats", *extra],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    t0 = time.monotonic()
    warm = min(60.0, max(10.0, 0.1 * a.seconds))
    rss = []  # (t, kB)
    cpu = 0.0
    while run.poll() is None:
        try:
            rss.append((time.monotonic() - t0, proc_rss_kb(run.pid)))
            cpu = proc_cpu_s(run.pid)
            sim_cpu = proc_cpu_s(sim.pid)
        except (FileNotFoundError, ProcessLookupError, IndexError):
            break
        time.sleep(1.0)
    err = run.stderr.read()
    run.wait()
    sim_err = sim.communicate(timeout=10)[1]
    try:
        stats = json.loads(err.strip().splitlines()[-1])
        sim_stats = json.loads(sim_err.strip().splitlines()[-1])
    except (IndexError, ValueError):
        print("no stats:\n" + err + sim_err, file=sys.stderr)
        return 1
    samples = stats["samples"]
    ms_per_1000 = 1000.0 * cpu / max(samples, 1) * 1000.0
    print(f"soak: N = {a.gyros} gyros at {rate} Hz ({frame} B per sample, {a.fill:.0%} of "
          f"{a.baud} baud) for {a.seconds:.0f} s")
    print(f"bridge CPU: {cpu:.2f} s for {samples} samples = {ms_per_1000:.3f} ms per 1000 "
          f"samples ({100 * cpu / a.seconds:.1f} % of one core); simulator {sim_cpu:.2f} s")
    if a.bench:
        return 0
    after = [kb for t, kb in rss if t >= warm]
    growth = (after[-1] - after[0]) if len(after) >= 2 else float("nan")
    print(f"RSS: {rss[0][1] if rss else 0} kB at start, {after[0] if after else 0} kB after "
          f"{warm:.0f} s warm-up, {after[-1] if after else 0} kB at the end, max "
          f"{max(kb for _, kb in rss) if rss else 0} kB: growth {growth:+.0f} kB")
    lost = stats["frames_lost"]
    damaged = stats["crc_errors"] + stats["framing_errors"]
    sent = sim_stats["samples_sent"]
    print(f"loss: {samples} samples received of {sent} sent, {lost} frames lost, {damaged} "
          f"damaged, {sim_stats['tx_overruns']} simulator tx overruns, error {stats['error']}")
    checks = {
        "no frame lost or damaged on the link": lost == 0 and damaged == 0,
        "every sample sent was received": samples == sent,
        "the simulator kept pace (no tx overrun: a sample the simulated board could not "
        "send because its process was held up longer than its 4 KiB FIFO lasts)":
            sim_stats["tx_overruns"] == 0,
        "no error": stats["error"] is None,
        f"RSS growth at most {a.max_rss_growth_kb:.0f} kB": growth <= a.max_rss_growth_kb,
    }
    for what, good in checks.items():
        print(f"  {'ok  ' if good else 'FAIL'} {what}")
    ok = all(checks.values())
    print("soak: " + ("PASS" if ok else "FAIL"))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
