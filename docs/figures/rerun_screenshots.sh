#!/usr/bin/env bash
# Headless screenshots of each scenario's Rerun recording (docs/rerun.md), as docs/figures/rerun_*.png.
# Needs a virtual X server and Mesa's software Vulkan driver (Debian: xvfb, mesa-vulkan-drivers);
# the viewer's GL backend lacks a texture format it needs, so Vulkan is forced.
# Usage: bash docs/figures/rerun_screenshots.sh   (from the repository root, in its venv)
set -euo pipefail
out=docs/figures
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
shot() {   # name, thetad run arguments…
  local name=$1; shift
  thetad run "$@" --rrd "$tmp/$name.rrd" --out-dir "$tmp/$name" > /dev/null
  xvfb-run -a -s "-screen 0 1400x900x24" env RERUN_ANALYTICS=0 WGPU_BACKEND=vulkan \
    rerun "$tmp/$name.rrd" --screenshot-to "$out/rerun_$name.png" --window-size 1400x900 \
    > "$tmp/$name.log" 2>&1
  echo "$out/rerun_$name.png"
}
shot benchmark2d benchmark2d --set 'x0=[10,10]'
shot rlv rlv
shot j2formation j2formation --set 'horizon="0.6T"'
shot consensus consensus
