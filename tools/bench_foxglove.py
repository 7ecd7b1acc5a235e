#!/usr/bin/env python3
"""What `run --foxglove` costs: 32 gyros at 1 kHz from the simulator, the bridge's CPU with the
Foxglove server off and on (one client subscribed to every topic) in the same run of this
script, and the latency from a sample's host receive time (its `rx_time_ns`) to its arrival at
the client (an upper bound on receive-to-send: it includes the client's own receive), p50 and
p99. Defaults as users run it (`run --uart PTY --foxglove`, the default estimator).

Usage: tools/.venv/bin/python tools/bench_foxglove.py target/release/gyrobridge [SECONDS]
"""
import asyncio
import json
import os
import re
import struct
import subprocess
import sys
import tempfile
import time

from websockets.asyncio.client import connect

BIN = sys.argv[1]
SECONDS = float(sys.argv[2]) if len(sys.argv) > 2 else 20.0
GYROS, RATE = 32, 1000
# 32 gyros' sample frames at 1 kHz need about 1.1 Mbaud: the line of soak.py.
BAUD = 3_000_000


def cpu_s(pid):
    with open(f"/proc/{pid}/stat") as f:
        v = f.read().rsplit(")", 1)[1].split()
    return (int(v[11]) + int(v[12])) / os.sysconf("SC_CLK_TCK")


def wait_for(path):
    for _ in range(300):
        if os.path.exists(path):
            return
        time.sleep(0.02)
    sys.exit(f"{path} never appeared")


async def client(addr, stop_at, lat):
    async with connect(addr, subprotocols=["foxglove.sdk.v1"], max_size=None) as ws:
        channels = {}
        while len(channels) < 6:
            m = json.loads(await ws.recv()) if True else None
            if isinstance(m, dict) and m.get("op") == "advertise":
                for c in m["channels"]:
                    channels[c["id"]] = c["topic"]
        subs = [{"id": i, "channelId": cid} for i, cid in enumerate(channels)]
        topic_of = {i: channels[cid] for i, cid in enumerate(channels)}
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
        while time.time() < stop_at:
            try:
                msg = await asyncio.wait_for(ws.recv(), 1.0)
            except asyncio.TimeoutError:
                continue
            now = time.time_ns()
            if isinstance(msg, bytes) and msg[0] == 1:
                sub, = struct.unpack_from("<I", msg, 1)
                if topic_of[sub] == "/gyro/samples":
                    # rx_time_ns without parsing the whole message.
                    m = re.search(rb'"rx_time_ns":(\d+)', msg)
                    lat.append((now - int(m.group(1))) / 1e6)


def one(d, foxglove):
    link = os.path.join(d, f"link{int(foxglove)}")
    sim = subprocess.Popen([BIN, "sim", "uart", "--gyros", str(GYROS), "--rate", str(RATE), "--seed", "3",
                            "--baud", str(BAUD), "--once", "--link", link], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wait_for(link)
    args = [BIN, "run", "--uart", f"{link}@{BAUD}", "--seconds", str(SECONDS + 2), "--quiet", "--output", "/dev/null"]
    if foxglove:
        args += ["--foxglove", "127.0.0.1:0"]
    run = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    lat = []
    try:
        if foxglove:
            addr = None
            while addr is None:
                line = run.stderr.readline().decode()
                m = re.search(r"ws://([0-9.]+:\d+)", line)
                if m:
                    addr = "ws://" + m.group(1)
                elif not line:
                    sys.exit("no Foxglove address")
        time.sleep(1.0)
        c0, t0 = cpu_s(run.pid), time.time()
        if foxglove:
            asyncio.run(client(addr, t0 + SECONDS, lat))
        else:
            time.sleep(SECONDS)
        c1, t1 = cpu_s(run.pid), time.time()
        run.wait(timeout=30)
    finally:
        if run.poll() is None:
            run.kill()
        sim.kill()
    return (c1 - c0) / (t1 - t0), lat


def main():
    with tempfile.TemporaryDirectory() as d:
        off, _ = one(d, False)
        on, lat = one(d, True)
    lat.sort()
    p = lambda q: lat[min(len(lat) - 1, int(q * len(lat)))]  # noqa: E731
    print(f"{GYROS} gyros at {RATE} Hz, {SECONDS:.0f} s each, default estimator:")
    print(f"  bridge CPU, server off: {100 * off:.1f} % of one core")
    print(f"  bridge CPU, server on, one client on every topic: {100 * on:.1f} % "
          f"(+{100 * (on - off):.1f} points; goal under +10)")
    print(f"  receive to client, {len(lat)} samples: p50 {p(0.5):.2f} ms, p99 {p(0.99):.2f} ms, "
          f"max {lat[-1]:.2f} ms (goal p99 under 5 ms)")


main()
