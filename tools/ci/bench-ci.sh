#!/bin/sh
# The shell steps of the example CI jobs in docs/ci.md: a simulated board, the bridge on it
# with the limits a CI job wants, and the job's verdict from the exit code. Our own CI runs
# this very script (.ci/run: the uart mode, and the can mode inside the VM), so the example
# cannot rot. POSIX sh (busybox runs it).
#
# Usage: tools/ci/bench-ci.sh uart|can [GYROBRIDGE]
#   GYROBRIDGE   the binary (default: gyrobridge on PATH)
#   MAX_LOSS     the share of samples the run may lose (default 0.001)
#   SECONDS_RUN  how long the run lasts (default 5)
#   SIM_ARGS     extra arguments for the simulated board (faults: --drop 0.05, --deaf, ...)
# Exit: the bridge's own code (0 pass; 1 failure: no board, refused start, link lost for good;
# 3 more samples lost than MAX_LOSS), so the job fails exactly when the bridge says so.
set -eu
mode=${1:?usage: bench-ci.sh uart|can [GYROBRIDGE]}
gb=${2:-gyrobridge}
max_loss=${MAX_LOSS:-0.001}
secs=${SECONDS_RUN:-5}
dir=$(mktemp -d "${TMPDIR:-/tmp}/gyrobridge-ci.XXXXXX")

case $mode in
uart)
    # A pseudo-terminal stands in for the board's USB-serial port.
    # shellcheck disable=SC2086
    $gb sim uart --link "$dir/board" --rate 1000 --once ${SIM_ARGS:-} >"$dir/sim.out" 2>"$dir/sim.err" &
    sim=$!
    i=0
    while [ ! -e "$dir/board" ]; do
        i=$((i + 1))
        [ "$i" -le 250 ] || { echo "bench-ci: the simulated board did not start"; cat "$dir/sim.err"; exit 1; }
        sleep 0.02
    done
    link="--uart $dir/board"
    ;;
can)
    # Virtual CAN: on a hosted runner this needs the kernel's extra modules and root.
    if ! ip link show vcan0 >/dev/null 2>&1; then
        modprobe vcan
        ip link add dev vcan0 type vcan
        ip link set up vcan0
    fi
    # shellcheck disable=SC2086
    $gb sim can --iface vcan0 --rate 1000 --once ${SIM_ARGS:-} >"$dir/sim.out" 2>"$dir/sim.err" &
    sim=$!
    sleep 0.3
    link="--can vcan0"
    ;;
*)
    echo "bench-ci: mode $mode: want uart or can"
    exit 2
    ;;
esac

# Your test suite goes here, against the board the bridge streams. This job's test is the
# bridge itself: bounded in time, failing on a lost link, a refused start or too much loss.
status=0
# shellcheck disable=SC2086
$gb run $link --seconds "$secs" --give-up-after 5 --max-loss "$max_loss" --quiet --json-stats \
    --record "$dir/" >"$dir/samples.jsonl" 2>"$dir/run.err" || status=$?
# The board ends at the bridge's stop; one that never heard it (a deaf board) is ended here.
i=0
while kill -0 "$sim" 2>/dev/null && [ "$i" -lt 100 ]; do
    i=$((i + 1))
    sleep 0.02
done
kill "$sim" 2>/dev/null || true
wait "$sim" 2>/dev/null || true
stats=$(grep '^{' "$dir/run.err" | tail -n 1)
case $status in
0) verdict="pass" ;;
3) verdict="FAIL: more than $max_loss of the samples lost" ;;
*) verdict="FAIL: $(grep 'error:' "$dir/run.err" | head -n 1)" ;;
esac
echo "bench-ci $mode: exit $status, $verdict; $(wc -l <"$dir/samples.jsonl") samples; stats: $stats"
echo "bench-ci $mode: session and logs in $dir"
exit "$status"
