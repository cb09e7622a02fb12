#!/usr/bin/env bash
# A many-hour generated corpus, imported as a scheduler's array job would import it:
#   scripts/corpus.sh HOURS OUT [BIN]
# HOURS of 10-minute bags with a JPEG camera (`soccerdata fixture`), in three "events" that
# differ in rhythm, swing, head drift and sensor noise, each bag its own seed; bags already
# in OUT/bags are kept, so a run for 5 hours after one for 1 reuses the first hour's. Then,
# each step timed by /usr/bin/time (wall seconds, peak RSS) and sized (du):
#   import-1   every bag by one `import` process
#   import-2   two `import --shard K/2` processes side by side (the array job's tasks)
#   merge      the two shards into one dataset (stored JPEG bytes copied, not re-encoded)
#   windows    `bench windows` on the merged dataset: open, window index, windows/s
#   train      `train --config tiny --max-steps 20` from it
# One JSON object per step on stdout. Nothing is deleted: OUT is yours to remove.
set -euo pipefail
hours=$1
out=$2
bin=${3:-target/release/soccerdata}
bags=$out/bags
mkdir -p "$bags"
count=$((hours * 6))
# event: step Hz, amplitude, head drift (rad/min), sensor noise (scale).
events=("open:1.7:1.0:0.0:1.0" "worlds:1.9:1.15:0.02:1.5" "school:1.5:0.85:0.05:2.0")
for ((i = 0; i < count; i++)); do
    IFS=: read -r name hz amp drift noise <<<"${events[$((i % 3))]}"
    bag=$bags/$name-$(printf %03d "$i").mcap
    [[ -f $bag ]] || echo "$bin fixture -o $bag --duration 600 --images jpeg --seed $((1000 + i)) --step-hz $hz --amplitude $amp --head-drift $drift --sensor-noise $noise"
done | xargs -P 2 -I{} sh -c '{} >/dev/null'
mapfile -t list < <(ls "$bags"/*.mcap | sort | head -n "$count")
bag_bytes=$(du -cb "${list[@]}" | tail -1 | cut -f1)

# Runs a step: its wall time and peak RSS from /usr/bin/time, the bytes of what it wrote.
step() {
    local label=$1 wrote=$2
    shift 2
    /usr/bin/time -f "%e %M" -o "$out/$label.time" "$@" >"$out/$label.log" 2>&1
    local wall rss
    read -r wall rss <"$out/$label.time"
    local bytes=0
    [[ -e $wrote ]] && bytes=$(du -sb "$wrote" | cut -f1)
    printf '{"hours": %s, "step": "%s", "wall_s": %s, "peak_rss_mb": %s, "bytes": %s}\n' \
        "$hours" "$label" "$wall" "$((rss / 1024))" "$bytes"
}

printf '{"hours": %s, "step": "bags", "bags": %s, "bytes": %s}\n' "$hours" "$count" "$bag_bytes"
rm -rf "$out/one" "$out/shard-1" "$out/shard-2" "$out/merged"
step import-1 "$out/one" "$bin" import "${list[@]}" --profile bit-bots -o "$out/one"
start=$(date +%s%N)
step import-2-shard-1 "$out/shard-1" "$bin" import "${list[@]}" --profile bit-bots -o "$out/shard-1" --shard 1/2 &
first=$!
step import-2-shard-2 "$out/shard-2" "$bin" import "${list[@]}" --profile bit-bots -o "$out/shard-2" --shard 2/2
wait "$first"
ms=$((($(date +%s%N) - start) / 1000000))
printf '{"hours": %s, "step": "import-2", "wall_s": %d.%03d}\n' "$hours" $((ms / 1000)) $((ms % 1000))
step merge "$out/merged" "$bin" merge "$out/shard-1" "$out/shard-2" -o "$out/merged"
step windows "" "$bin" bench windows "$out/merged" --count 200000
sed -n 1,12p "$out/windows.log" >&2
rm -rf "$out/model"
step train "$out/model" "$bin" train "$out/merged" --config tiny --max-steps 20 -o "$out/model"
