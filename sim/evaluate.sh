#!/usr/bin/env bash
# The closed-loop table: the simulated robot pushed TRIES times in each direction while a
# controller, talking to it only over DDS, tries to stand it up; the simulation judges each
# try from its ground truth (docs/sim.md).
#
#   sim/evaluate.sh OUT_DIR CONTROLLER [ARG...]
#
# CONTROLLER is `expert` (sim/expert_node.py), `open-loop DEMOS [--once]` (the average
# recovery recorded in DEMOS for the detected direction, played blind; --once: no second
# playback before the robot stood upright again), `none` (no controller: the
# robot holds its last set points) or any command, run as given, e.g. `target/release/soccerdata drive
# MODEL --profile bit-bots`. TRIES (default 10) pushes per direction from SEED (default 45:
# never a demonstration's seed; sim/demos.sh starts at 100), on a robot randomised per push,
# in real time inside a network namespace of its own. Writes OUT_DIR/episodes.jsonl (one
# line a try), OUT_DIR/table.json, OUT_DIR/controller.log, and prints the table (sim/table.py).
# ROBOT_ARGS adds options to sim/robot_node.py (e.g. `--filmstrip F.png --clock`).
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:?usage: sim/evaluate.sh OUT_DIR CONTROLLER [ARG...]}
shift
[ $# -gt 0 ] || { echo "sim/evaluate.sh: name a controller (expert, none or a command)" >&2; exit 1; }
py=$(scripts/venv.sh sim-venv sim/requirements.txt)
mkdir -p "$out"
out=$(cd "$out" && pwd)
rm -f "$out/episodes.jsonl" "$out/table.json" "$out/events.jsonl"
unshare -rn bash -euo pipefail -c '
  ip link set lo up; ip link set lo multicast on
  py=$1 out=$2 tries=$3 seed=$4 robot_args=$5
  shift 5
  wait_for=--wait-for-commands
  case "$1" in
    expert) "$py" sim/expert_node.py --events "$out/events.jsonl" > "$out/controller.log" 2>&1 & ctl=$! ;;
    open-loop) "$py" sim/expert_node.py --open-loop "$2" ${3:+"$3"} --events "$out/events.jsonl" > "$out/controller.log" 2>&1 & ctl=$! ;;
    none) ctl= wait_for= ;;
    *) "$@" > "$out/controller.log" 2>&1 & ctl=$! ;;
  esac
  # shellcheck disable=SC2086
  "$py" sim/robot_node.py --push front,back,left,right --tries "$tries" --seed "$seed" --randomise \
    $wait_for $robot_args --log "$out/episodes.jsonl" --json > "$out/table.json"
  if [ -n "$ctl" ]; then kill -INT "$ctl"; wait "$ctl" || true; fi
' evaluate "$py" "$out" "${TRIES:-10}" "${SEED:-45}" "${ROBOT_ARGS:-}" "$@"
"$py" sim/table.py "$(dirname "$out")" "$(basename "$out")"
