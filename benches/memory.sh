#!/bin/bash
# Peak memory and particle-substeps/s of `softsub run` at 100k, 1M and 4M particles,
# CPU and GPU (lavapipe or a hardware adapter), recording .sim + .pdc (issue 14).
#
#   cargo build --release && benches/memory.sh [SIDES...]
#
# SIDES: lattice block edges (46: 103 823 particles, 100: 1 030 301, 159: 4 044 960);
# BACKENDS="cpu gpu" by default, FRAMES=2. Peak = VmHWM of the child, polled from
# /proc/<pid>/status; `check` = the figure `softsub check` prints for that backend.
# Prints one Markdown table row per run.
set -euo pipefail
B=${SOFTSUB:-target/release/softsub}
FRAMES=${FRAMES:-2}
BACKENDS=${BACKENDS:-cpu gpu}
SIDES=${*:-46 100 159}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
echo "| backend | particles | check (MB) | peak VmHWM (MB) | B/particle | fixed (MB) | B/particle less fixed | check/peak | particle-substeps/s |"
echo "|---|---:|---:|---:|---:|---:|---:|---:|---:|"
for side in $SIDES; do
  h=$((side / 2)); w=$((side * 2))
  scene=$work/lattice$side.scene
  cat > "$scene" <<SCENE
<?xml version="1.0" encoding="UTF-8"?>
<Scene Name="lattice$side" FramesPerSecond="24" Frames="$FRAMES" Substeps="8">
  <Environment Width="$w" Height="$w" Depth="$w" NormalAttenuation="0.3" TangentAttenuation="0.95"/>
  <Fluid Name="water" InteractionDistance="1.5" Amplitude="1" FiniteDistance="1"
         MinimumForce="-0.5" MaximumForce="20" Viscosity="0.2" ParticleSize="1" Colour="0.3 0.5 1">
    <Box Min="-$h 0.5 -$h" Max="$h $side.5 $h" Spacing="1" Jitter="0.1" Seed="4"/>
  </Fluid>
</Scene>
SCENE
  check=$("$B" check "$scene")
  n=$(echo "$check" | awk '/particles in all/ {print $1}')
  for backend in $BACKENDS; do
    up=$(echo "$backend" | tr a-z A-Z)
    est=$(echo "$check" | awk -v b="peak on the $up" 'index($0, b) {print $3}')
    fixed=$(echo "$check" | awk -v b="peak on the $up" 'index($0, b) {sub(/.*per particle \+ /, ""); print $1}')
    "$B" run --backend "$backend" --out "$work/out" "$scene" > "$work/log" 2>&1 &
    pid=$!; hwm=0
    while kill -0 $pid 2>/dev/null; do
      h=$(awk '/VmHWM/ {print $2}' /proc/$pid/status 2>/dev/null || true)
      [ -n "$h" ] && hwm=$h
      sleep 0.05
    done
    if ! wait $pid; then echo "| $backend | $n | $est | failed: $(tail -1 "$work/log") | | | | | |"; continue; fi
    rate=$(grep -o '[0-9.e+]* particle-substeps/s' "$work/log" | awk '{print $1}')
    awk -v b="$backend" -v n="$n" -v e="$est" -v k="$hwm" -v r="$rate" -v f="$fixed" 'BEGIN {
      peak = k * 1024; printf "| %s | %d | %.1f | %.1f | %.0f | %.1f | %.0f | %.3f | %s |\n", b, n, e, peak / 1e6, peak / n, f, (peak - f * 1e6) / n, e * 1e6 / peak, r }'
    rm -rf "$work/out"
  done
done
