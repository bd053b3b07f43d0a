#!/usr/bin/env bash
# Render the main job's HTML report in headless Chromium and save a screenshot, to look at it
# as a user would. Needs Debian's chromium (apt-get install chromium).
#   scripts/screenshot_report.sh [REPORT.html] [OUT.png]
set -euo pipefail
report=${1:-report.html}
out=${2:-docs/report.png}
profile=$(mktemp -d)
chromium --headless --no-sandbox --disable-gpu --disable-quic --no-first-run \
  --disable-background-networking --disable-component-update --disable-sync \
  --user-data-dir="$profile" --window-size=1200,2700 --screenshot="$out" \
  "file://$(realpath "$report")" 2>/dev/null
rm -rf "$profile"
echo "wrote $out"
