#!/usr/bin/env bash
# Our trainer beside PyTorch + diffusers at equal budget, for both predictions: `tiny` with
# `prediction` set (each with its own weighting) trained by `soccerdata train` on DATASET,
# then the same run in PyTorch and both scored on the same held-out windows
# (bench/diffusers_train.py, which says what is equal).
#   bench/diffusers-train.sh DATASET [STEPS] [BIN]   (STEPS: 4000; BIN: target/release/soccerdata)
# SEED (1) seeds both runs and the split; PREDICTIONS ("epsilon sample") picks the rows.
# Needs the torch venv (scripts/venv.sh torch-venv bench/torch-requirements.txt) and the
# Python package installed in it or on PYTHONPATH.
set -euo pipefail
dataset=$1
steps=${2:-4000}
bin=${3:-target/release/soccerdata}
python=${PYTHON:-python3}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
for prediction in ${PREDICTIONS:-epsilon sample}; do
  printf '{"base":"tiny","model":{"prediction":"%s"}}' "$prediction" >"$work/c.json"
  "$bin" train "$dataset" --config "$work/c.json" --max-steps "$steps" --seed "${SEED:-1}" \
    -o "$work/m" --json 2>/dev/null >"$work/r.json"
  "$python" "$(dirname "$0")/diffusers_train.py" "$dataset" "$work/m" --log-every 0 --json |
    python3 -c 'import json, sys; r = json.load(sys.stdin); o = json.load(open(sys.argv[1]))["held_out"]
print(json.dumps({**r, "ours_trainer_report_ratio": o["sample_mse"] / o["hold_mse"]}))' "$work/r.json"
  rm -rf "$work/m"
done
