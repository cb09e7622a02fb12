#!/usr/bin/env bash
# Renders HTML reports and SVG pictures (stats --html, loss.svg) to PNG with headless
# Chromium, to look at them as a browser shows them. Writes FILE.png beside each FILE.
#   scripts/screenshot-report.sh report.html model/loss.svg [--width W] [--height H]
# (a page at 1280 x 2400, an SVG at its own size, unless told)
# Needs chromium (Debian: apt-get install chromium).
set -euo pipefail
width=
height=
files=()
while [ $# -gt 0 ]; do
  case "$1" in
    --width) width="$2"; shift 2 ;;
    --height) height="$2"; shift 2 ;;
    *) files+=("$1"); shift ;;
  esac
done
[ ${#files[@]} -gt 0 ] || { echo "usage: $0 FILE.html|FILE.svg... [--width W] [--height H]" >&2; exit 2; }
browser=$(command -v chromium || command -v chromium-browser || command -v google-chrome || true)
[ -n "$browser" ] || { echo "$0: needs chromium (apt-get install chromium)" >&2; exit 1; }
profile=$(mktemp -d)
trap 'rm -rf "$profile"' EXIT
for f in "${files[@]}"; do
  [ -f "$f" ] || { echo "$0: no file $f" >&2; exit 1; }
  out="${f%.*}.png"
  # An SVG's own size (its root's width and height), a page 1280 x 2400 unless told.
  w=${width:-$(grep -o -m1 '<svg[^>]*' "$f" | grep -o 'width="[0-9]*' | head -1 | tr -dc 0-9)}
  h=${height:-$(grep -o -m1 '<svg[^>]*' "$f" | grep -o 'height="[0-9]*' | head -1 | tr -dc 0-9)}
  case "$f" in *.svg) ;; *) w=${width:-1280}; h=${height:-2400} ;; esac
  "$browser" --headless --no-sandbox --disable-gpu --disable-quic --no-first-run \
    --disable-background-networking --disable-component-update --disable-sync \
    --user-data-dir="$profile" --hide-scrollbars --window-size="${w:-1280},${h:-2400}" \
    --screenshot="$(realpath -m "$out")" "file://$(realpath "$f")" 2>/dev/null
  echo "$out"
done
