#!/usr/bin/env bash
# Compares the diffusion objectives on the same budget and held-out data: four generated
# 60 s walking recordings of one robot with different rhythms (one held out by the
# validation split), `tiny` trained with each prediction/weighting pair, and the held-out
# DDIM-30 sample MSE against a zero-order hold.
#   scripts/objectives.sh [STEPS] [BIN]   (STEPS: tiny's own budget when left out or "-";
#                                          BIN: target/release/soccerdata)
# PAIRS="epsilon:plain sample:truncated_min_snr" runs only those pairs; DATA=varied trains on
# scripts/varied-walks.sh's dataset instead (five recordings unlike the fixture's walking);
# DROPOUT=0.1 trains with that dropout (tiny's own is none).
set -euo pipefail
steps=${1:--}
bin=${2:-target/release/soccerdata}
budget=()
[ "$steps" = - ] || budget=(--max-steps "$steps")
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
if [ "${DATA:-}" = varied ]; then
  "$(dirname "$0")/varied-walks.sh" "$work" "$bin"
else
  for seed in 1 2 3 4; do
    "$bin" fixture -o "$work/walk$seed.mcap" --duration 60 --images none \
      --walk-s "$((2 + seed))" --stand-s "$((1 + seed / 2))" --start-sec "$((1721483360 + seed * 1000))" >/dev/null
  done
  "$bin" import "$work"/walk*.mcap --profile bit-bots --no-images -o "$work/ds" >/dev/null
fi
printf '%-10s %-18s %10s %10s %7s\n' prediction weighting sample_mse hold_mse ratio
for objective in ${PAIRS:-epsilon:plain epsilon:min_snr sample:plain sample:min_snr sample:truncated_min_snr}; do
  set -- ${objective/:/ }
  printf '{"base":"tiny","model":{"prediction":"%s","weighting":"%s"%s}}' "$1" "$2" \
    "${DROPOUT:+,\"dropout\":$DROPOUT}" >"$work/c.json"
  "$bin" train "$work/ds" --config "$work/c.json" "${budget[@]}" --seed 1 \
    -o "$work/m" --json 2>/dev/null >"$work/r.json"
  python3 - "$1" "$2" "$work/r.json" <<'PY'
import json, sys
r = json.load(open(sys.argv[3]))["held_out"]
print(f"{sys.argv[1]:<10} {sys.argv[2]:<18} {r['sample_mse']:10.5f} {r['hold_mse']:10.5f} {r['sample_mse'] / r['hold_mse']:7.3f}")
PY
  rm -rf "$work/m"
done
