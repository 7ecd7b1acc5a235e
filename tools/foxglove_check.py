#!/usr/bin/env python3
"""Peer check of `run --foxglove` and `replay --foxglove` with a WebSocket client written from
the Foxglove WebSocket protocol's published spec (github.com/foxglove/ws-protocol, docs/spec.md;
subprotocol `foxglove.sdk.v1`, the same protocol as `foxglove.websocket.v1` under the name the
Foxglove SDK serves), on Python's `websockets` (PyPI), not on our code.

1. Live: sim -> run --foxglove --jsonl FILE. The client subscribes late (board latched),
   receives samples and estimates, validates every message against its advertised JSON schema
   (jsonschema), calls set_rate (the board's ack, the new board info, samples 2 ms apart),
   zero_rate and reset_estimator, then stop: the answer carries the board's ack and the run
   ends with exit 0. Every sample received equals the --jsonl line of the same seq, field
   for field, and its log time is its host time.
2. Replay: the recording of 1 through replay --foxglove; the client seeks to the middle with a
   playback control request and receives the samples from there, equal to `replay`'s JSON
   lines of the same seqs.

Usage: tools/.venv/bin/python tools/foxglove_check.py target/release/gyrobridge
"""
import asyncio
import json
import os
import re
import signal
import struct
import subprocess
import sys
import tempfile
import time

import jsonschema
from websockets.asyncio.client import connect

BIN = sys.argv[1]
SUBPROTOCOL = "foxglove.sdk.v1"


def wait_for(path):
    for _ in range(300):
        if os.path.exists(path):
            return
        time.sleep(0.02)
    sys.exit(f"{path} never appeared")


def ws_address(proc):
    """The ws:// address the bridge tells on stderr."""
    t0 = time.time()
    while time.time() - t0 < 20:
        line = proc.stderr.readline().decode()
        m = re.search(r"ws://([0-9.]+:\d+)", line)
        if m:
            return "ws://" + m.group(1)
        if not line and proc.poll() is not None:
            break
    sys.exit("the bridge never told its Foxglove address")


class Client:
    """The spec's client side: JSON text ops, binary server ops 1 (message data), 2 (time),
    3 (service call response), 5 (playback state); client binary ops 2 (service call
    request), 3 (playback control request)."""

    def __init__(self, ws):
        self.ws = ws
        self.info = None
        self.channels = {}  # id -> channel
        self.services = {}  # name -> service
        self.subs = {}  # subscription id -> channel
        self.messages = []  # (topic, log time ns, payload)
        self.responses = {}  # call id -> (ok, payload or message)
        self.states = []  # playback states
        self.next_call = 1
        self.count = {}  # topic -> messages received
        self.params = None

    async def pump(self, until, timeout=10.0):
        t0 = time.time()
        while not until():
            left = timeout - (time.time() - t0)
            if left <= 0:
                raise TimeoutError("timed out waiting on the server")
            try:
                msg = await asyncio.wait_for(self.ws.recv(), left)
            except asyncio.TimeoutError:
                raise TimeoutError("timed out waiting on the server")
            self.take(msg)

    def take(self, msg):
        if isinstance(msg, str):
            m = json.loads(msg)
            op = m["op"]
            if op == "serverInfo":
                self.info = m
            elif op == "advertise":
                for c in m["channels"]:
                    self.channels[c["id"]] = c
            elif op == "advertiseServices":
                for s in m["services"]:
                    self.services[s["name"]] = s
            elif op == "parameterValues":
                self.params = {p["name"]: p.get("value") for p in m["parameters"]}
            elif op == "serviceCallFailure":
                self.responses[m["callId"]] = (False, m["message"])
            return
        op = msg[0]
        if op == 1:
            sub, t = struct.unpack_from("<IQ", msg, 1)
            topic = self.subs[sub]["topic"]
            self.messages.append((topic, t, bytes(msg[13:])))
            self.count[topic] = self.count.get(topic, 0) + 1
        elif op == 3:
            _svc, call, n = struct.unpack_from("<III", msg, 1)
            enc = msg[13:13 + n].decode()
            assert enc == "json", enc
            self.responses[call] = (True, json.loads(msg[13 + n:]))
        elif op == 5:
            status, t, speed, did_seek, n = struct.unpack_from("<BQfBI", msg, 1)
            self.states.append({"status": status, "time": t, "speed": speed, "did_seek": bool(did_seek)})

    async def subscribe(self, topics):
        subs = []
        for cid, c in self.channels.items():
            if c["topic"] in topics:
                sid = len(self.subs) + 1
                self.subs[sid] = c
                subs.append({"id": sid, "channelId": cid})
        assert len(subs) == len(topics), (topics, self.channels)
        await self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    async def call(self, name, request, timeout=10.0):
        svc = self.services[name]
        call = self.next_call
        self.next_call += 1
        payload = json.dumps(request).encode()
        await self.ws.send(struct.pack("<BIII", 2, svc["id"], call, 4) + b"json" + payload)
        await self.pump(lambda: call in self.responses, timeout)
        return self.responses[call]

    async def playback(self, play, speed, seek_ns=None, request_id="r1"):
        rid = request_id.encode()
        await self.ws.send(struct.pack("<BBfBQI", 3, 0 if play else 1, speed,
                                       seek_ns is not None, seek_ns or 0, len(rid)) + rid)

    def of(self, topic):
        return [(t, json.loads(p)) for (tp, t, p) in self.messages if tp == topic]

    def validate(self):
        by_topic = {c["topic"]: c for c in self.channels.values()}
        n = 0
        for topic, _t, payload in self.messages:
            c = by_topic[topic]
            assert c["encoding"] == "json" and c["schemaEncoding"] == "jsonschema", c
            jsonschema.validate(json.loads(payload), json.loads(c["schema"]))
            n += 1
        return n


def same_sample(ws, line, names):
    """A /gyro/samples message (per-gyro values keyed by name) against the JSON line of the
    same sample (per-gyro values as arrays)."""
    for k, v in line.items():
        if k in ("fused_dps", "fused_sigma_dps", "drift_dps", "drift_sigma_dps", "nis", "isolated", "counts"):
            continue
        got = ws.get(k)
        if k == "rate_dps":
            got = [ws[k][n] for n in names]
        assert got == v, (k, got, v)


def same_estimate(ws, line, names):
    for k in ("fused_dps", "fused_sigma_dps", "nis"):
        assert ws.get(k) == line.get(k), (k, ws.get(k), line.get(k))
    for k in ("drift_dps", "drift_sigma_dps"):
        assert [ws[k][n] for n in names] == line[k], k


async def live(d):
    link, jsonl, rec = os.path.join(d, "live"), os.path.join(d, "live.jsonl"), os.path.join(d, "live.mcap")
    sim = subprocess.Popen([BIN, "sim", "uart", "--rate", "1000", "--seed", "8", "--once", "--link", link],
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wait_for(link)
    run = subprocess.Popen([BIN, "run", "--uart", link, "--seconds", "60", "--quiet", "--jsonl", jsonl,
                            "--record", rec, "--foxglove", "127.0.0.1:0"],
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        addr = ws_address(run)
        time.sleep(1.0)  # subscribe late: the board info went out a while ago
        async with connect(addr, subprotocols=[SUBPROTOCOL], max_size=None) as ws:
            assert ws.subprotocol == SUBPROTOCOL, ws.subprotocol
            c = Client(ws)
            try:
                await c.pump(lambda: c.info and len(c.channels) >= 6 and len(c.services) >= 5)
            except TimeoutError:
                sys.exit(f"handshake: info {c.info}, channels {len(c.channels)}, services {list(c.services)}")
            assert "services" in c.info["capabilities"], c.info
            topics = {ch["topic"] for ch in c.channels.values()}
            assert {"/gyro/samples", "/estimate", "/link/stats", "/board", "/log", "/results"} <= topics, topics
            log_schema = [ch for ch in c.channels.values() if ch["topic"] == "/log"][0]
            assert log_schema["schemaName"] == "foxglove.Log", log_schema
            await c.subscribe(["/gyro/samples", "/estimate", "/board", "/log", "/link/stats"])
            await c.pump(lambda: c.count.get("/board") and c.count.get("/gyro/samples", 0) >= 1000
                         and c.count.get("/link/stats"))
            board = c.of("/board")[0][1]
            assert board["sample_rate_hz"] == 1000, board
            await ws.send(json.dumps({"op": "getParameters", "parameterNames": [], "id": "p1"}))
            await c.pump(lambda: c.params is not None)
            assert c.params.get("estimator") == "adaptive" and "noise_model" in c.params, c.params
            # Only the settings the estimator uses: adaptive spans its own jerk PSDs.
            assert "jerk_psd_deg2_per_s5" not in c.params and "drift_prior_dps" in c.params, c.params
            await ws.send(json.dumps({"op": "setParameters", "id": "p2",
                                      "parameters": [{"name": "estimator", "value": "mean"}]}))
            c.params = None
            await c.pump(lambda: c.params is not None)
            assert c.params.get("estimator") == "adaptive", ("read-only", c.params)
            ok, r = await c.call("set_rate", {"hz": 500})
            assert ok and r["ok"] and r["ack"] == "ok", r
            await c.pump(lambda: c.count["/board"] >= 2)
            assert c.of("/board")[-1][1]["sample_rate_hz"] == 500, c.of("/board")
            n0 = c.count["/gyro/samples"]
            await c.pump(lambda: c.count["/gyro/samples"] >= n0 + 500)
            tail = [s for _, s in c.of("/gyro/samples")][-200:]
            dts = {b["board_time_ns"] - a["board_time_ns"] for a, b in zip(tail, tail[1:])}
            assert dts == {2_000_000}, f"after set_rate 500: board time steps {sorted(dts)[:5]} ns"
            ok, r = await c.call("zero_rate", {"seconds": 0.5})
            assert ok and r["ok"], r
            ok, r = await c.call("reset_estimator", {})
            assert ok and r["ok"], r
            ok, r = await c.call("set_rate", {"hz": 0})
            assert not ok and "at least 1" in r, r
            ok, r = await c.call("set_rate", {"hz": 10_000_000})
            assert not ok and "board answered bad argument" in r, r
            ok, r = await c.call("stop", {})
            assert ok and r["ok"] and r["ack"] == "ok", r
            print(f"foxglove: stop answered: {r}")
            try:
                await c.pump(lambda: False, timeout=3)
            except Exception:
                pass  # the server closes the connection at the end of the run
        code = run.wait(timeout=20)
        assert code == 0, f"run exited {code}: {run.stderr.read().decode()}"
    finally:
        if run.poll() is None:
            run.kill()
        sim.kill()
    n = c.validate()
    lines = {}
    with open(jsonl) as f:
        for line in f:
            v = json.loads(line)
            lines[v["seq"]] = v
    names = list(c.of("/gyro/samples")[0][1]["rate_dps"].keys())
    samples = c.of("/gyro/samples")
    for t, s in samples:
        assert t == s["host_time_ns"], ("log time is the host time", t, s)
        same_sample(s, lines[s["seq"]], names)
    for _t, e in c.of("/estimate"):
        same_estimate(e, lines[e["seq"]], names)
    check_layout(c)
    logs = [m["message"] for _, m in c.of("/log")]
    assert any("request set_rate" in m and "board answered ok" in m for m in logs), logs
    assert any("request stop" in m for m in logs), logs
    print(f"foxglove: live: {len(samples)} samples and {len(c.of('/estimate'))} estimates equal to --jsonl "
          f"field for field; {n} messages valid against their schemas; set_rate, zero_rate, reset_estimator, stop answered")
    return rec


def check_layout(c):
    """Every plot path of tools/foxglove/gyrobridge-layout.json names a field of a message the
    server sent (the gyros past this board's three aside), and its script reads fields that exist."""
    here = os.path.dirname(os.path.abspath(__file__))
    layout = json.load(open(os.path.join(here, "foxglove", "gyrobridge-layout.json")))
    last = {}
    for topic, _t, payload in c.messages:
        last[topic] = json.loads(payload)
    names = set(last["/gyro/samples"]["rate_dps"].keys())
    checked = 0
    for pid, cfg in layout["configById"].items():
        for p in cfg.get("paths", []):
            topic, *fields = p["value"].split(".")
            if topic.startswith("/studio_script/"):
                continue
            v = last[topic]
            for f in fields:
                if f.startswith("g") and f not in names and f[1:].isdigit():
                    v = None
                    break
                v = v[f]
            checked += 1
    src = layout["userNodes"]["fused-band"]["sourceCode"]
    for f in ("fused_dps", "fused_sigma_dps", "seq"):
        assert f"e.{f}" in src and f in last["/estimate"], f
    assert layout["configById"]["RosOut!log"] is not None and "/log" in last
    print(f"foxglove: layout: {checked} plot paths name fields the server sends")


async def replay(d, rec):
    out = subprocess.run([BIN, "replay", rec], check=True, capture_output=True).stdout.decode()
    lines = [json.loads(x) for x in out.splitlines()]
    proc = subprocess.Popen([BIN, "replay", rec, "--foxglove", "127.0.0.1:0"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        addr = ws_address(proc)
        async with connect(addr, subprotocols=[SUBPROTOCOL], max_size=None) as ws:
            c = Client(ws)
            await c.pump(lambda: c.info and len(c.channels) >= 6)
            assert "playbackControl" in c.info["capabilities"], c.info
            ns = lambda t: t["sec"] * 1_000_000_000 + t["nsec"]  # noqa: E731 (the spec's time)
            start, end = ns(c.info["dataStartTime"]), ns(c.info["dataEndTime"])
            assert end > start, c.info
            await c.subscribe(["/gyro/samples", "/estimate"])
            await c.playback(False, 1.0)  # pause what plays on connect, then seek
            mid = start + (end - start) // 2
            await asyncio.sleep(0.3)
            c.messages.clear()
            c.count.clear()
            await c.playback(True, 4.0, seek_ns=mid, request_id="seek")
            await c.pump(lambda: c.count.get("/gyro/samples", 0) >= 300)
            seek_states = [s for s in c.states if s["did_seek"]]
            assert seek_states and seek_states[0]["speed"] == 4.0 and seek_states[0]["status"] == 0, c.states
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=20) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
    got = [s for _, s in c.of("/gyro/samples")]
    # After the seek: the samples from the target on, in order, equal to replay's lines.
    after = [s for s in got if s["host_time_ns"] >= mid - 50_000_000]
    first = after[0]
    assert abs(first["host_time_ns"] - mid) < 50_000_000, (first["host_time_ns"], mid)
    by_seq = {v["seq"]: v for v in lines}
    names = list(first["rate_dps"].keys())
    for s in after:
        same_sample(s, by_seq[s["seq"]], names)
    seqs = [s["seq"] for s in after]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs))), "in order, none missing"
    for _t, e in c.of("/estimate"):
        if e["host_time_ns"] >= mid - 50_000_000:
            same_estimate(e, by_seq[e["seq"]], names)
    print(f"foxglove: replay: seek to the middle: {len(after)} samples from seq {seqs[0]} on, "
          f"equal to replay's JSON lines (estimates too)")


async def main():
    with tempfile.TemporaryDirectory() as d:
        rec = await live(d)
        await replay(d, rec)


asyncio.run(main())
