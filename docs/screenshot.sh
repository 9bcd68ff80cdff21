#!/usr/bin/env bash
# How docs/rerun-demo.jpg was taken: the demo's recording in the real Rerun web viewer, in
# Chromium under Xvfb with SwiftShader WebGL. Needs the Debian packages chromium, xvfb and
# imagemagick, and `rerun` from `pip install rerun-sdk==0.36.3` (the viewer matching the SDK)
# on the PATH. Not part of CI.
set -euo pipefail
demo=${1:-/tmp/lidar-ood-demo}
out=${2:-docs/rerun-demo.jpg}
display=:${DISPLAY_NUMBER:-97}
cargo run --release -- demo --out "$demo" >/dev/null
# At exit, everything this script started goes (pip's `rerun` is a wrapper around a child).
trap 'kill 0' EXIT
rerun "$demo/demo.rrd" --serve-web --web-viewer-port 9090 --bind 127.0.0.1 >/dev/null 2>&1 &
Xvfb "$display" -screen 0 1920x1080x24 -nolisten tcp >/dev/null 2>&1 &
sleep 3
profile=$(mktemp -d)
DISPLAY=$display chromium --no-sandbox --use-angle=swiftshader --enable-unsafe-swiftshader \
    --no-first-run --disable-background-networking --disable-component-update --disable-sync \
    --user-data-dir="$profile" --window-position=0,0 --window-size=1920,1080 --kiosk \
    "http://127.0.0.1:9090/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A9876%2Fproxy&renderer=webgl" \
    >/dev/null 2>&1 &
sleep 80 # the software-rendered viewer takes about a minute to load and draw
DISPLAY=$display import -window root "$profile/shot.png"
convert "$profile/shot.png" -resize 1600x -quality 88 "$out"
echo "wrote $out"
