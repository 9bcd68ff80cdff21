#!/usr/bin/env bash
# How docs/rerun-demo.jpg was taken: the demo's recording in the real Rerun web viewer, in
# Chromium under Xvfb with SwiftShader WebGL. Needs the Debian packages chromium, xvfb and
# imagemagick, and a venv with rerun-sdk==0.36.3 (the viewer matching the SDK). Not part of CI.
set -euo pipefail
demo=${1:-/tmp/lidar-ood-demo}
out=${2:-docs/rerun-demo.jpg}
cargo run --release -- demo --out "$demo" >/dev/null
rerun "$demo/demo.rrd" --serve-web --web-viewer-port 9090 --bind 127.0.0.1 &
viewer=$!
Xvfb :99 -screen 0 1920x1080x24 &
xvfb=$!
profile=$(mktemp -d)
DISPLAY=:99 chromium --no-sandbox --use-angle=swiftshader --enable-unsafe-swiftshader \
    --no-first-run --disable-background-networking --disable-component-update --disable-sync \
    --user-data-dir="$profile" --window-position=0,0 --window-size=1920,1080 --kiosk \
    "http://127.0.0.1:9090/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A9876%2Fproxy&renderer=webgl" \
    >/dev/null 2>&1 &
browser=$!
sleep 80 # the software-rendered viewer takes about a minute to load and draw
DISPLAY=:99 import -window root "$profile/shot.png"
convert "$profile/shot.png" -resize 1600x -quality 88 "$out"
kill "$browser" "$viewer" "$xvfb"
echo "wrote $out"
