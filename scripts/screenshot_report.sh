#!/usr/bin/env bash
# Render an HTML report in headless Chromium (offline) and save a screenshot, to look at it as
# a user would. Needs Debian's chromium (apt-get install chromium). Refresh docs/report.png:
#   hexcert certify jelenkovic2004-table1 --tolerance 0.01 --out t.parquet --report report.html --spec 0.4 && scripts/screenshot_report.sh report.html docs/report.png
#   scripts/screenshot_report.sh [REPORT.html] [OUT.png]
set -euo pipefail
report=${1:-report.html}
out=${2:-docs/report.png}
profile=$(mktemp -d)
chromium --headless --no-sandbox --disable-gpu --enable-unsafe-swiftshader --disable-quic \
  --no-first-run --disable-background-networking --disable-component-update --disable-sync \
  --user-data-dir="$profile" --window-size=1200,3000 --virtual-time-budget=15000 \
  --screenshot="$out" "file://$(realpath "$report")" 2>/dev/null
rm -rf "$profile"
echo "wrote $out"
