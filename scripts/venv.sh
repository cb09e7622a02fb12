#!/usr/bin/env bash
# Makes the venv NAME under the target's tmp folder holding REQUIREMENTS, as the tests do
# on first use (tests/common/mod.rs) and in the same place, unless an install of the same
# file is there already; prints its python. Used by bench/vs-torch, and by .ci/run to
# install while the tests build.
#   scripts/venv.sh NAME REQUIREMENTS
set -euo pipefail
cd "$(dirname "$0")/.."
name=$1 want=$2
venv=${CARGO_TARGET_DIR:-target}/tmp/$name
if ! cmp -s "$want" "$venv/requirements.txt" 2>/dev/null || [ ! -x "$venv/bin/python3" ]; then
  # Built aside and renamed into place, so an interrupted install is never taken.
  partial="$venv.partial-$$"
  rm -rf "$partial"
  mkdir -p "$(dirname "$venv")"
  python3 -m venv "$partial"
  # No wheel cache and pip's scratch beside the venv: torch needs the disk once, not three times.
  mkdir -p "$partial.scratch"
  TMPDIR="$partial.scratch" "$partial/bin/python3" -m pip install --quiet --disable-pip-version-check --no-cache-dir -r "$want"
  rm -rf "$partial.scratch"
  cp "$want" "$partial/requirements.txt"
  rm -rf "$venv"
  mv "$partial" "$venv"
fi
echo "$venv/bin/python3"
