#!/usr/bin/env python3
"""One random bit flipped in a recorded session, N times: gyrobridge's `info --json` against
python's mcap reader (which does not check chunk CRCs) on the same damaged file.

    tools/.venv/bin/python tools/mcap_flips.py target/release/gyrobridge SESSION.mcap [N]

Prints the exit codes seen (0: the flip hit nothing read; 1: damage named; anything else,
such as 101 or 134 for a panic or an abort, is a failure) and every flip where gyrobridge
read fewer /gyro/samples messages than python did. Exits 1 if any run failed or a flip that
lost samples exited 0."""
import collections
import json
import os
import random
import subprocess
import sys
import tempfile

from mcap.reader import make_reader


def python_count(path):
    try:
        with open(path, "rb") as f:
            return sum(1 for _ in make_reader(f).iter_messages(topics=["/gyro/samples"]))
    except Exception:  # noqa: BLE001 - any failure of the peer reader counts as "read nothing more"
        return -1


def main():
    binary, session = sys.argv[1], sys.argv[2]
    n = int(sys.argv[3]) if len(sys.argv) > 3 else 250
    good = open(session, "rb").read()
    whole = python_count(session)
    rng = random.Random(7)
    codes = collections.Counter()
    fewer, failed = [], []
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "flipped.mcap")
        for _ in range(n):
            b = bytearray(good)
            i = rng.randrange(len(b))
            b[i] ^= 1 << rng.randrange(8)
            open(path, "wb").write(b)
            r = subprocess.run([binary, "info", path, "--json"], capture_output=True)
            codes[r.returncode] += 1
            try:
                ours = json.loads(r.stdout)["messages"].get("/gyro/samples", 0)
            except (ValueError, KeyError):
                ours = -1
            if r.returncode not in (0, 1) or (r.returncode == 0 and ours < whole):
                failed.append((i, r.returncode, ours, r.stderr.decode()[-300:]))
            py = python_count(path)
            if ours < py:
                fewer.append((i, ours, py))
    print(f"{n} flips of {session} ({whole} samples): exit codes {dict(codes)}")
    print(f"gyrobridge read fewer samples than python's mcap in {len(fewer)}: {fewer[:10]}")
    for f in failed:
        print("FAILED:", f)
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
