#!/usr/bin/env bash
# The live node beside replay, one after the other on the same machine: `replay MODEL BAG`
# (the engine on a simulated clock), then `play BAG` into `drive MODEL` over DDS on
# loopback, in a network namespace of its own (unshare -rn: no ROS, no network needed).
# Prints both reports' latencies, executed MSE and counts. Figures only, never asserted.
#   bench/drive-vs-replay.sh MODEL BAG [PROFILE]      (uses target/release/soccerdata)
set -euo pipefail
model=$(realpath "$1") bag=$(realpath "$2") profile=${3:-bit-bots}
bin=$(realpath "$(dirname "$0")/../target/release/soccerdata")
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
"$bin" replay "$model" "$bag" --profile "$profile" --json > "$out/replay.json"
cat > "$out/session.sh" <<EOS
set -e
ip link set lo up
ip link set lo multicast on
"$bin" drive "$model" --profile "$profile" --command-topic /policy/command --json > "$out/drive.json" 2> "$out/drive.err" & drv=\$!
"$bin" play "$bag" --wait-for /imu/data --json > "$out/play.json" 2> "$out/play.err"
kill -INT \$drv
wait \$drv
EOS
timeout 600 unshare -rn bash "$out/session.sh"
python3 - "$out" <<'EOP'
import json, sys
d = sys.argv[1]
r, v = (json.load(open(f"{d}/{n}.json")) for n in ("replay", "drive"))
print("| run | latency p50 ms | p99 ms | executed MSE | hold MSE | commands | ticks | late | stale | dropped |")
print("|---|---|---|---|---|---|---|---|---|---|")
for name, x in (("replay (simulated clock)", r), ("drive fed by play (DDS)", v)):
    print(f"| {name} | {x['latency_ms_p50']:.2f} | {x['latency_ms_p99']:.2f} | {x['executed_mse']:.5f} "
          f"| {x['hold_mse']:.5f} | {x.get('published', x['executed_ticks'])} | {x['ticks']} "
          f"| {x.get('late_ticks', 0)} | {x['stale_ticks']} | {x['dropped_points']} |")
EOP
