#!/usr/bin/env python3
"""How often `softsub check`'s "will it stand" estimate is right on the table of
scenes/README.md ("Substances that stand"): blocks measured by benches/stand-scan.py,
which the estimate's calibration (benches/stand_scan.rs) never saw. For each block of
the table it writes the same scene, runs `softsub check` on it (cargo build --release
first) and compares the verdict ("will slump", "may sag" = marginal, else stands) with
the measured lowest height over 3 s (stood: 0.85 or more). Runs that diverged are left
out: they are not a question of standing.

    benches/stand-check-vs-table.py
"""
import os, re, subprocess, tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXE = os.path.join(ROOT, "target", "release", "softsub")
tmp = tempfile.mkdtemp(prefix="stand-check-")
rows=[(400,4000,1.8,8,64),(3,25,1.8,1.2,8),(30,300,1.8,1.2,16),(100,1000,1.8,6,32),(200,2000,1.8,6,48),(300,3000,1.8,6,64),(300,600,1.8,6,64),(300,3000,1.5,6,64)]
# measured (lowest over 3 s) from scenes/README.md "Substances that stand": fcc / cubic for H = 5, 10, 20, 30
meas={
(400,4000,1.8):[(.868,.893),(.893,.820),(.894,.855),(.864,.839)],
(3,25,1.8):[(.406,.400),(.280,.289),(.179,.182),(.125,.136)],
(30,300,1.8):[(.754,.678),(.606,.497),(.473,.357),(.359,.251)],
(100,1000,1.8):[(.844,.725),(.847,.756),(.683,.714),(.658,.611)],
(200,2000,1.8):[(.855,.867),(.876,.778),(.705,.806),(.689,.758)],
(300,3000,1.8):[(.866,.890),(.885,.781),(.879,.844),(.702,.819)],
(300,600,1.8):[(.866,None),(.885,None),(None,None),(None,None)],
(300,3000,1.5):[(.873,.896),(.890,.791),(.716,.827),(.676,.730)],
}
right=0; total=0; miss=[]; margs=[]
for (A,M,C,V,S) in rows:
  for hi,H in enumerate([5,10,20,30]):
    for pi,pack in enumerate(['fcc','cubic']):
      m=meas[(A,M,C)][hi][pi]
      if m is None: continue  # diverged runs: not a standing question
      w=d=10; env=max(w,d)*3+20
      sc=f'''<Scene Name="block" FramesPerSecond="24" Frames="72" Substeps="{S}">
  <Environment Width="{env}" Height="{H*2+10}" Depth="{env}" NormalAttenuation="0.3" TangentAttenuation="0.8"/>
  <Fluid Name="b" InteractionDistance="{C}" Amplitude="{A}" FiniteDistance="1"
         MinimumForce="-{A}" MaximumForce="{M}" Viscosity="{V}">
    <Box Min="{-w/2} 0.5 {-d/2}" Max="{w/2} {0.5+H} {d/2}" Spacing="1" Jitter="0.02" Seed="1" Packing="{pack}"/>
  </Fluid>
</Scene>'''
      path = os.path.join(tmp, 'b.scene'); open(path, 'w').write(sc)
      out=subprocess.run([EXE, 'check', path],capture_output=True,text=True).stdout
      says = 'will slump' not in out
      marg = 'may sag' in out
      stood = m>=0.85
      total+=1
      if marg:
          margs.append((A,M,C,V,pack,H,m)); continue
      right+= says==stood
      sh=re.search(r'resists a shear of ([\d.]+)',out).group(1)
      if says!=stood: miss.append((A,M,C,V,pack,H,m,sh,says))
print(f"{total} blocks, {len(margs)} marginal; right {right} of {total-len(margs)}"); print("marginal:", margs)
for x in miss: print(x)
