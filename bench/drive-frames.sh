#!/usr/bin/env bash
# The live node with a camera, one binary after another on the same model and bag: `play
# BAG` into `drive MODEL` over DDS on loopback (a network namespace of its own, unshare -rn),
# each camera frame through the backbone while the predictions run. Prints, per binary, the
# predictions made, their compute latency and how long each waited to start (a binary that
# does not report the wait shows "-"), the frames' encoding, and what went stale or was
# dropped. Figures only, never asserted.
#   bench/drive-frames.sh MODEL BAG BIN [BIN...]
# A model and bag to run it on (224 px frames, ten of them, the camera at 30 Hz):
#   soccerdata fixture -o cam.mcap --duration 40 --camera-rate 30
#   soccerdata import cam.mcap --profile bit-bots -o cam-ds
#   echo '{"base":"tiny","model":{"use_images":true,"image_size":224},"train":{"batch_size":2}}' > c.json
#   soccerdata train cam-ds --config c.json --max-steps 20 -o cam-teacher
#   soccerdata distill cam-teacher cam-ds --max-steps 20 -o cam-student
set -euo pipefail
model=$(realpath "$1") bag=$(realpath "$2")
shift 2
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
k=0
for bin in "$@"; do
  k=$((k + 1))
  bin=$(realpath "$bin")
  cat > "$out/session.sh" <<EOS
set -e
ip link set lo up
ip link set lo multicast on
"$bin" drive "$model" --profile bit-bots --command-topic /policy/command --json > "$out/drive$k.json" 2> "$out/drive$k.err" & drv=\$!
"$bin" play "$bag" --wait-for /imu/data --json > "$out/play.json" 2> "$out/play.err"
kill -INT \$drv
wait \$drv
EOS
  timeout 600 unshare -rn bash "$out/session.sh"
done
python3 - "$out" "$@" <<'EOP'
import json, sys
d, bins = sys.argv[1], sys.argv[2:]
print("| binary | predictions | latency p50 / p99 ms | waited p50 / p99 ms | frame encode p50 ms | frames encoded | stale ticks | points dropped | frames dropped | late ticks |")
print("|---|---|---|---|---|---|---|---|---|---|")
for k, b in enumerate(bins, 1):
    x = json.load(open(f"{d}/drive{k}.json"))
    wait = "-" if "wait_ms_p50" not in x else f"{x['wait_ms_p50']:.2f} / {x['wait_ms_p99']:.2f}"
    enc = x.get("frame_encode_ms_p50")
    print(f"| {b} | {x['inferences']} | {x['latency_ms_p50']:.2f} / {x['latency_ms_p99']:.2f} | {wait} "
          f"| {'-' if enc is None else f'{enc:.1f}'} | {x['frames_encoded']} | {x['stale_ticks']} "
          f"| {x['dropped_points']} | {x.get('dropped_frames', '-')} | {x['late_ticks']} |")
EOP
