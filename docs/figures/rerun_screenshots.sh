#!/usr/bin/env bash
# Headless screenshots of each scenario's Rerun recording (docs/rerun.md), as docs/figures/rerun_*.png.
# Needs a virtual X server and Mesa's software Vulkan driver (Debian: xvfb, mesa-vulkan-drivers,
# libvulkan1); the viewer's GL backend lacks a texture format it needs, so Vulkan is forced.
# The viewer opens each recording, a client moves its time cursor to the run's end (it would
# otherwise start playing from t = 0), and the viewer saves its own picture and quits.
# Usage: bash docs/figures/rerun_screenshots.sh   (from the repository root, in its venv)
set -euo pipefail
out=docs/figures
tmp=$(mktemp -d)
viewer=$(python -c "import os, rerun_cli; print(os.path.join(os.path.dirname(rerun_cli.__file__), 'rerun'))")
export WGPU_BACKEND=vulkan LIBGL_ALWAYS_SOFTWARE=1 RERUN_ANALYTICS=0 XDG_RUNTIME_DIR="$tmp/xdg"
mkdir -p -m 700 "$XDG_RUNTIME_DIR"
display=:$((90 + RANDOM % 100))
Xvfb "$display" -screen 0 1400x900x24 -nolisten tcp > "$tmp/xvfb.log" 2>&1 &
xvfb=$!
trap 'kill "$xvfb" 2>/dev/null || true; rm -rf "$tmp"' EXIT
export DISPLAY=$display
sleep 2
shot() {   # name, thetad run arguments…
  local name=$1; shift
  thetad run "$@" --rrd "$tmp/$name.rrd" --out-dir "$tmp/$name" > /dev/null
  "$viewer" --port 9879 --hide-welcome-screen --window-size 1400x900 \
    --screenshot-to "$out/rerun_$name.png" "$tmp/$name.rrd" > "$tmp/$name.log" 2>&1 &
  local pid=$!
  python - rerun+http://127.0.0.1:9879/proxy <<'PY' || echo "the time cursor was not moved for $name"
import sys, time
import rerun as rr
start = time.time()
while time.time() - start < 60:            # until the viewer answers with its recording loaded
    try:
        viewer = rr.Viewer.connect(sys.argv[1])
        state = viewer.get_state()
        if state.recordings and not state.loading:
            viewer.set_time(play_state="following")
            sys.exit(0)
    except Exception:
        pass
    time.sleep(0.2)
sys.exit(1)
PY
  wait "$pid"
  echo "$out/rerun_$name.png"
}
shot benchmark2d benchmark2d --set 'x0=[10,10]'
shot rlv rlv
shot j2formation j2formation --set 'horizon="0.6T"'
shot consensus consensus
