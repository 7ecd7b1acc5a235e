#!/usr/bin/env python3
"""Hostile soak (by hand; its figures are in the README): a deaf board, a stalled stdout and
line noise at once, with recording on, for a stated time.

    tools/hostile_soak.py --seconds 600            # the soak
    tools/hostile_soak.py --seconds 30 --bin target/debug/gyrobridge

The board (`sim uart --deaf`, 8 gyros at 1 kHz) stops reading once it streams, so the
results sent back and the final stop pile up unread; it also flips bits (`--corrupt`) and
sends a burst of garbage every 5 s. The bridge (`run --record DIR/ --json-stats`) writes its
JSON lines to a pipe nobody reads. Checked:
- the run ends on `--seconds` within 1 s of its deadline (the stop it sends, which a deaf
  board never answers, included), and a second run ends within 1 s of SIGINT;
- its resident set size is flat (growth from the end of the warm-up to the end <= 2 MB);
- the session stays bounded (at most 20 notices a second in `/log`: line noise must not fill
  the disk) and reads back whole (`info` exits 0) with every sample the bridge counted;
- every frame accounted for: from the first sequence number seen to the last, each one
  received or counted lost.
Exit status 1 when a check fails.
"""
import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def rss_kb(pid):
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except OSError:
        pass
    return None


def dir_bytes(d):
    return sum(os.path.getsize(os.path.join(d, f)) for f in os.listdir(d))


def last_json(text):
    for line in reversed(text.splitlines()):
        if line.startswith("{"):
            return json.loads(line)
    return None


def start(binary, tmp, name, seconds):
    link = os.path.join(tmp, name)
    faults = []
    for t in range(3, int(seconds) + 3, 5):
        faults += ["--fault", f"garbage@{t}=4096"]
    sim = subprocess.Popen(
        [binary, "sim", "uart", "--link", link, "--rate", "1000", "--gyros", "8",
         "--seed", "5", "--deaf", "--corrupt", "2e-5", "--json-stats",
         "--seconds", str(seconds + 30)] + faults,
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    while not os.path.exists(link):
        time.sleep(0.05)
    rec = os.path.join(tmp, name + "-rec")
    os.mkdir(rec)
    err = open(os.path.join(tmp, name + ".err"), "w+")
    # stdout: a pipe that is never read (a stalled reader).
    run = subprocess.Popen(
        [binary, "run", "--uart", link, "--seconds", str(seconds), "--record", rec + "/",
         "--json-stats"],
        stdout=subprocess.PIPE, stderr=err)
    return sim, run, rec, err


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=600)
    ap.add_argument("--bin", default=os.path.join(ROOT, "target", "release", "gyrobridge"))
    a = ap.parse_args()
    failures = []

    def check(ok, what):
        print(("ok   " if ok else "FAIL ") + what)
        if not ok:
            failures.append(what)

    with tempfile.TemporaryDirectory() as tmp:
        # 1. --seconds, RSS, session size, accounting.
        sim, run, rec, err = start(a.bin, tmp, "soak", a.seconds)
        t0 = time.monotonic()
        warm = min(max(0.1 * a.seconds, 10), 60)
        rss = []
        while run.poll() is None:
            time.sleep(1)
            r = rss_kb(run.pid)
            if r is not None:
                rss.append((time.monotonic() - t0, r))
        took = time.monotonic() - t0
        sim.send_signal(signal.SIGINT)
        sim.communicate(timeout=30)
        err.seek(0)
        stats = last_json(err.read())
        after = [r for t, r in rss if t >= warm]
        growth_kb = (after[-1] - after[0]) if len(after) > 1 else 0
        size = dir_bytes(rec)
        print(f"run took {took:.1f} s for --seconds {a.seconds:g}; RSS {after[0] if after else 0} -> "
              f"{after[-1] if after else 0} kB; session {size / 1e6:.2f} MB")
        check(stats is not None, "the --json-stats line is there")
        stats = stats or {}
        # --seconds counts from the start of streaming: the start-up and handshake (0.5 s
        # allowed) before it, then at most 1 s for the stop a deaf board never answers.
        check(took <= a.seconds + 1.5, f"ends on --seconds ({took - a.seconds:.2f} s past it, from process start)")
        check(growth_kb <= 2048, f"RSS flat ({growth_kb} kB growth after the warm-up)")
        mb_min = size / 1e6 / (took / 60)
        print(f"bridge: samples {stats.get('samples')}, frames lost {stats.get('frames_lost')}, "
              f"crc errors {stats.get('crc_errors')}, results dropped {stats.get('results_dropped')}, "
              f"output dropped {stats.get('output_dropped')}")
        # The deaf board never hears the stop and streams on after the run: the frames
        # that count are those from the first to the last sequence number the bridge saw.
        span = stats.get("seq_last", 0) - stats.get("seq_first", 0) + 1
        got = stats.get("frames", 0) + stats.get("frames_lost", 0) - stats.get("duplicates", 0)
        check(got == span, f"every frame received or counted lost ({got} of {span} sequence numbers)")
        sessions = sorted(os.listdir(rec))
        recorded = logs = 0
        for s in sessions:
            info = subprocess.run([a.bin, "info", os.path.join(rec, s), "--json"],
                                  capture_output=True, text=True)
            check(info.returncode == 0, f"{s} reads back whole")
            if info.returncode == 0:
                m = json.loads(info.stdout)["messages"]
                recorded += m.get("/gyro/samples", 0)
                logs += m.get("/log", 0)
        check(recorded == stats.get("samples"), f"every sample in the session ({recorded})")
        # Line noise must not fill the disk: notices are rate-limited (a few kinds, five a
        # second each at most, and a summary a second).
        check(logs <= 20 * took, f"session bounded: {logs} notices in {took:.0f} s, {mb_min:.1f} MB a minute")
        run.stdout.close()

        # 2. SIGINT during the same conditions.
        sim, run, rec, err = start(a.bin, tmp, "sigint", 3600)
        time.sleep(min(20, a.seconds / 2))
        t = time.monotonic()
        run.send_signal(signal.SIGINT)
        try:
            run.wait(timeout=30)
        except subprocess.TimeoutExpired:
            run.kill()
        took = time.monotonic() - t
        sim.send_signal(signal.SIGINT)
        sim.communicate(timeout=30)
        check(took <= 1.0, f"SIGINT obeyed within 1 s ({took:.2f} s, the deaf board's stop retries included)")
        run.stdout.close()
    print("PASS" if not failures else f"FAIL: {len(failures)} checks")
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
