#!/usr/bin/env python3
"""Writes protocol/vectors/uart-v1.json: valid and invalid UART frames of protocol v1.

An implementation independent of the Rust code (Python struct, binascii.crc_hqx for
CRC-16/IBM-3740, its own COBS), so that the Rust decoder is checked against the spec,
not against itself. Run: python3 tools/make_vectors.py
"""
import binascii
import json
import os
import struct
import sys

VERSION = 1
T_INFO, T_SAMPLE, T_RESULT, T_COMMAND, T_ACK, T_STATUS = 1, 2, 3, 4, 5, 6


def crc16(data: bytes) -> int:
    # binascii.crc_hqx with init 0xFFFF is CRC-16/IBM-3740 (CCITT-FALSE).
    return binascii.crc_hqx(data, 0xFFFF)


assert crc16(b"123456789") == 0x29B1


def cobs(data: bytes) -> bytes:
    out = bytearray()
    block = bytearray()
    for b in data:
        if b == 0:
            out.append(len(block) + 1)
            out += block
            block = bytearray()
        else:
            block.append(b)
            if len(block) == 254:
                out.append(255)
                out += block
                block = bytearray()
    out.append(len(block) + 1)
    out += block
    return bytes(out)


def frame(msg_type: int, seq: int, payload: bytes, version=VERSION, crc_xor=0) -> bytes:
    body = struct.pack("<BBI", version, msg_type, seq) + payload
    crc = crc16(body) ^ crc_xor
    return cobs(body + struct.pack("<H", crc)) + b"\x00"


def u24(v: int) -> bytes:
    return (v & 0xFFFFFF).to_bytes(3, "little")


def sample_payload(tick, counts, temp=None, signed=False):
    flags = (1 if temp is not None else 0) | (2 if signed else 0)
    p = struct.pack("<IBB", tick, len(counts), flags) + b"".join(u24(c) for c in counts)
    if temp is not None:
        p += struct.pack("<h", temp)
    return p


def info_payload(serial, fw, rate, tick_rate, bits, polarity, temp, vref, channels):
    p = serial.encode().ljust(16, b"\x00") + bytes(fw) + bytes([len(channels)])
    p += struct.pack("<IIBBBBf", rate, tick_rate, bits, polarity, 1 if temp else 0, 0, vref)
    for sf, null in channels:
        p += struct.pack("<ff", sf, null)
    return p


def f32(x):
    return struct.unpack("<f", struct.pack("<f", x))[0]


vectors = []


def add(name, data: bytes, events, note="", counters=None):
    v = {"name": name, "note": note, "hex": data.hex(), "events": events}
    if counters is not None:
        v["counters"] = counters
    vectors.append(v)


chans = [(4.3759, 2.5), (4.3759, 2.512), (4.40, 2.488)]
add(
    "board_info_n3",
    frame(T_INFO, 0, info_payload("SIM-0001", [1, 0, 0], 1000, 1_000_000, 24, 0, True, 5.0, chans)),
    [{"frame": {"seq": 0, "type": "board_info", "serial": "SIM-0001", "firmware": [1, 0, 0],
                "sample_rate_hz": 1000, "tick_rate_hz": 1000000, "adc_bits": 24,
                "polarity": "unipolar", "has_temperature": True, "vref_v": 5.0,
                "channels": [[f32(a), f32(b)] for a, b in chans]}}],
)
add(
    "sample_n3_temperature",
    frame(T_SAMPLE, 7, sample_payload(0xFFFFFFF0, [8388608, 8428873, 0xFFFFFF], temp=2512)),
    [{"frame": {"seq": 7, "type": "sample", "tick": 0xFFFFFFF0,
                "counts": [8388608, 8428873, 0xFFFFFF], "temperature_centi_c": 2512}}],
)
add(
    "sample_bipolar_signed",
    frame(T_SAMPLE, 8, sample_payload(12345, [-1, -8388608, 8388607], signed=True)),
    [{"frame": {"seq": 8, "type": "sample", "tick": 12345,
                "counts": [-1, -8388608, 8388607], "temperature_centi_c": None}}],
)
add(
    "sample_n32",
    frame(T_SAMPLE, 9, sample_payload(1, list(range(0, 32 * 1000, 1000)))),
    [{"frame": {"seq": 9, "type": "sample", "tick": 1,
                "counts": list(range(0, 32 * 1000, 1000)), "temperature_centi_c": None}}],
)
add(
    "result_n3",
    frame(T_RESULT, 100, struct.pack("<IffB3x", 42, 0.125, 0.001, 3)
          + b"".join(struct.pack("<ff", d, s) for d, s in [(0.01, 0.002), (-0.02, 0.002), (0.5, 0.25)])),
    [{"frame": {"seq": 100, "type": "result", "sample_seq": 42, "fused_rate_dps": 0.125,
                "fused_sigma_dps": f32(0.001),
                "gyros": [[f32(0.01), f32(0.002)], [f32(-0.02), f32(0.002)], [0.5, 0.25]]}}],
)
for code, name, arg in [(1, "start", 0), (2, "stop", 0), (3, "set_rate", 2000), (4, "request_info", 0)]:
    add(
        f"command_{name}",
        frame(T_COMMAND, 5, struct.pack("<B3xI", code, arg)),
        [{"frame": {"seq": 5, "type": "command", "command": name, "arg": arg}}],
    )
add(
    "ack_ok",
    frame(T_ACK, 3, struct.pack("<IBB2x", 5, 1, 0)),
    [{"frame": {"seq": 3, "type": "ack", "command_seq": 5, "command": 1, "status": "ok"}}],
)
add(
    "ack_bad_argument",
    frame(T_ACK, 4, struct.pack("<IBB2x", 6, 3, 2)),
    [{"frame": {"seq": 4, "type": "ack", "command_seq": 6, "command": 3, "status": "bad_argument"}}],
)
add(
    "status_warning",
    frame(T_STATUS, 11, struct.pack("<BxH", 1, 513) + "gyro 2 saturated".encode()),
    [{"frame": {"seq": 11, "type": "status", "level": "warning", "code": 513, "text": "gyro 2 saturated"}}],
)
s1 = frame(T_SAMPLE, 20, sample_payload(1000, [1, 2, 3]))
s2 = frame(T_SAMPLE, 21, sample_payload(2000, [4, 5, 6]))
ok1 = {"frame": {"seq": 20, "type": "sample", "tick": 1000, "counts": [1, 2, 3], "temperature_centi_c": None}}
ok2 = {"frame": {"seq": 21, "type": "sample", "tick": 2000, "counts": [4, 5, 6], "temperature_centi_c": None}}
add("two_frames_with_idle_delimiters", b"\x00\x00" + s1 + b"\x00" + s2, [ok1, ok2],
    "empty frames between delimiters are idle fill and ignored")
add("garbage_then_frame", b"\x13\x37\xff\xfe\x00" + s1, [{"error": "framing"}, ok1],
    "bytes before a delimiter are a frame that fails; the next frame decodes")
add("bad_crc", frame(T_SAMPLE, 20, sample_payload(1000, [1, 2, 3]), crc_xor=0x0001), [{"error": "crc"}])
bad = bytearray(s1)
bad[2] ^= 0x10  # the type byte: still a COBS data byte, so only the CRC can catch it
add("flipped_bit_then_good", bytes(bad) + s2, [{"error": "crc"}, ok2])
add("unknown_version", frame(T_SAMPLE, 20, sample_payload(1000, [1, 2, 3]), version=2), [{"error": "version"}])
ok22 = {"frame": {"seq": 22, "type": "sample", "tick": 3000, "counts": [7, 8, 9], "temperature_centi_c": None}}
add("version_2_between_version_1",
    s1 + frame(T_SAMPLE, 21, sample_payload(2000, [4, 5, 6]), version=2)
    + frame(T_SAMPLE, 22, sample_payload(3000, [7, 8, 9])),
    [ok1, {"error": "version"}, ok22],
    "a frame of another version is skipped and counted, and its sequence number counts: no phantom loss",
    counters={"frames": 2, "version_errors": 1, "seq_gaps": 0, "frames_lost": 0, "resyncs": 0})
add("oversize_600_then_frame", b"\x01" * 600 + b"\x00" + s1, [{"error": "oversize"}, ok1],
    "600 bytes without a delimiter are oversize however they were read (in one read here)",
    counters={"oversize": 1, "framing_errors": 0, "resyncs": 1, "bytes_discarded": 600})
add("unknown_type", frame(0x7E, 30, b"\x01\x02"), [{"error": "unknown_type"}])
add("sample_length_mismatch", frame(T_SAMPLE, 31, sample_payload(1000, [1, 2, 3])[:-1]), [{"error": "payload"}],
    "n = 3 needs 15 payload bytes; 14 received")
add("sample_n_zero", frame(T_SAMPLE, 32, struct.pack("<IBB", 0, 0, 0)), [{"error": "payload"}])
add("sample_n_33", frame(T_SAMPLE, 33, sample_payload(0, [0] * 33)), [{"error": "payload"}])
add("too_short", cobs(b"\x01\x02\x03") + b"\x00", [{"error": "framing"}])
add("cobs_truncated", b"\x09\x01\x02\x00", [{"error": "framing"}])
add("oversize_then_frame", b"\x01" * 1200 + b"\x00" + s1, [{"error": "oversize"}, ok1],
    "more than MAX_ENCODED bytes without a delimiter are skipped to the next delimiter")
add("duplicate_dropped", s1 + s1 + s2, [ok1, ok2], "a repeated sequence number is counted and dropped")

here = os.path.dirname(os.path.abspath(__file__))
out = os.path.join(here, "..", "protocol", "vectors", "uart-v1.json")
text = json.dumps({"protocol": "gyrobridge UART v1", "generator": "tools/make_vectors.py",
                   "vectors": vectors}, indent=1) + "\n"
if "--check" in sys.argv:
    with open(out) as f:
        if f.read() != text:
            sys.exit(f"{os.path.relpath(out)} is stale: run python3 tools/make_vectors.py")
    print(f"{len(vectors)} vectors in {os.path.relpath(out)} are up to date")
else:
    with open(out, "w") as f:
        f.write(text)
    print(f"wrote {len(vectors)} vectors to {os.path.relpath(out)}")
