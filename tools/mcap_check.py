#!/usr/bin/env python3
"""Peer check of sessions with python's mcap reader (PyPI `mcap`) and jsonschema.

1. Record 3 s from the simulator; the mcap reader opens the file (summary, index) and every
   message validates against its channel's JSON schema.
2. Record again and kill -9 the bridge after 3 s; `gyrobridge export --mcap` writes the
   recovered copy, which the mcap reader opens and validates the same way.

Usage: tools/.venv/bin/python tools/mcap_check.py target/release/gyrobridge
"""
import json
import os
import signal
import subprocess
import sys
import tempfile
import time

import jsonschema
from mcap.reader import make_reader

BIN = sys.argv[1]


def wait_for(path):
    for _ in range(200):
        if os.path.exists(path):
            return
        time.sleep(0.02)
    sys.exit(f"{path} never appeared")


def record(d, name, seconds, kill_after=None):
    link, out = os.path.join(d, name), os.path.join(d, name + ".mcap")
    sim = subprocess.Popen([BIN, "sim", "uart", "--rate", "1000", "--seed", "8", "--once", "--link", link],
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wait_for(link)
    run = subprocess.Popen([BIN, "run", "--uart", link, "--seconds", str(seconds), "--quiet",
                            "--record", out], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    if kill_after is not None:
        time.sleep(kill_after)
        run.send_signal(signal.SIGKILL)
        run.wait()
        sim.kill()
    else:
        assert run.wait(timeout=60) == 0
    sim.wait(timeout=10)
    return out


def validate(path):
    counts = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count > 0, path
        for schema, channel, message in reader.iter_messages():
            assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
            jsonschema.validate(json.loads(message.data), json.loads(schema.data))
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        assert "gyrobridge" in meta and "session" in meta["gyrobridge"], meta.keys()
    return counts


with tempfile.TemporaryDirectory() as d:
    clean = record(d, "clean", 3)
    c = validate(clean)
    assert c["/gyro/samples"] >= 2900, c
    # The live estimator (adaptive by default) has its own channel, a message per sample.
    assert c["/estimate"] == c["/gyro/samples"], c
    print(f"mcap reader: {clean.split('/')[-1]}: every message valid against its schema: {c}")
    crashed = record(d, "crash", 30, kill_after=3)
    fixed = os.path.join(d, "recovered.mcap")
    subprocess.run([BIN, "export", crashed, "--mcap", fixed], check=True, capture_output=True)
    c = validate(fixed)
    assert c["/gyro/samples"] >= 2000, c
    print(f"mcap reader: after kill -9, the recovered copy opens and validates: {c}")
