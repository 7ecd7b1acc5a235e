#!/usr/bin/env bash
# The Windows build, checked under Wine: builds gyrobridge.exe for x86_64-pc-windows-gnu
# (Debian's gcc-mingw-w64-x86-64), then runs its --help, `allan` on a CSV, and `replay`,
# `export` and `info` of a session recorded by the Linux build, and compares every output
# with the Linux build's (numbers within 1e-12 relative, or 1e-15 absolute near zero: the
# two C runtimes' libm may differ in the last bit, and the adaptive filter's exp() and ln()
# carry that along). SocketCAN and the pty simulator are Linux-only; macOS is untested.
# Needs: gcc-mingw-w64-x86-64, wine64, the x86_64-pc-windows-gnu target (.ci/run installs them).
# Usage: tools/windows_check.sh   (from the repository root, after cargo build --release)
set -euo pipefail
target=x86_64-pc-windows-gnu
cargo build --quiet --release --target "$target" --bin gyrobridge
out=target/$target/release
# Debian 12's Wine 8.0 lacks bcryptprimitives.dll (Rust's std imports ProcessPrng from it;
# every Windows 10/11 has it): a stand-in beside the .exe, for Wine only.
x86_64-w64-mingw32-gcc -O2 -shared -o "$out/bcryptprimitives.dll" tools/wine/bcryptprimitives.c -ladvapi32
linux=target/release/gyrobridge
export WINEDEBUG=-all WINEPREFIX="${WINEPREFIX:-$PWD/target/wine}"
win() { wine "$out/gyrobridge.exe" "$@"; }
d=$(mktemp -d)
trap 'rm -rf "$d"' EXIT

same() { # same A B WHAT: the files hold the same text, numbers within 1e-12 relative
    python3 - "$1" "$2" "$3" <<'PY'
import re, sys
a, b, what = open(sys.argv[1]).read(), open(sys.argv[2]).read(), sys.argv[3]
num = re.compile(r"-?\d+\.\d+(?:[eE][-+]?\d+)?|-?\d+[eE][-+]?\d+")
ta, tb = num.split(a), num.split(b)
na, nb = num.findall(a), num.findall(b)
if ta != tb or len(na) != len(nb):
    sys.exit(f"windows: {what}: the outputs differ beyond their numbers")
# Relative 1e-12, or absolute 1e-15 for numbers near zero (a replayed drift of 1.6e-6 deg/s
# differed by 2.6e-18 deg/s: 1.6e-12 of itself, 1e-17 deg/h).
worst = 0.0
for x, y in zip(na, nb):
    x, y = float(x), float(y)
    if abs(x - y) > 1e-15:
        worst = max(worst, abs(x - y) / max(abs(x), abs(y)))
if worst > 1e-12:
    sys.exit(f"windows: {what}: numbers differ by {worst:.1e} relative")
print(f"windows: {what}: the same as the Linux build ({len(na)} numbers, largest difference {worst:.1e} relative)")
PY
}

"$linux" --help >"$d/help.linux"
win --help | tr -d '\r' | sed 's/gyrobridge\.exe/gyrobridge/g' >"$d/help.win"
cmp "$d/help.linux" "$d/help.win" && echo "windows: --help: identical"

"$linux" sim csv --preset mpu6000 --seconds 120 --output "$d/rates.csv" 2>/dev/null
"$linux" allan "$d/rates.csv" --json --bootstrap 4 >"$d/allan.linux"
win allan "$(winepath -w "$d/rates.csv")" --json --bootstrap 4 | tr -d '\r' >"$d/allan.win"
same "$d/allan.linux" "$d/allan.win" "allan --json of a 120 s CSV"

"$linux" sim uart --link "$d/board" --rate 1000 --seed 3 --once >/dev/null 2>&1 &
sim=$!
for _ in $(seq 250); do [ -e "$d/board" ] && break; sleep 0.02; done
"$linux" run --uart "$d/board" --seconds 2 --quiet --record "$d/s.mcap" >/dev/null
wait "$sim"
"$linux" replay "$d/s.mcap" >"$d/replay.linux"
win replay "$(winepath -w "$d/s.mcap")" | tr -d '\r' >"$d/replay.win"
same "$d/replay.linux" "$d/replay.win" "replay of a recorded session ($(wc -l <"$d/replay.linux") samples)"
"$linux" export "$d/s.mcap" --csv "$d/export.linux.csv" 2>/dev/null
win export "$(winepath -w "$d/s.mcap")" --csv "$(winepath -w "$d/export.win.csv")" 2>/dev/null
tr -d '\r' <"$d/export.win.csv" >"$d/export.win"
same "$d/export.linux.csv" "$d/export.win" "export --csv"
"$linux" info "$d/s.mcap" --json | sed 's#"session": "[^"]*"##' >"$d/info.linux"
win info "$(winepath -w "$d/s.mcap")" --json | tr -d '\r' | sed 's#"session": "[^"]*"##' >"$d/info.win"
same "$d/info.linux" "$d/info.win" "info --json"
win sim uart --link x 2>"$d/sim.err" && { echo "windows: sim uart should say it needs Linux"; exit 1; }
grep -q "need Linux" "$d/sim.err" && echo "windows: sim uart says it needs Linux (a pseudo-terminal)"
echo "windows: passed"
