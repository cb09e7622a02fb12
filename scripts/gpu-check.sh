#!/usr/bin/env bash
# Trains sd-default with images (ten 224 px frames a window, ResNet-18 trained with the
# rest, batch 16) for STEPS steps on the first CUDA GPU and prints steps/s, for a machine
# with an NVIDIA GPU and its driver (burn's CUDA backend loads the driver at run time).
# The data: a generated 60 s Bit-Bots-shaped bag with JPEG frames. A 2-step run first
# compiles the GPU's kernels; the figure is the difference of the two runs' times.
#   scripts/gpu-check.sh [STEPS]        (default 20)
# The build needs the network once: cubecl-cuda's nvptx backend (cubecl-llvm) downloads an
# LLVM bundle in its build script (tracel-llvm-bundler). On a GPU machine without a network,
# build on one with it (the same target/) first. `DOCS_RS=1 cargo check --features cuda`
# checks that the feature compiles without that download.
set -euo pipefail
cd "$(dirname "$0")/.."
steps=${1:-20}
cargo build --release --features cuda
bin=target/release/soccerdata
work=${CARGO_TARGET_DIR:-target}/tmp/gpu-check
rm -rf "$work"
mkdir -p "$work"
"$bin" fixture -o "$work/bag.mcap" --duration 60 --images jpeg >/dev/null
"$bin" import "$work/bag.mcap" --profile bit-bots -o "$work/ds" >/dev/null
run() {
  local start end
  start=$(date +%s.%N)
  "$bin" train "$work/ds" --config sd-default --gpu --max-steps "$1" -o "$work/model-$1" --json >/dev/null
  end=$(date +%s.%N)
  python3 -c "print($end - $start)"
}
short=$(run 2)
long=$(run $((steps + 2)))
python3 -c "s = $long - $short; print(f'sd-default, batch 16, 10 frames of 224 px, CUDA: $steps steps in {s:.1f} s, {$steps / s:.3f} steps/s')"
