#!/usr/bin/env bash
# Renders an HTML report (from `soccerdata stats --html`) in headless Chromium to a PNG,
# so a person (or a session) can look at it: scripts/screenshot-report.sh report.html out.png
set -euo pipefail
html=$(realpath "$1")
out=$(realpath -m "${2:-report.png}")
browser=$(command -v chromium || command -v chromium-browser || command -v google-chrome)
profile=$(mktemp -d)
trap 'rm -rf "$profile"' EXIT
"$browser" --headless --no-sandbox --disable-gpu --disable-quic --no-first-run \
  --disable-background-networking --disable-component-update --disable-sync \
  --user-data-dir="$profile" --window-size=1000,2200 --hide-scrollbars \
  --screenshot="$out" "file://$html" 2>/dev/null
echo "$out"
