#!/usr/bin/env bash
# softsub `surface` against splashsurf on the same frame (issue 25, item 1).
#
#   benches/surface-vs-splashsurf.sh [RUNS]      (RUNS: timed runs of each, default 3)
#
# The frame: scenes/fig504-200k.scene run 3 frames (`--format sim`, CPU) into a
# temporary folder, frame 2 (205,379 particles). softsub surfaces it with the scene's
# defaults (Radius 1.5, Threshold 0.75, CellSize 0.25, volume control on);
# splashsurf (through pysplashsurf, the `PYTHON` interpreter, default python3) with a
# 0.25 cube, particle radius 0.5, smoothing length 2 × radius (1.0), its default
# iso-surface threshold 0.6: the closest surface to softsub's. softsub writes its OBJ
# (58 MB); splashsurf's mesh is not written (its writer needs meshio): a handicap for
# softsub. Runs
# alternate (softsub, splashsurf, softsub, …) at 2 threads (the machine's) and at
# RAYON_NUM_THREADS=1; the table gives medians. softsub's time is its closing line's
# seconds a frame (read, mesh, write) and the whole process; splashsurf's is the
# reconstruct_surface call and the whole Python process (start, import, read, call).
#
# Without pysplashsurf it says so, times softsub alone and exits 0 (install:
# `python3 -m venv /tmp/splash-venv && /tmp/splash-venv/bin/pip install pysplashsurf
# numpy`, then `PYTHON=/tmp/splash-venv/bin/python benches/surface-vs-splashsurf.sh`).
set -euo pipefail
cd "$(dirname "$0")/.."
RUNS=${1:-3}
PYTHON=${PYTHON:-python3}
cargo build --release --locked -q
BIN=$PWD/target/release/softsub
SCENE=$PWD/scenes/fig504-200k.scene
WORK=$(mktemp -d /tmp/surface-vs-splashsurf.XXXXXX)
trap 'rm -rf "$WORK"' EXIT
"$BIN" -q run "$SCENE" --frames 3 --format sim --backend cpu --out "$WORK/sim" >/dev/null
"$BIN" -q export "$WORK/sim" --scene "$SCENE" --format ply --frames 2 --out "$WORK/ply" \
  >/dev/null 2>&1
PLY=$(find "$WORK/ply" -name '*.0002.ply' | head -1)

cat >"$WORK/splash.py" <<'EOF'
import sys, time
t0 = time.perf_counter()
import numpy as np
import pysplashsurf
ply, out = sys.argv[1], sys.argv[2]
data = open(ply, "rb").read()
end = data.index(b"end_header\n") + len(b"end_header\n")
n = int([l for l in data[:end].split(b"\n") if l.startswith(b"element vertex")][0].split()[2])
rec = np.frombuffer(data[end:], dtype=[("p", "<f4", 3), ("id", "<i4")], count=n)
pts = np.ascontiguousarray(rec["p"], dtype=np.float64)
t1 = time.perf_counter()
# pysplashsurf 0.14.1 takes the smoothing length and the cube size in particle radii
# (as splashsurf's command line does; its docstring says absolute): 2 r = 1.0 and
# 0.25 = 0.5 r. Taken as absolute (1.0 and 0.25), it meshes every particle on its own
# (58 M triangles).
res = pysplashsurf.reconstruct_surface(
    pts, particle_radius=0.5, smoothing_length=2.0, cube_size=0.5)
t2 = time.perf_counter()
mesh = res.mesh if hasattr(res, "mesh") else res
t3 = time.perf_counter()
print(f"{t2 - t1:.3f} {t3 - t0:.3f} {len(mesh.triangles)} {n}")
EOF

have_splash=1
if ! "$PYTHON" -c 'import pysplashsurf, numpy' 2>/dev/null; then
  have_splash=0
  echo "pysplashsurf is not importable by $PYTHON: timing softsub alone (see the header)"
fi

median() { sort -g | awk '{a[NR]=$1} END {print (NR % 2) ? a[(NR+1)/2] : (a[NR/2]+a[NR/2+1])/2}'; }

for threads in 2 1; do
  : >"$WORK/ss.$threads" ; : >"$WORK/ssw.$threads"; : >"$WORK/sp.$threads"; : >"$WORK/spw.$threads"
  for _ in $(seq "$RUNS"); do
    t0=$(date +%s.%N)
    line=$(RAYON_NUM_THREADS=$threads "$BIN" -q surface "$WORK/sim" --scene "$SCENE" \
      --frames 2 --out "$WORK/softsub")
    t1=$(date +%s.%N)
    echo "$line" | sed -E 's/.* ([0-9.]+) s per frame.*/\1/' >>"$WORK/ss.$threads"
    echo "$t1 - $t0" | bc >>"$WORK/ssw.$threads"
    tris=$(echo "$line" | sed -E 's/^1 frames, ([0-9]+) triangles.*/\1/')
    if [ "$have_splash" = 1 ]; then
      read -r call whole stris n < <(RAYON_NUM_THREADS=$threads "$PYTHON" "$WORK/splash.py" \
        "$PLY" "$WORK/splash.obj")
      echo "$call" >>"$WORK/sp.$threads"
      echo "$whole" >>"$WORK/spw.$threads"
    fi
  done
  ss=$(median <"$WORK/ss.$threads"); ssw=$(median <"$WORK/ssw.$threads")
  if [ "$have_splash" = 1 ]; then
    sp=$(median <"$WORK/sp.$threads"); spw=$(median <"$WORK/spw.$threads")
    printf '%s threads: softsub %.2f s a frame (%.2f s process), %s triangles; splashsurf %.2f s call (%.2f s process), %s triangles, %s particles; splashsurf / softsub: %.2f (call / frame), %.2f (processes)\n' \
      "$threads" "$ss" "$ssw" "$tris" "$sp" "$spw" "$stris" "$n" \
      "$(echo "$sp / $ss" | bc -l)" "$(echo "$spw / $ssw" | bc -l)"
  else
    printf '%s threads: softsub %.2f s a frame (%.2f s process), %s triangles\n' \
      "$threads" "$ss" "$ssw" "$tris"
  fi
done
echo "medians of $RUNS alternating runs; load average: $(cut -d' ' -f1-3 /proc/loadavg)"
