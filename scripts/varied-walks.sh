#!/usr/bin/env bash
# A walking dataset unlike the shipped fixture's: one robot (its shape, seed 1) walking at
# five other rhythms and swings, its head drifting, its joint sensors noisier (each
# recording its own), imported as the Parquet dataset OUT/ds.
#   scripts/varied-walks.sh OUT [BIN]   (BIN: target/release/soccerdata)
set -euo pipefail
out=$1
bin=${2:-target/release/soccerdata}
mkdir -p "$out"
# step_hz amplitude head_drift sensor_noise walk_s stand_s
k=0
while read -r hz amp head noise walk stand; do
  k=$((k + 1))
  "$bin" fixture -o "$out/varied$k.mcap" --duration 60 --images none --step-hz "$hz" \
    --amplitude "$amp" --head-drift "$head" --sensor-noise "$noise" --walk-s "$walk" \
    --stand-s "$stand" --start-sec "$((1721490000 + k * 1000))" >/dev/null
done <<'TABLE'
1.1 0.6 0.2 0.003 5 2
2.3 1.5 0.4 0.010 3 1
1.4 0.9 0.1 0.005 6 3
1.9 1.2 0.3 0.008 4 4
2.7 0.75 0.25 0.002 2.5 1.5
TABLE
"$bin" import "$out"/varied*.mcap --profile bit-bots --no-images -o "$out/ds" >/dev/null 2>&1
