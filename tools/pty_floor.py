#!/usr/bin/env python3
"""The floor under gyrobridge's round-trip figure: a trivial echo over a raw pseudo-tty.

One process writes 20 bytes (about one sample frame) to a pty master at 1 kHz; a child
echoes them back on the slave; the time from write to reading the echo is what the kernel's
pty path and the scheduler cost with no work at all. `sim uart` prints the same
measurement with the bridge in the loop (`p50 / p99 / max`); compare the two run back to
back on the same machine.

Usage: tools/pty_floor.py [SAMPLES]   (default 10000, i.e. 10 s)
"""
import os
import pty
import select
import sys
import time
import tty


def main() -> None:
    count = int(sys.argv[1]) if len(sys.argv) > 1 else 10_000
    master, slave = pty.openpty()
    tty.setraw(slave)
    pid = os.fork()
    if pid == 0:
        os.close(master)
        while True:
            data = os.read(slave, 64)
            if not data or data == b"q":
                os._exit(0)
            os.write(slave, data)
    os.close(slave)
    lat_us = []
    for _ in range(count):
        t0 = time.perf_counter()
        os.write(master, b"x" * 20)
        got = 0
        while got < 20:
            select.select([master], [], [])
            got += len(os.read(master, 64))
        lat_us.append((time.perf_counter() - t0) * 1e6)
        rest = 0.001 - (time.perf_counter() - t0)
        if rest > 0:
            time.sleep(rest)
    os.write(master, b"q")
    os.waitpid(pid, 0)
    lat_us.sort()
    p = lambda q: lat_us[round((len(lat_us) - 1) * q)]
    print(
        f"pty echo floor over {count} round trips at 1 kHz: "
        f"p50 {p(0.5):.0f} us, p99 {p(0.99):.0f} us, max {lat_us[-1]:.0f} us"
    )


if __name__ == "__main__":
    main()
