#!/usr/bin/env python3
"""Writes protocol/gyrobridge.dbc: every frame and signal of the CAN mapping (SPEC.md
section 7) at the default base identifier 0x100. `--check` fails if the file differs.

All signals are little-endian (Intel, @1). Counts are unsigned 24-bit as a unipolar board
sends them; a bipolar board (sync bit 6) sends the same bits as two's complement.
"""
import sys

BASE = 0x100
out = []
w = out.append
w('VERSION "gyrobridge CAN mapping v1"')
w("")
w("NS_ :")
w("")
w("BS_:")
w("")
w("BU_: Board Host")
w("")


def msg(off, name, sender, signals):
    w(f"BO_ {BASE + off} {name}: 8 {sender}")
    for s in signals:
        w(" " + s)
    w(f" SG_ crc8 : 56|8@1+ (1,0) [0|255] \"\" {'Host' if sender == 'Board' else 'Board'}")
    w("")


def sg(name, start, size, signed=False, factor=1, offset=0, lo=None, hi=None, unit="", rx="Host"):
    if lo is None:
        lo = -(2 ** (size - 1)) * factor if signed else 0
    if hi is None:
        hi = (2 ** (size - 1) - 1) * factor if signed else (2 ** size - 1) * factor
    def num(v):
        return str(int(v)) if float(v).is_integer() else f"{v:.10g}"
    return f'SG_ {name} : {start}|{size}@1{"-" if signed else "+"} ({factor:g},{offset}) [{num(lo)}|{num(hi)}] "{unit}" {rx}'


msg(0x00, "command", "Host", [
    sg("command", 0, 8, rx="Board"),
    sg("counter", 8, 8, rx="Board"),
    sg("arg", 16, 32, rx="Board"),
])
msg(0x01, "ack", "Board", [
    sg("counter", 0, 8),
    sg("command", 8, 8),
    sg("status", 16, 8),
])
msg(0x02, "sync", "Board", [
    sg("seq", 0, 16),
    sg("tick", 16, 32, unit="ticks"),
    sg("n_minus_1", 48, 6),
    sg("signed_counts", 54, 1),
    sg("temperature_follows", 55, 1),
])
msg(0x03, "temperature", "Board", [
    sg("counter", 0, 8),
    sg("temperature", 8, 16, signed=True, factor=0.01, unit="degC"),
])
msg(0x04, "board_info", "Board", [
    sg("index", 0, 8),
    sg("chunk", 8, 48),
])
msg(0x05, "status", "Board", [
    sg("level", 0, 8),
    sg("code", 8, 16),
])
for g in range(16):
    msg(0x10 + g, f"data_{g}", "Board", [
        sg("counter", 0, 8),
        sg(f"ch{2 * g}", 8, 24, unit="counts"),
        sg(f"ch{2 * g + 1}", 32, 24, unit="counts"),
    ])
msg(0x20, "result", "Host", [
    sg("counter", 0, 8, rx="Board"),
    sg("seq", 8, 16, rx="Board"),
    sg("fused_rate", 24, 32, signed=True, factor=1e-06, unit="deg/s", rx="Board"),
])
msg(0x21, "result_sigma", "Host", [
    sg("counter", 0, 8, rx="Board"),
    sg("seq", 8, 16, rx="Board"),
    sg("fused_sigma", 24, 32, factor=1e-06, unit="deg/s", rx="Board"),
])
for i in range(32):
    msg(0x30 + i, f"drift_{i}", "Host", [
        sg("counter", 0, 8, rx="Board"),
        sg("drift", 8, 24, signed=True, factor=1e-06, unit="deg/s", rx="Board"),
        sg("drift_sigma", 32, 24, factor=1e-06, unit="deg/s", rx="Board"),
    ])
w('CM_ "gyrobridge protocol v1 over classic CAN (protocol/SPEC.md section 7), base id 0x100. '
  'Byte 7 of every frame is a CRC-8/SAE-J1850 over the id (low, high) and bytes 0..6.";')
text = "\n".join(out) + "\n"
path = "protocol/gyrobridge.dbc"
if "--check" in sys.argv:
    if open(path).read() != text:
        sys.exit(f"{path} is out of date: run python3 tools/make_dbc.py")
    print(f"{path} is current")
else:
    open(path, "w").write(text)
    print(f"wrote {path}")
