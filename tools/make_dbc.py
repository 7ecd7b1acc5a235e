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
        return str(int(v)) if float(v).is_integer() and abs(v) < 1e15 else f"{v:.10g}"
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

# board_info: the UART payload (SPEC section 4) 6 bytes per frame after the index byte, so
# multiplexed on `index`: each field is a signal of the chunks that hold it. A field split
# across two chunks is two raw signals, `<name>_lo16` and `<name>_hi16` (its bits are
# lo16 | hi16 << 16; a comment says so). f32 fields are IEEE floats (SIG_VALTYPE_).
MAX_GYROS = 32
FIELDS = [(f"serial_char_{i}", i, 1, "") for i in range(16)] + [
    ("firmware_major", 16, 1, ""),
    ("firmware_minor", 17, 1, ""),
    ("firmware_patch", 18, 1, ""),
    ("n_gyros", 19, 1, ""),
    ("sample_rate_hz", 20, 4, "Hz"),
    ("tick_rate_hz", 24, 4, "Hz"),
    ("adc_bits", 28, 1, "bits"),
    ("polarity", 29, 1, ""),
    ("flags", 30, 1, ""),
    ("vref_v", 32, 4, "V"),
]
for i in range(MAX_GYROS):
    FIELDS.append((f"scale_factor_mv_per_dps_{i}", 36 + 8 * i, 4, "mV/(deg/s)"))
    FIELDS.append((f"null_v_{i}", 40 + 8 * i, 4, "V"))
FLOATS = {"vref_v"} | {n for n, *_ in FIELDS if n.startswith(("scale_factor", "null_v"))}
INFO_BYTES = 36 + 8 * MAX_GYROS
info_signals, info_floats, info_split = [sg("index M", 0, 8)], [], []
for k in range((INFO_BYTES + 5) // 6):
    lo, hi = 6 * k, 6 * k + 6
    for name, off, size, unit in FIELDS:
        a, b = max(off, lo), min(off + size, hi)
        if a >= b:
            continue
        start = 8 * (1 + a - lo)
        if (a, b) == (off, off + size):
            # A float's range: that of an f32.
            rng = dict(lo=-3.4e38, hi=3.4e38) if name in FLOATS else {}
            info_signals.append(sg(f"{name} m{k}", start, 8 * size, unit=unit, **rng))
            if name in FLOATS:
                info_floats.append(name)
        else:
            part = "lo16" if a == off else "hi16"
            info_signals.append(sg(f"{name}_{part} m{k}", start, 8 * (b - a)))
            info_split.append(name)
msg(0x04, "board_info", "Board", info_signals)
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
for name in sorted(set(info_split), key=lambda n: [int(t) if t.isdigit() else t for t in n.split("_")]):
    w(f'CM_ SG_ {BASE + 4} {name}_lo16 "{name} (f32) split across two chunks: its bits are '
      f'{name}_lo16 | {name}_hi16 << 16";')
# Value tables: the codes of SPEC section 4.
COMMANDS = '1 "start" 2 "stop" 3 "set_rate" 4 "request_info"'
w(f'VAL_ {BASE} command {COMMANDS} ;')
w(f'VAL_ {BASE + 1} command {COMMANDS} ;')
w(f'VAL_ {BASE + 1} status 0 "ok" 1 "unknown_command" 2 "bad_argument" 3 "busy" ;')
w(f'VAL_ {BASE + 4} polarity 0 "unipolar" 1 "bipolar" ;')
w(f'VAL_ {BASE + 5} level 0 "info" 1 "warning" 2 "error" ;')
w(f'VAL_ {BASE + 5} code 1 "power_up" ;')
for name in info_floats:
    w(f"SIG_VALTYPE_ {BASE + 4} {name} : 1;")
text = "\n".join(out) + "\n"
path = "protocol/gyrobridge.dbc"
if "--check" in sys.argv:
    if open(path).read() != text:
        sys.exit(f"{path} is out of date: run python3 tools/make_dbc.py")
    print(f"{path} is current")
else:
    open(path, "w").write(text)
    print(f"wrote {path}")
