#!/usr/bin/env bash
# Runs every fuzz target for SECONDS each (default 600), one after another, from seed corpora
# built here (corpus/, not committed). Needs cargo-fuzz and a nightly toolchain
# (`cargo install cargo-fuzz`); prints one summary line per target (executions, time, result).
# A crash leaves its input in artifacts/<target>/: turn it into a test vector (see README.md).
set -euo pipefail
cd "$(dirname "$0")/../.."
secs=${1:-600}
shift || true
targets=${*:-"uart_decoder slcan_parser can_decoder board_toml noise_model csv_reader"}
fz=tools/fuzz
mkdir -p $fz/corpus/{uart_decoder,slcan_parser,can_decoder,board_toml,noise_model,csv_reader}
python3 - <<'PY'
import json, pathlib
root = pathlib.Path("tools/fuzz/corpus")
v = json.load(open("protocol/vectors/uart-v1.json"))["vectors"]
for i, x in enumerate(v):
    (root / "uart_decoder" / f"vector-{i:02}").write_bytes(b"\x07" + bytes.fromhex(x["hex"]))
(root / "slcan_parser" / "lines").write_bytes(
    b"S6\rO\rt1008000102030405060708\rt10180a0b0c0d0e0f1011\rT1ABCDEF08\r\x07\rt7FF0\r")
(root / "board_toml" / "board.toml").write_bytes(pathlib.Path("board.toml").read_bytes())
(root / "noise_model" / "model.toml").write_bytes(b"""rate_hz = 1000.0
white_correlation = [[1.0, 0.1], [0.1, 1.0]]

[[gyro]]
name = "g0"
arw_dpsh = 0.3
bias_instability_dph = 8.0
rrw_dphsh = 30.0

[[gyro]]
arw_dpsh = 0.3
bias_instability_dph = 8.0
rrw_dphsh = 30.0
""")
rows = "\n".join(f"{k*0.001},{0.01*k},{-0.02*k}" for k in range(20))
(root / "csv_reader" / "rates.csv").write_bytes(("time_s,g0,g1\n" + rows + "\n").encode())
PY
cargo +nightly fuzz build --fuzz-dir $fz >/dev/null 2>&1 || cargo +nightly fuzz build --fuzz-dir $fz
for t in $targets; do
  log=$fz/corpus/$t.log
  set +e
  cargo +nightly fuzz run --fuzz-dir $fz "$t" $fz/corpus/"$t" -- \
    -max_total_time="$secs" -print_final_stats=1 -max_len=4096 >"$log" 2>&1
  rc=$?
  set -e
  execs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' || echo "?")
  cov=$(grep -o 'cov: [0-9]*' "$log" | tail -1 || true)
  if [ $rc -eq 0 ]; then r=ok; else r="CRASH (rc $rc, see $log and $fz/artifacts/$t)"; fi
  echo "$t: $execs executions in $secs s, $cov: $r"
done
