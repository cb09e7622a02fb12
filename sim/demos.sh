#!/usr/bin/env bash
# Demonstrations: the simulated robot pushed over and over, the expert standing it up, and
# `soccerdata record` writing each session to a bag, then all of them imported with the
# Bit-Bots profile (docs/sim.md).
#
#   sim/demos.sh OUT_DIR [SESSIONS] [TRIES] [SEED]
#
# SESSIONS bags (default 4), each of TRIES pushes per direction (default 5: 20 pushes, about
# 5.5 minutes), on a robot randomised per push (friction, masses, servo gains, IMU noise)
# from the seeds SEED, SEED+1, ... (default 100). Everything runs in real time, each session
# inside a network namespace of its own (`unshare -rn`), so nothing leaves the machine and
# JOBS sessions (default 1) can run at once without hearing each other. ROBOT_ARGS adds
# options to sim/robot_node.py (e.g. `--push-again --time-limit 30`). Needs the
# release binary (`cargo build --release`) and python3; the simulation's venv is made on
# first use (scripts/venv.sh).
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:?usage: sim/demos.sh OUT_DIR [SESSIONS] [TRIES] [SEED]}
sessions=${2:-4} tries=${3:-5} seed=${4:-100}
py=$(scripts/venv.sh sim-venv sim/requirements.txt)
bin=${SOCCERDATA:-target/release/soccerdata}
mkdir -p "$out"
out=$(cd "$out" && pwd)
jobs=${JOBS:-1}
for ((s = 0; s < sessions; s++)); do
  k=$((seed + s))
  echo "session $((s + 1))/$sessions (seed $k): $((tries * 4)) pushes" >&2
  while [ "$(jobs -rp | wc -l)" -ge "$jobs" ]; do wait -n; done
  unshare -rn bash -euo pipefail -c '
    ip link set lo up; ip link set lo multicast on
    py=$1 bin=$2 out=$3 k=$4 tries=$5 robot_args=$6
    rm -f "$out/demo-$k".*
    "$py" sim/expert_node.py --ready "$out/demo-$k.ready" --events "$out/demo-$k.events.jsonl" & ex=$!
    "$bin" record -o "$out/demo-$k.mcap" --json > "$out/demo-$k.record.json" & rec=$!
    while [ ! -e "$out/demo-$k.ready" ]; do sleep 0.05; done
    # shellcheck disable=SC2086
    "$py" sim/robot_node.py --push front,back,left,right --tries "$tries" --seed "$k" --randomise \
      $robot_args --log "$out/demo-$k.episodes.jsonl" --json > "$out/demo-$k.table.json"
    kill -INT $rec $ex
    wait $rec
    wait $ex || true
    rm -f "$out/demo-$k.ready"
  ' demos "$py" "$bin" "$out" "$k" "$tries" "${ROBOT_ARGS:-}" &
done
wait
for ((s = 0; s < sessions; s++)); do
  [ -s "$out/demo-$((seed + s)).table.json" ] || { echo "session $((s + 1)) (seed $((seed + s))) failed" >&2; exit 1; }
done
"$bin" import "$out"/demo-*.mcap --profile bit-bots -o "$out/dataset" --force --json > "$out/import.json"
echo "$out/dataset: $(grep -o '"status": *"imported"' "$out/import.json" | wc -l) of $sessions bags imported" >&2
