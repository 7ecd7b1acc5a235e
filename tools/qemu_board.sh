#!/usr/bin/env bash
# The reference firmware (firmware/) on an emulated board: builds it for the Cortex-M3 of
# QEMU's lm3s6965evb, boots it with its UART0 on a pseudo-terminal, and prints that pty's path
# on stdout (one line), then keeps QEMU in the foreground until killed (Ctrl-C).
#
#   tools/qemu_board.sh &                      # prints e.g. /dev/pts/3
#   gyrobridge run --uart /dev/pts/3 --send-results 100
#
# Needs qemu-system-arm (Debian: qemu-system-arm) and the Rust target thumbv7m-none-eabi
# (rustup target add thumbv7m-none-eabi). `gyrobridge demo --board-firmware` does all of it.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
command -v qemu-system-arm >/dev/null || { echo "qemu_board.sh: qemu-system-arm is not installed (Debian: apt-get install qemu-system-arm)" >&2; exit 2; }
(cd "$root/firmware" && cargo build --release --quiet)
elf="$root/firmware/target/thumbv7m-none-eabi/release/gyrobridge-firmware"
log="$(mktemp)"
trap 'kill "$qemu" 2>/dev/null; rm -f "$log"' EXIT
qemu-system-arm -M lm3s6965evb -nographic -monitor none -serial pty -kernel "$elf" 2>"$log" >"$log.out" &
qemu=$!
for _ in $(seq 100); do
    pty="$(grep -o '/dev/pts/[0-9]*' "$log" "$log.out" 2>/dev/null | head -1 | cut -d: -f2 || true)"
    [ -n "$pty" ] && break
    sleep 0.05
done
rm -f "$log.out"
[ -n "${pty:-}" ] || { echo "qemu_board.sh: QEMU did not report its pty" >&2; cat "$log" >&2; exit 1; }
echo "$pty"
wait "$qemu"
