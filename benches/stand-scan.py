#!/opt/softsub-venv/bin/python
"""Will a substance stand? A block of it on the floor, W x H x D, for 3 s (72 frames at
24 fps); prints the lowest and last 95th-percentile height of its particles relative to
frame 0, and whether the run diverged. The table of scenes/README.md ("Substances that
stand") is this script's output (cargo build --release first):

    benches/stand-scan.py [--out DIR] [--frames N] A MAXF CUT VISC SUBSTEPS PACKING H [W D]

A is Amplitude (MinimumForce = -A), MAXF MaximumForce, CUT InteractionDistance, VISC
Viscosity; FiniteDistance 1, Spacing 1, Jitter 0.02, gravity -9.81, mass 1; W and D
default to 10. Reads the frames with its own parser (numpy), sharing no code with
softsub.
"""
import argparse, glob, os, re, subprocess, sys, tempfile
import numpy as np

ap = argparse.ArgumentParser()
ap.add_argument("--out", default=None)
ap.add_argument("--frames", type=int, default=72)
ap.add_argument("a"); ap.add_argument("maxf"); ap.add_argument("cut"); ap.add_argument("visc")
ap.add_argument("substeps"); ap.add_argument("packing"); ap.add_argument("h", type=float)
ap.add_argument("w", type=float, nargs="?", default=10.0)
ap.add_argument("d", type=float, nargs="?", default=10.0)
a = ap.parse_args()
root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
exe = os.path.join(root, "target", "release", "softsub")
out = a.out or tempfile.mkdtemp(prefix="stand-scan-")
os.makedirs(out, exist_ok=True)
env = max(a.w, a.d) * 3 + 20
scene = f"""<Scene Name="block" FramesPerSecond="24" Frames="{a.frames}" Substeps="{a.substeps}">
  <Environment Width="{env}" Height="{a.h * 2 + 10}" Depth="{env}" NormalAttenuation="0.3" TangentAttenuation="0.8"/>
  <Fluid Name="b" InteractionDistance="{a.cut}" Amplitude="{a.a}" FiniteDistance="1"
         MinimumForce="-{a.a}" MaximumForce="{a.maxf}" Viscosity="{a.visc}">
    <Box Min="{-a.w / 2} 0.5 {-a.d / 2}" Max="{a.w / 2} {0.5 + a.h} {a.d / 2}" Spacing="1"
         Jitter="0.02" Seed="1" Packing="{a.packing}"/>
  </Fluid>
</Scene>
"""
path = os.path.join(out, "block.scene")
open(path, "w").write(scene)
r = subprocess.run([exe, "run", path, "--out", os.path.join(out, "sim"), "--format", "sim",
                    "-q", "--overwrite", "--backend", "cpu"], capture_output=True, text=True)
heights = []
for f in sorted(glob.glob(os.path.join(out, "sim", "*.sim"))):
    m = re.search(r"<Particles>([^<]*)</Particles>", open(f).read(), re.S)
    y = np.array(m.group(1).split(), dtype=float).reshape(-1, 3)[:, 1]
    heights.append(np.percentile(y, 95))
rel = np.array(heights) / heights[0]
m = re.search(r"frame (\d+): \S+ diverged", r.stderr)
print(f"A={a.a} MaximumForce={a.maxf} InteractionDistance={a.cut} Viscosity={a.visc} "
      f"substeps={a.substeps} {a.packing} {a.w:g}x{a.h:g}x{a.d:g}: lowest {rel.min():.3f} "
      f"last {rel[-1]:.3f} frames {len(rel) - 1}" + (f" DIVERGED at frame {m.group(1)}" if m else ""),
      flush=True)
