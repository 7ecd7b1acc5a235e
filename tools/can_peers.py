#!/usr/bin/env python3
"""Peer checks of the CAN path with python-can and cantools (PyPI).

1. `sim slcan` -> `run --slcan --candump cap.log`: python-can's LogReader reads the capture and
   cantools decodes it with protocol/gyrobridge.dbc to the counts and fused rates the bridge
   printed.
2. python-can as the host (interface="slcan") on the simulator's SLCAN pty: it opens the
   adapter the standard way, sends the commands as CAN frames, and receives board info and
   samples that the DBC decodes and whose CRC-8 checks.

Usage: tools/.venv/bin/python tools/can_peers.py target/release/gyrobridge
"""
import json
import os
import subprocess
import sys
import tempfile
import time

import can
import cantools

BIN = sys.argv[1]
DBC = cantools.database.load_file("protocol/gyrobridge.dbc")
BASE = 0x100


def crc8(data):
    """CRC-8/SAE-J1850: poly 0x1D, init 0xFF, xorout 0xFF."""
    s = 0xFF
    for b in data:
        s ^= b
        for _ in range(8):
            s = ((s << 1) ^ 0x1D) & 0xFF if s & 0x80 else (s << 1) & 0xFF
    return s ^ 0xFF


assert crc8(b"123456789") == 0x4B


def sealed(can_id, data7):
    d = bytes(data7) + b"\0" * (7 - len(data7))
    return d + bytes([crc8(can_id.to_bytes(2, "little") + d)])


def wait_for(path):
    for _ in range(200):
        if os.path.exists(path):
            return
        time.sleep(0.02)
    sys.exit(f"{path} never appeared")


def capture_check(d):
    link, cap = os.path.join(d, "slcan0"), os.path.join(d, "cap.log")
    sim = subprocess.Popen([BIN, "sim", "slcan", "--rate", "500", "--seed", "5", "--once", "--link", link],
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    wait_for(link)
    run = subprocess.run([BIN, "run", "--slcan", link, "--can-bitrate", "1000000", "--seconds", "2",
                          "--out", "jsonl", "--raw", "--quiet", "--candump", cap],
                         capture_output=True, text=True, check=True)
    sim.wait(timeout=10)
    printed = {j["seq"]: j for j in map(json.loads, run.stdout.splitlines())}
    syncs, counts, fused = {}, {}, {}
    frames = 0
    sent_by_us = {"command", "result", "result_sigma"}
    info, acks = {}, []
    for msg in can.LogReader(cap):
        frames += 1
        m = DBC.get_message_by_frame_id(msg.arbitration_id)
        # The capture marks direction as candump -x does: T sent by the bridge, R received.
        ours = m.name in sent_by_us or m.name.startswith("drift_")
        assert msg.is_rx != ours, (m.name, msg.is_rx)
        v = DBC.decode_message(msg.arbitration_id, msg.data)
        assert v["crc8"] == crc8(msg.arbitration_id.to_bytes(2, "little") + bytes(msg.data[:7])), m.name
        if m.name == "board_info":
            info.update({k: x for k, x in v.items() if k not in ("index", "crc8")})
        elif m.name == "ack":
            acks.append((str(v["command"]), str(v["status"])))
        elif m.name == "sync":
            syncs[v["seq"] & 0xFF] = v["seq"]
        elif m.name.startswith("data_"):
            g = int(m.name[5:])
            seq = syncs[v["counter"]]
            counts.setdefault(seq, {})[2 * g] = v[f"ch{2 * g}"]
            counts[seq][2 * g + 1] = v[f"ch{2 * g + 1}"]
        elif m.name == "result":
            fused[v["seq"]] = v["fused_rate"]
    # board_info multiplexed: cantools shows each chunk's fields; the value tables name codes.
    assert info["sample_rate_hz"] == 500 and info["n_gyros"] == 3, info
    assert bytes(int(info[f"serial_char_{i}"]) for i in range(8)).rstrip(b"\0") == b"SIM-0001", info
    assert abs(info["vref_v"] - 5.0) < 1e-6 and abs(info["scale_factor_mv_per_dps_0"]) > 0, info
    assert ("request_info", "ok") in acks and ("start", "ok") in acks, acks
    matched = 0
    for seq, j in printed.items():
        c = counts[seq & 0xFFFF]
        assert [c[i] for i in range(len(j["counts"]))] == j["counts"], (seq, c, j["counts"])
        f = fused[seq & 0xFFFF]
        assert abs(f - j["fused_dps"]) <= 2e-6 + 1e-6 * abs(j["fused_dps"]), (seq, f, j["fused_dps"])
        matched += 1
    assert matched >= 990, matched
    print(f"cantools: {frames} frames of cap.log decoded with the DBC (board_info by its multiplexor: "
          f"{info['n_gyros']} gyros at {info['sample_rate_hz']} Hz; acks {sorted(set(acks))}), python-can read each one's "
          f"direction (T sent, R received); counts and fused rate of all "
          f"{matched} printed samples match")


def python_can_host(d):
    link = os.path.join(d, "slcan1")
    sim = subprocess.Popen([BIN, "sim", "slcan", "--rate", "200", "--seed", "6", "--once", "--link", link],
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    wait_for(link)
    bus = can.Bus(interface="slcan", channel=link, bitrate=500000, sleep_after_open=0.1)
    counter = 0

    def command(code, arg=0):
        nonlocal counter
        data = [code, counter] + list(arg.to_bytes(4, "little"))
        bus.send(can.Message(arbitration_id=BASE, is_extended_id=False, data=sealed(BASE, data)))
        counter += 1

    command(4)  # request board info
    command(1)  # start
    seen = {"ack": 0, "board_info": 0, "sync": 0, "data_0": 0, "data_1": 0}
    deadline = time.time() + 3
    while time.time() < deadline and seen["data_1"] < 100:
        msg = bus.recv(timeout=0.5)
        if msg is None:
            continue
        m = DBC.get_message_by_frame_id(msg.arbitration_id)
        v = DBC.decode_message(msg.arbitration_id, msg.data)
        assert v["crc8"] == crc8(msg.arbitration_id.to_bytes(2, "little") + bytes(msg.data[:7])), m.name
        if m.name in seen:
            seen[m.name] += 1
        if m.name == "sync":
            assert v["n_minus_1"] == 2, v
    command(2)  # stop
    time.sleep(0.3)
    bus.shutdown()
    sim.wait(timeout=10)
    assert seen["ack"] >= 2 and seen["board_info"] >= 10, seen
    assert seen["sync"] >= 100 and seen["data_0"] >= 100 and seen["data_1"] >= 100, seen
    print(f"python-can (interface='slcan') as the host: {seen}")


with tempfile.TemporaryDirectory() as d:
    capture_check(d)
    python_can_host(d)
