#!/usr/bin/env bash
# Real SocketCAN in CI: boots Debian's generic kernel (it carries can-dev, vcan, can, can-raw as
# modules; this machine's own kernel has no CAN) under QEMU/TCG with a busybox initramfs, and
# runs inside it, as root on vcan0:
#   1. the SocketCAN test binary (tests/socketcan.rs, static musl build, `--ignored`);
#   2. `gyrobridge sim can --iface vcan0` with `gyrobridge run --can vcan0 --seconds 5`
#      (recorded; the session replayed line for line and exported as candump),
#      and again with injected faults (bus-off, reorder, duplicate, reset);
#   3. docs/ci.md's example job steps, tools/ci/bench-ci.sh can.
# Results come back on a second serial port, the exit status through isa-debug-exit.
# Needs: qemu-system-x86, busybox-static, the x86_64-unknown-linux-musl target (.ci/run installs
# them). Usage: tools/vm_can_test.sh   (from the repository root)
set -euo pipefail
work=target/vm
mkdir -p "$work"
target=x86_64-unknown-linux-musl

echo "-- kernel and CAN modules"
if [ ! -f "$work/vmlinuz" ]; then
    pkg=$(apt-cache depends linux-image-amd64 | awk '/Depends: linux-image-/{print $2; exit}')
    (cd "$work" && rm -f linux-image-*.deb && apt-get download "$pkg" >/dev/null)
    rm -rf "$work/k" && mkdir -p "$work/k"
    dpkg-deb --fsys-tarfile "$work"/linux-image-*.deb | tar -x -C "$work/k" --wildcards \
        './boot/vmlinuz-*' '*/kernel/drivers/net/can/dev/can-dev.ko' \
        '*/kernel/drivers/net/can/vcan.ko' '*/kernel/net/can/can.ko' '*/kernel/net/can/can-raw.ko'
    cp "$work"/k/boot/vmlinuz-* "$work/vmlinuz"
    rm -f "$work"/linux-image-*.deb
fi

echo "-- static test binaries ($target)"
cargo build --quiet --release --target "$target" --bin gyrobridge
testbin=$(cargo test --release --target "$target" --test socketcan --no-run --message-format=json 2>/dev/null |
    python3 -c 'import json,sys
for l in sys.stdin:
    m = json.loads(l)
    if m.get("reason") == "compiler-artifact" and m.get("executable") and m["target"]["name"] == "socketcan":
        print(m["executable"])')

echo "-- initramfs"
root="$work/root"
rm -rf "$root" && mkdir -p "$root"/{bin,dev,proc,sys,tmp,mods}
cp "$(command -v busybox)" "$root/bin/busybox"
cp "$work"/k/lib/modules/*/kernel/drivers/net/can/dev/can-dev.ko \
   "$work"/k/lib/modules/*/kernel/drivers/net/can/vcan.ko \
   "$work"/k/lib/modules/*/kernel/net/can/can.ko \
   "$work"/k/lib/modules/*/kernel/net/can/can-raw.ko "$root/mods/"
cp "target/$target/release/gyrobridge" "$root/bin/gyrobridge"
cp "$testbin" "$root/bin/socketcan-tests"
cp tools/ci/bench-ci.sh "$root/bin/bench-ci"
cat > "$root/init" <<'INIT'
#!/bin/busybox sh
/bin/busybox --install -s /bin
export PATH=/bin
mount -t proc proc /proc
mount -t sysfs sys /sys
mount -t devtmpfs dev /dev
stty -F /dev/ttyS1 raw -echo
exec > /dev/ttyS1 2>&1
for m in can-dev vcan can can-raw; do insmod /mods/$m.ko; done
ip link add dev vcan0 type vcan && ip link set up vcan0
status=0
echo "== tests/socketcan.rs (--ignored) on vcan0"
/bin/socketcan-tests --ignored --test-threads 1 || status=1
echo "== gyrobridge sim can --iface vcan0 / run --can vcan0 --seconds 5"
gyrobridge sim can --iface vcan0 --rate 1000 --seed 1 --once --json-stats 2>/tmp/sim.err >/dev/null &
sleep 0.5
gyrobridge run --can vcan0 --seconds 5 --out jsonl --json-stats --quiet --candump /tmp/cap.log --record /tmp/s.mcap >/tmp/run.jsonl 2>/tmp/run.err || status=1
wait
tail -n 1 /tmp/run.err
grep "round trip" /tmp/sim.err || true
tail -n 1 /tmp/sim.err
echo "samples printed: $(wc -l < /tmp/run.jsonl); candump lines: $(wc -l < /tmp/cap.log)"
num() { tail -n 1 "$1" | grep -o "\"$2\":[0-9]*" | cut -d: -f2; }
s=$(num /tmp/run.err samples); g=$(num /tmp/run.err seq_gaps); c=$(num /tmp/run.err crc_errors)
l=$(num /tmp/run.err frames_lost); r=$(num /tmp/sim.err results_received)
sent=$(grep -o '"samples_sent":[0-9]*' /tmp/sim.err | tail -n 1 | cut -d: -f2)
# Under TCG the emulator's speed varies from run to run (0.2 % to 20 % lost seen on one
# machine in one hour): a stall overflows the CAN socket's buffer and frames are lost. Exact:
# every sample received or counted lost (but the few in flight when the stop went out);
# bounded: loss at most 25 %, results for 80 % of the samples (a loaded machine saw 91.5 %:
# a result frame the bridge's socket cannot queue is dropped there, counted in
# can_tx_dropped).
inflight=$((sent - s - l))
if [ "$inflight" -ge 0 ] && [ "$inflight" -le 20 ] && [ "$((l * 4))" -le "$sent" ] && [ "$c" = 0 ] && [ "$((r * 5))" -ge "$((s * 4))" ]; then
    echo "cli: $s samples in 5 s at 1 kHz, $l lost in $g gaps (all counted), 0 CRC-8 errors, $r results back on vcan0 ($(num /tmp/run.err can_tx_dropped) frames the kernel would not queue)"
else
    echo "cli: FAILED: samples $s lost $l (sent $sent) gaps $g crc $c results $r"; status=1
fi
echo "== the SocketCAN session (frames in /link/raw) replayed and exported"
gyrobridge replay /tmp/s.mcap --output /tmp/replay.jsonl 2>/tmp/replay.err || status=1
gyrobridge export /tmp/s.mcap --candump /tmp/cap2.log 2>>/tmp/replay.err || status=1
board_frames() { grep -E ' vcan0 1(0[1-5]|1[0-9A-F])#' "$1"; }
board_frames /tmp/cap.log >/tmp/b1; board_frames /tmp/cap2.log >/tmp/b2
if cmp -s /tmp/run.jsonl /tmp/replay.jsonl && [ -s /tmp/b1 ] && cmp -s /tmp/b1 /tmp/b2; then
    echo "replay: $(wc -l < /tmp/replay.jsonl) lines, identical to the live run; export --candump: the board's $(wc -l < /tmp/b2) frames as captured live, at their kernel times"
else
    echo "replay/export: FAILED: $(wc -l < /tmp/replay.jsonl) replayed lines of $(wc -l < /tmp/run.jsonl); board frames $(wc -l < /tmp/b2) exported, $(wc -l < /tmp/b1) captured"
    cmp /tmp/run.jsonl /tmp/replay.jsonl | head -n 2; cmp /tmp/b1 /tmp/b2 | head -n 2; head -n 3 /tmp/b1 /tmp/b2; tail -n 3 /tmp/replay.err; status=1
fi
echo "== gyrobridge replay --serve can: the recorded session as a board on vcan0"
gyrobridge replay /tmp/s.mcap --serve can --iface vcan0 --once 2>/tmp/serve.err >/dev/null &
sleep 0.5
gyrobridge run --can vcan0 --seconds 7 --json-stats --quiet --output /tmp/run2.jsonl 2>/tmp/run2.err || status=1
wait
s2=$(num /tmp/run2.err samples)
if [ "${s2:-0}" = "$s" ]; then
    echo "replay --serve can: all $s2 recorded samples served again"
else
    echo "replay --serve can: FAILED: $s2 of $s samples"; tail -n 3 /tmp/serve.err; status=1
fi
echo "== faults on vcan0: bus-off (an error frame on the interface), reorder, duplicate, reset"
gyrobridge sim can --iface vcan0 --rate 1000 --seed 2 --once --json-stats --fault bus-off@1+0.2 --fault reorder@2 --fault duplicate@2.5 --fault reset@3 2>/tmp/sim3.err >/dev/null &
sleep 0.5
gyrobridge run --can vcan0 --seconds 5 --json-stats --quiet --output /tmp/run3.jsonl 2>/tmp/run3.err || status=1
wait
tail -n 1 /tmp/run3.err
s3=$(num /tmp/run3.err samples); l3=$(num /tmp/run3.err frames_lost)
bo=$(num /tmp/run3.err bus_off); br=$(num /tmp/run3.err bus_restarts); ro=$(num /tmp/run3.err reordered)
du=$(num /tmp/run3.err duplicates); rs=$(num /tmp/run3.err seq_resets)
sent3=$(grep -o '"samples_sent":[0-9]*' /tmp/sim3.err | tail -n 1 | cut -d: -f2)
if [ "$((s3 + l3))" = "$sent3" ] && [ "$bo" = 1 ] && [ "$br" = 1 ] && [ "$ro" = 1 ] && [ "$du" = 1 ] && [ "$rs" = 1 ] && [ "${l3:-0}" -ge 150 ]; then
    echo "faults: $s3 received + $l3 lost = $sent3 sent; bus-off $bo, restart $br, reordered $ro, duplicates $du, resets $rs"
else
    echo "faults: FAILED: received $s3 lost $l3 sent $sent3 bus-off $bo restart $br reordered $ro duplicates $du resets $rs"; status=1
fi
echo "== sim can --bitrate 125000: the simulated bus carries what 125 kbit/s carries"
gyrobridge sim can --iface vcan0 --rate 1000 --bitrate 125000 --once --json-stats 2>/tmp/sim4.err >/dev/null &
sleep 0.5
gyrobridge run --can vcan0 --seconds 3 --json-stats --quiet --output /dev/null 2>/tmp/run4.err || status=1
wait
s4=$(num /tmp/run4.err samples); l4=$(num /tmp/run4.err frames_lost)
sent4=$(grep -o '"samples_sent":[0-9]*' /tmp/sim4.err | tail -n 1 | cut -d: -f2)
ov4=$(grep -o '"tx_overruns":[0-9]*' /tmp/sim4.err | tail -n 1 | cut -d: -f2)
if [ "$((sent4 - s4 - l4))" -ge 0 ] && [ "$((sent4 - s4 - l4))" -le 20 ] && [ "$((l4 * 2))" -ge "$sent4" ] && [ "${ov4:-0}" -gt 0 ]; then
    echo "bitrate: $s4 received + $l4 lost of $sent4 taken (the bus overran $ov4 times, every sample numbered)"
else
    echo "bitrate: FAILED: received $s4 lost $l4 taken $sent4 overruns $ov4"; status=1
fi
echo "== docs/ci.md's job steps (tools/ci/bench-ci.sh can) on vcan0"
# Loss bounded as the VM test above bounds it: TCG's speed varies from run to run.
MAX_LOSS=0.25 bench-ci can gyrobridge || status=1
echo "exit status $status"
printf "\\$(printf %o $status)" | dd of=/dev/port bs=1 seek=244 count=1 2>/dev/null
sleep 5
INIT
chmod +x "$root/init"
python3 - "$root" "$work/initramfs.cpio" <<'PY'
import os, sys
root, out = sys.argv[1], sys.argv[2]
ino = 1
with open(out, "wb") as f:
    def entry(name, mode, data=b"", nlink=1):
        global ino
        name_b = name.encode() + b"\0"
        hdr = "070701" + "".join(f"{v:08X}" for v in [ino, mode, 0, 0, nlink, 0, len(data), 0, 0, 0, 0, len(name_b), 0])
        ino += 1
        f.write(hdr.encode() + name_b)
        f.write(b"\0" * ((4 - (110 + len(name_b)) % 4) % 4))
        f.write(data)
        f.write(b"\0" * ((4 - len(data) % 4) % 4))
    entry("dev", 0o40755, nlink=2)
    # /dev/console before devtmpfs is mounted: character device 5:1.
    name_b = b"dev/console\0"
    hdr = "070701" + "".join(f"{v:08X}" for v in [ino, 0o20600, 0, 0, 1, 0, 0, 0, 0, 5, 1, len(name_b), 0])
    ino += 1
    f.write(hdr.encode() + name_b + b"\0" * ((4 - (110 + len(name_b)) % 4) % 4))
    for d, dirs, files in os.walk(root):
        rel = os.path.relpath(d, root)
        for n in sorted(dirs):
            p = os.path.normpath(os.path.join(rel, n))
            if p != "dev":
                entry(p, 0o40755, nlink=2)
        for n in sorted(files):
            p = os.path.normpath(os.path.join(rel, n))
            full = os.path.join(d, n)
            mode = 0o100755 if os.access(full, os.X_OK) else 0o100644
            entry(p, mode, open(full, "rb").read())
    entry("TRAILER!!!", 0)
PY

echo "-- boot (QEMU, TCG)"
out="$work/results.txt"
rm -f "$out"
set +e
timeout 300 qemu-system-x86_64 -accel tcg -m 1024 -smp 2 -nographic -no-reboot \
    -kernel "$work/vmlinuz" -initrd "$work/initramfs.cpio" \
    -append "console=ttyS0 quiet panic=-1 rdinit=/init" \
    -serial null -serial "file:$out" \
    -device isa-debug-exit,iobase=0xf4,iosize=0x04 >"$work/console.txt" 2>&1
rc=$?
set -e
cat "$out" || true
# isa-debug-exit: the guest's 0 -> 1, 1 -> 3.
if [ "$rc" -ne 1 ]; then
    echo "vm_can_test: FAILED (qemu exit $rc); console:"; tail -n 30 "$work/console.txt"
    exit 1
fi
echo "vm_can_test: passed"
