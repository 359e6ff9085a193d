#!/usr/bin/env bash
# GPU report for a machine with an NVIDIA GPU (issue 13): builds softsub, runs the GPU
# tests, measures particle-substeps/s on the GPU backend at 100 k, 1 M and 4 M particles
# and the largest lattice that fits, then (within the budget) where a substep's time
# goes: each pass on its own (`benches/passes.rs`, gpu_pass) and the force kernel's loads
# against its arithmetic (`benches/gpu_loads.rs`), and writes `gpu-report.md` (override
# with REPORT=path). Budget: under 8 minutes on an H100.
#
# Workload: the LAMMPS comparison's lattice (benches/lattice-100k.scene) scaled to N
# particles: a simple-cubic lattice at spacing 1 in a closed box, cut-off 1.6, 8
# substeps a frame. Rate = N × 8 × (F − 1) / (t_F − t_1), from two runs of F and 1
# frames with `--no-record` (start-up and world building cancel out).
#
# Settings (environment): SIZES (particle counts, default "100000 1000000 4000000"),
# FRAMES (default 25), CAP (the largest count tried, default 40000000: above the
# 20 M goal, and a world of that size builds in well under the run timeout), RUN_TIMEOUT
# (seconds a run may take, default 120), BUDGET (seconds after which no further size is
# started, default 420). ANY_GPU=1 runs without nvidia-smi (a dry run on any adapter,
# lavapipe included), with MEM_MIB for the device's memory (default 2048).
#
# For a GPU machine without Rust: PREPARE=DIR here builds softsub, the GPU tests and the
# two benches and puts stripped copies in DIR with the path they were built at; there,
# PREBUILT=DIR runs those instead of building (the tests find the scenes and the
# binary at the path they were built at: where it does not exist it is linked to this
# checkout, and target/release/softsub is put in place).
set -euo pipefail
cd "$(dirname "$0")/.."
report="${REPORT:-gpu-report.md}"
frames="${FRAMES:-25}"
sizes="${SIZES:-100000 1000000 4000000}"
cap="${CAP:-40000000}"
run_timeout="${RUN_TIMEOUT:-120}"
budget="${BUDGET:-420}"
start=$(date +%s)
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT

log() { echo "[gpu-report] $*" >&2; }
gpu_tests="gpu_conformance gpu_scenes gpu_neighbours gpu_bodies"
# The GPU tests are modules of the one integration-test binary: one filter each.
gpu_filters=$(printf -- '%s:: ' $gpu_tests)
profile_benches="passes gpu_loads"

# The executable cargo builds for target $2 of kind $1 (test, bench), built first.
artifact() {
  local kind=$1 name=$2 cmd=(test --release)
  [ "$kind" = bench ] && cmd=(bench)
  cargo "${cmd[@]}" --locked -q --no-run "--$kind" "$name" --message-format=json 2>/dev/null |
    KIND="$kind" python3 -c 'import os, sys, json
for line in sys.stdin:
    m = json.loads(line)
    if m.get("reason") == "compiler-artifact" and m.get("executable") and m["target"]["kind"] == [os.environ["KIND"]]:
        print(m["executable"])' | tail -n 1
}

if [ -n "${PREPARE:-}" ]; then
  log "preparing $PREPARE (release build, stripped)"
  cargo build --release --locked -q
  mkdir -p "$PREPARE"
  cp target/release/softsub "$PREPARE/softsub"
  exe=$(artifact test integration)
  [ -n "$exe" ] || { echo "gpu-report: no test binary for integration" >&2; exit 2; }
  cp "$exe" "$PREPARE/integration"
  for b in $profile_benches; do
    exe=$(artifact bench "$b")
    [ -n "$exe" ] || { echo "gpu-report: no bench binary for $b" >&2; exit 2; }
    cp "$exe" "$PREPARE/bench-$b"
  done
  strip "$PREPARE"/* 2>/dev/null || log "strip failed: the copies keep their debug information"
  pwd >"$PREPARE/built-at"
  du -sh "$PREPARE" >&2
  exit 0
fi

if [ "${ANY_GPU:-}" = 1 ]; then
  gpu="any adapter (ANY_GPU=1)"
  mem_mib="${MEM_MIB:-2048}"
else
  command -v nvidia-smi >/dev/null || { echo "gpu-report: no nvidia-smi: this script wants an NVIDIA GPU (ANY_GPU=1 for a dry run)" >&2; exit 2; }
  gpu="$(nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | head -1)"
  mem_mib="$(nvidia-smi --query-gpu=memory.total --format=csv,noheader,nounits | head -1 | tr -d ' ')"
fi
log "GPU: $gpu"
over_budget() { [ $(( $(date +%s) - start )) -gt "$budget" ]; }

if [ -n "${PREBUILT:-}" ]; then
  bin="$(cd "$PREBUILT" && pwd)/softsub"
  built_at="$(cat "$PREBUILT/built-at")"
  if [ "$built_at" != "$(pwd)" ] && [ ! -e "$built_at" ]; then
    mkdir -p "$(dirname "$built_at")"
    ln -s "$(pwd)" "$built_at"
  fi
  mkdir -p "$built_at/target/release"
  [ -x "$built_at/target/release/softsub" ] || cp "$bin" "$built_at/target/release/softsub"
else
  log "building (release)"
  cargo build --release --locked -q
  bin=target/release/softsub
fi
if [ "${ANY_GPU:-}" = 1 ]; then
  gpu="$gpu: $("$bin" info 2>/dev/null | head -1 || echo 'no adapter listed')"
  log "GPU: $gpu"
fi

log "GPU tests"
tests_ok=yes
if [ -n "${PREBUILT:-}" ]; then
  CI=true "$PREBUILT/integration" -q $gpu_filters >"$work/tests.log" 2>&1 || tests_ok=no
else
  CI=true cargo test --release --locked -q --test integration -- $gpu_filters >"$work/tests.log" 2>&1 || tests_ok=no
fi
grep -E '^test result|FAILED|panicked' "$work/tests.log" >&2 || tail -n 5 "$work/tests.log" >&2

# A lattice scene of about $1 particles: nx = nz = round(cbrt(N)), ny = N / nx².
scene_for() {
  local n=$1 nx ny half
  nx=$(python3 -c "print(max(2, round($n ** (1/3))))")
  ny=$(( (n + nx * nx - 1) / (nx * nx) ))
  half=$(python3 -c "print($nx / 2)")
  cat >"$work/lattice-$n.scene" <<SCENE
<?xml version="1.0" encoding="UTF-8"?>
<Scene Name="lattice-$n" FramesPerSecond="24" Frames="$frames" Substeps="8">
  <Environment Width="$((nx + 10))" Height="$((ny + 10))" Depth="$((nx + 10))" Reflective="false"
               NormalAttenuation="0.3" TangentAttenuation="0.8" Gravity="0 0 0"/>
  <Fluid Name="mud" InteractionDistance="1.6" Amplitude="1" FiniteDistance="1"
         MinimumForce="-1" MaximumForce="10" Viscosity="0.4" InitialSpeed="0 0 0"
         ParticleSize="1" Colour="0.4 0.3 0.2">
    <Box Min="-$(python3 -c "print($half - 0.5)") 0.5 -$(python3 -c "print($half - 0.5)")" Max="$(python3 -c "print($half - 0.5)") $(python3 -c "print($ny - 0.5)") $(python3 -c "print($half - 0.5)")" Spacing="1"/>
  </Fluid>
</Scene>
SCENE
  echo "$work/lattice-$n.scene"
}

secs() { # seconds a run of $2 frames of scene $1 takes, or "fail"
  local t0 t1
  t0=$(date +%s.%N)
  if timeout "$run_timeout" "$bin" run "$1" --frames "$2" --backend gpu --no-record -q >"$work/run.log" 2>&1; then
    t1=$(date +%s.%N); python3 -c "print($t1 - $t0)"
  else
    echo fail
  fi
}

rate() { # particle-substeps/s at about $1 particles, or "fail: reason"
  local s n t1 tf
  s=$(scene_for "$1")
  n=$("$bin" check "$s" 2>/dev/null | grep -oE '[0-9]+ particles' | head -1 | grep -oE '[0-9]+' || echo "$1")
  t1=$(secs "$s" 1); [ "$t1" = fail ] && { echo "fail: $(tail -c 300 "$work/run.log" | tr '\n' ' ')"; return; }
  tf=$(secs "$s" "$frames"); [ "$tf" = fail ] && { echo "fail: $(tail -c 300 "$work/run.log" | tr '\n' ' ')"; return; }
  python3 -c "print(f'{$n} particles: {$n * 8 * ($frames - 1) / ($tf - $t1):.3e} particle-substeps/s ({$tf - $t1:.2f} s for {8 * ($frames - 1)} substeps)')"
}

# Where a substep's time goes (stdout; stderr too, where gpu_pass prints its table): the
# passes one submission each, then the force kernel's loads against its arithmetic.
profile() {
  local b exe
  for b in $profile_benches; do
    if [ -n "${PREBUILT:-}" ]; then
      exe="$PREBUILT/bench-$b"
    else
      exe=$(artifact bench "$b")
    fi
    [ -n "$exe" ] || { echo "$b: no bench binary"; continue; }
    case "$b" in
      passes) timeout "$run_timeout" "$exe" --bench gpu_pass 2>&1 | sed -n '/^gpu_pass/,/readback/p' || echo "$b: failed or timed out" ;;
      *) timeout "$run_timeout" "$exe" 2>&1 || echo "$b: failed or timed out" ;;
    esac
  done
}

{
  echo "# softsub GPU report"
  echo
  echo "- date: $(date -u +%FT%TZ), commit $(git rev-parse --short HEAD 2>/dev/null || echo unknown)"
  echo "- GPU: $gpu"
  echo "- GPU tests ($gpu_tests, CI=true): $tests_ok"
  echo "- workload: lattice at spacing 1, cut-off 1.6, 8 substeps/frame, $frames vs 1 frames, --backend gpu --no-record"
  echo
  echo "| particles | result |"
  echo "|---:|---|"
  for n in $sizes; do
    if over_budget; then echo "| $n | skipped: past the ${budget} s budget |"; continue; fi
    log "measuring $n"
    echo "| $n | $(rate "$n") |"
  done
  # The largest that fits: from the GPU's memory and `softsub check`'s device buffers
  # for 1 M particles (90 % of the card, at most CAP), tried downwards until a run
  # succeeds.
  mb=$("$bin" check "$(scene_for 1000000)" | grep -oE 'buffers [0-9.]+ MB' | grep -oE '[0-9.]+' | head -1 || true)
  if [ -z "$mb" ]; then
    echo "| largest | not tried: \`softsub check\` printed no device buffer size |"
  else
    per=$(python3 -c "print(max(1, round($mb * 1e6 / 1e6)))")
    max=$(python3 -c "print(min($cap, int($mem_mib * 1048576 * 0.9 / $per)))")
    for n in $max $((max * 3 / 4)) $((max / 2)); do
      if over_budget; then echo "| $n (largest) | skipped: past the ${budget} s budget |"; break; fi
      log "trying the largest: $n (about $per B/particle of device buffers)"
      r=$(rate "$n")
      echo "| $n (largest tried, about $per B/particle) | $r |"
      case "$r" in fail*) ;; *) break ;; esac
    done
  fi
  echo
  echo "## Where a substep's time goes"
  echo
  if over_budget; then
    echo "Skipped: past the ${budget} s budget."
  else
    log "profiling the passes and the force kernel's loads"
    echo '```text'
    profile
    echo '```'
  fi
  echo
  echo "Goals (issue 13): 3e9 particle-substeps/s at 4 M; 20 M particles on one card."
  echo "Total time: $(( $(date +%s) - start )) s."
} >"$report"
cat "$report"
