#!/usr/bin/env python3
"""A lab on one machine: B simulated benches (N gyros at R Hz each, `run --mqtt --mqtt-raw`
with its defaults) -> one Mosquitto -> one `collect`. Reports, per bench count: loss (the
collector's samples against each bridge's own count, and the batches it found missing), the
collector's CPU, the bridges' CPU, and the broker's message rate (its $SYS counters). With
--find, tries growing bench counts until one loses a sample.

Usage: tools/.venv/bin/python tools/bench_mqtt.py target/release/gyrobridge
           [--benches 16] [--gyros 8] [--rate 1000] [--seconds 60] [--find]
"""
import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time

import paho.mqtt.client as mqtt


def cpu_s(pid):
    try:
        with open(f"/proc/{pid}/stat") as f:
            v = f.read().rsplit(")", 1)[1].split()
        return (int(v[11]) + int(v[12])) / os.sysconf("SC_CLK_TCK")
    except OSError:
        return 0.0


def free_port():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    p = s.getsockname()[1]
    s.close()
    return p


def wait_for(path):
    for _ in range(500):
        if os.path.exists(path):
            return
        time.sleep(0.02)
    sys.exit(f"{path} never appeared")


def one(a, benches):
    with tempfile.TemporaryDirectory() as d:
        port = free_port()
        conf = os.path.join(d, "m.conf")
        with open(conf, "w") as f:
            f.write(f"listener {port} 127.0.0.1\nuser root\nallow_anonymous true\nsys_interval 1\n"
                    "max_queued_messages 0\n")
        broker = subprocess.Popen(["mosquitto", "-c", conf], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(0.5)
        sys_counts = {}
        mon = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, protocol=mqtt.MQTTv5)
        mon.on_message = lambda c, u, m: sys_counts.__setitem__(m.topic, (time.time(), float(m.payload)))
        mon.connect("127.0.0.1", port)
        mon.subscribe("$SYS/broker/messages/received")
        mon.subscribe("$SYS/broker/messages/sent")
        mon.loop_start()
        url = f"mqtt://127.0.0.1:{port}"
        # Ends when every bench has said offline (after its last batch).
        col = subprocess.Popen([a.bin, "collect", "--mqtt", url, "--record", os.path.join(d, "lab"), "--json",
                                "--until-offline"],
                               stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
        time.sleep(1.0)
        sims, runs = [], []
        for i in range(benches):
            link = os.path.join(d, f"l{i}")
            sims.append(subprocess.Popen([a.bin, "sim", "uart", "--gyros", str(a.gyros), "--rate", str(a.rate),
                                          "--baud", "3000000", "--seed", str(i + 1), "--once", "--link", link],
                                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
            wait_for(link)
            runs.append(subprocess.Popen([a.bin, "run", "--uart", f"{link}@3000000", "--seconds", str(a.seconds),
                                          "--quiet", "--output", "/dev/null", "--json-stats", "--mqtt", url,
                                          "--bench", f"bench-{i:02}", "--mqtt-raw"],
                                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE))
        time.sleep(3.0)
        c0, t0 = cpu_s(col.pid), time.time()
        r0 = sum(cpu_s(r.pid) for r in runs)
        s0 = dict(sys_counts)
        time.sleep(max(1.0, a.seconds - 6.0))
        c1, t1 = cpu_s(col.pid), time.time()
        r1 = sum(cpu_s(r.pid) for r in runs)
        s1 = dict(sys_counts)
        own = {}
        for i, r in enumerate(runs):
            err = r.communicate(timeout=a.seconds + 60)[1].decode().strip().splitlines()
            own[f"bench-{i:02}"] = json.loads(err[-1])["samples"]
        for s in sims:
            s.wait(timeout=30)
        t_end = time.time()
        out = col.communicate(timeout=120)[0].decode()
        behind = time.time() - t_end
        mon.loop_stop()
        broker.kill()
        got = json.loads(out.strip().splitlines()[-1])

    def rate(topic):
        if topic in s0 and topic in s1 and s1[topic][0] > s0[topic][0]:
            return (s1[topic][1] - s0[topic][1]) / (s1[topic][0] - s0[topic][0])
        return float("nan")
    lost = sum(max(0, own[b] - got.get(b, {}).get("samples", 0)) for b in own)
    short = {b: own[b] - got.get(b, {}).get("samples", 0) for b in own if own[b] != got.get(b, {}).get("samples", 0)}
    if short:
        print(f"  short: {short}", flush=True)
    gaps = sum(v.get("gaps", 0) for v in got.values())
    return {
        "benches": benches,
        "samples_sent": sum(own.values()),
        "samples_lost": lost,
        "gaps": gaps,
        "collector_cpu": (c1 - c0) / (t1 - t0),
        "bridges_cpu": (r1 - r0) / (t1 - t0),
        "broker_in_per_s": rate("$SYS/broker/messages/received"),
        "broker_out_per_s": rate("$SYS/broker/messages/sent"),
        "collector_behind_s": behind,
    }


def show(r, a):
    print(f"{r['benches']:3} benches x {a.gyros} gyros at {a.rate} Hz, {a.seconds:.0f} s: "
          f"{r['samples_sent']} samples, lost {r['samples_lost']}, gaps {r['gaps']}; "
          f"collector CPU {100 * r['collector_cpu']:.0f} % of a core, bridges {100 * r['bridges_cpu']:.0f} % in all; "
          f"broker {r['broker_in_per_s']:.0f} msg/s in, {r['broker_out_per_s']:.0f} out; "
          f"the collector done {r['collector_behind_s']:.1f} s after the last bridge", flush=True)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("bin")
    ap.add_argument("--benches", type=int, default=16)
    ap.add_argument("--gyros", type=int, default=8)
    ap.add_argument("--rate", type=int, default=1000)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--find", action="store_true", help="then grow the bench count until a sample is lost")
    a = ap.parse_args()
    r = one(a, a.benches)
    show(r, a)
    if a.find and r["samples_lost"] == 0 and r["gaps"] == 0:
        b = a.benches
        while True:
            b += 8
            r = one(a, b)
            show(r, a)
            if r["samples_lost"] or r["gaps"]:
                print(f"largest bench count with zero loss: {b - 8}")
                break


main()
