#!/usr/bin/env bash
# The paper's fall-recovery table (its Table 3) for our policy, closed loop: each controller in
# turn stands the simulated robot up after TRIES pushes in each direction from SEED (defaults
# 10 and 45, never a demonstration's seed), talking to it only over DDS; the simulation judges
# (docs/sim.md). Rows: the expert, the teacher and the student run by `soccerdata drive` in
# real time (the delay-compensating player, as on the robot), the average recorded recovery
# played open loop, and the zero-order hold (no controller).
#
#   sim/closed_loop.sh OUT_DIR TEACHER STUDENT DEMOS [ROW...]
#
# ROWs (default all five): expert teacher student open-loop hold; also open-loop-once (the
# recovery played once a fall, no replay before the robot stood again). Each row's episodes, table
# and controller log go to OUT_DIR/ROW/; the table of those run to OUT_DIR/table.md
# (`sim/table.py OUT_DIR ROW...` puts rows run apart into one table).
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:?usage: sim/closed_loop.sh OUT_DIR TEACHER STUDENT DEMOS [ROW...]}
teacher=${2:?} student=${3:?} demos=${4:?}
shift 4
rows=("$@")
[ ${#rows[@]} -gt 0 ] || rows=(expert teacher student open-loop hold)
bin=$(realpath "${SOCCERDATA:-target/release/soccerdata}")
mkdir -p "$out"
for row in "${rows[@]}"; do
  echo "$row: ${TRIES:-10} pushes a direction" >&2
  case "$row" in
    expert) sim/evaluate.sh "$out/$row" expert ;;
    teacher) sim/evaluate.sh "$out/$row" "$bin" drive "$(realpath "$teacher")" --profile bit-bots --json ;;
    student) sim/evaluate.sh "$out/$row" "$bin" drive "$(realpath "$student")" --profile bit-bots --json ;;
    open-loop) sim/evaluate.sh "$out/$row" open-loop "$(realpath "$demos")" ;;
    open-loop-once) sim/evaluate.sh "$out/$row" open-loop "$(realpath "$demos")" --once ;;
    hold) sim/evaluate.sh "$out/$row" none ;;
    *) echo "sim/closed_loop.sh: no row $row (expert, teacher, student, open-loop, open-loop-once, hold)" >&2; exit 1 ;;
  esac
done
py=$(scripts/venv.sh sim-venv sim/requirements.txt)
"$py" sim/table.py "$out" "${rows[@]}" > "$out/table.md"
cat "$out/table.md"
