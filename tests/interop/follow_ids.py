"""Follows a pouring run's particles by id from frame to frame, as a reader sees them
in each format: USD through usd-core's pxr (`points`, `ids`, `velocities` time samples
of the UsdGeomPoints), PLY through plyfile (`x y z vx vy vz id`), VTK through VTK's
vtkXMLPolyDataReader (points, `id`, `velocity`), and the Maya `.pdc` caches through the
reader below, written from the PDC layout (a 28-byte big-endian header: magic `PDC `,
version, byte order, two spare ints, the particle count, the attribute count; then
per attribute a name length, the name, a type code, 3 = one double a particle and
5 = three, and the values; Disney partio's PDC reader reads it the same way). Used by
tests/integration/interop.rs.

usage: follow_ids.py DIR SCENE FPS FLUID[,FLUID...]

For each format and fluid, and each pair of consecutive frames k, k+1 both holding
particles: every id in both must have moved by the mean of its two velocities times
the frame time, within half the change of its velocity times the frame time (exact
for a velocity that changes monotonically over the frame) plus 5 % of the step plus
0.01 (a hundredth of a particle size: a wall's contact moves a particle without a
velocity); and the same particles paired by their place in the arrays instead of their
ids (what a reader that ignores ids would do) must fail that rule at some frame where
a particle died (else the check could not tell). The four formats must agree on every
frame's ids and positions. Exits 1 with MISMATCH on the first failure; prints one JSON
line otherwise.
"""

import glob
import json
import os
import struct
import sys

import numpy as np


def fail(msg):
    print("MISMATCH: " + msg, file=sys.stderr)
    sys.exit(1)


def prim_name(name):
    out = "".join(c if (c.isascii() and c.isalnum()) or c == "_" else "_" for c in name)
    if not out or out[0].isdigit():
        out = "_" + out
    return out


def read_pdc(path):
    data = open(path, "rb").read()
    if data[:4] != b"PDC ":
        fail(f"{path}: no PDC magic")
    version, order, _, _, count, nattr = struct.unpack(">6i", data[4:28])
    if order != 1:
        fail(f"{path}: byte order {order}")
    at, attrs = 28, {}
    for _ in range(nattr):
        (length,) = struct.unpack(">i", data[at : at + 4])
        name = data[at + 4 : at + 4 + length].decode()
        (kind,) = struct.unpack(">i", data[at + 4 + length : at + 8 + length])
        at += 8 + length
        width = {3: 1, 5: 3}.get(kind)
        if width is None:
            fail(f"{path}: attribute {name} of type {kind}")
        values = np.frombuffer(data, dtype=">f8", count=width * count, offset=at)
        at += 8 * width * count
        attrs[name] = values.reshape(-1, 3) if width == 3 else values
    if at != len(data):
        fail(f"{path}: {len(data) - at} bytes after the attributes")
    return attrs["particleId"].astype(np.int64), attrs["position"], attrs["velocity"]


def frames_of(out, scene):
    names = glob.glob(os.path.join(out, f"{scene}.[0-9][0-9][0-9][0-9].sim"))
    return sorted(int(os.path.basename(p).split(".")[-2]) for p in names)


def read_usd(out, scene, fluid, frames):
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(os.path.join(out, f"{scene}.usd"))
    prim = stage.GetDefaultPrim().GetChild(prim_name(fluid))
    if not prim or not prim.IsA(UsdGeom.Points):
        fail(f"USD: no UsdGeomPoints for {fluid}")
    pts = UsdGeom.Points(prim)
    got = {}
    for n in frames:
        t = Usd.TimeCode(n)
        p = np.array(pts.GetPointsAttr().Get(t) or [], dtype=np.float64).reshape(-1, 3)
        i = np.array(pts.GetIdsAttr().Get(t) or [], dtype=np.int64)
        v = np.array(pts.GetVelocitiesAttr().Get(t) or [], dtype=np.float64).reshape(-1, 3)
        if len(v) == 0 and len(p) > 0:
            fail(f"USD {fluid} at {n}: no velocities")
        got[n] = (i, p, v)
    return got


def read_ply(out, scene, fluid, frames):
    from plyfile import PlyData

    got = {}
    for n in frames:
        d = PlyData.read(os.path.join(out, "ply", f"{fluid}.{n:04d}.ply"))["vertex"].data
        p = np.stack([d["x"], d["y"], d["z"]], axis=1).astype(np.float64)
        v = np.stack([d["vx"], d["vy"], d["vz"]], axis=1).astype(np.float64)
        got[n] = (np.asarray(d["id"], dtype=np.int64), p, v)
    return got


def read_vtk(out, scene, fluid, frames):
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkIOXML import vtkXMLPolyDataReader

    got = {}
    for n in frames:
        r = vtkXMLPolyDataReader()
        r.SetFileName(os.path.join(out, "vtk", f"{fluid}.{n:04d}.vtp"))
        r.Update()
        if r.GetErrorCode() != 0:
            fail(f"VTK {fluid} at {n}: read error {r.GetErrorCode()}")
        poly = r.GetOutput()
        count = poly.GetNumberOfPoints()
        if count == 0:
            got[n] = (np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 3)))
            continue
        p = vtk_to_numpy(poly.GetPoints().GetData()).astype(np.float64)
        i = vtk_to_numpy(poly.GetPointData().GetArray("id")).astype(np.int64)
        v = vtk_to_numpy(poly.GetPointData().GetArray("velocity")).astype(np.float64)
        got[n] = (i, p, v)
    return got


def read_pdcs(out, scene, fluid, frames, fps):
    ticks = 6000.0 / fps
    return {n: read_pdc(os.path.join(out, "pdc", f"{fluid}.{round(n * ticks)}.pdc")) for n in frames}


def violations(a, b, dt):
    """Particles of (ids, positions, velocities) `a` paired with `b`'s of the same id:
    the largest excess over the rule and how many pairs break it."""
    ia, pa, va = a
    ib, pb, vb = b
    common, ka, kb = np.intersect1d(ia, ib, assume_unique=True, return_indices=True)
    if len(common) == 0:
        return 0, 0.0, 0
    return judge(pa[ka], va[ka], pb[kb], vb[kb], dt)


def judge(pa, va, pb, vb, dt):
    step = (va + vb) * 0.5 * dt
    err = np.linalg.norm((pb - pa) - step, axis=1)
    allowed = 0.5 * np.linalg.norm(vb - va, axis=1) * dt + 0.05 * np.linalg.norm(step, axis=1) + 1e-2
    bad = err > allowed
    return len(err), float(np.max(err - allowed)), int(np.count_nonzero(bad))


def main():
    out, scene, fps, fluids = sys.argv[1], sys.argv[2], float(sys.argv[3]), sys.argv[4].split(",")
    dt = 1.0 / fps
    frames = frames_of(out, scene)
    if len(frames) < 3:
        fail(f"{out}: {len(frames)} frames")
    report = {"frames": len(frames)}
    for fluid in fluids:
        per = {
            "usd": read_usd(out, scene, fluid, frames),
            "ply": read_ply(out, scene, fluid, frames),
            "vtk": read_vtk(out, scene, fluid, frames),
            "pdc": read_pdcs(out, scene, fluid, frames, fps),
        }
        # The formats agree: the same ids, positions (f32 in PLY/VTK/USD text) per frame.
        for n in frames:
            i0, p0, v0 = per["pdc"][n]
            for fmt in ("usd", "ply", "vtk"):
                i, p, v = per[fmt][n]
                if not np.array_equal(i, i0):
                    fail(f"{fmt} {fluid} at {n}: ids differ from the .pdc's")
                if len(p) and np.max(np.abs(p - p0)) > 1e-5 * max(1.0, float(np.max(np.abs(p0)))):
                    fail(f"{fmt} {fluid} at {n}: positions differ from the .pdc's")
                if len(v) and np.max(np.abs(v - v0)) > 1e-5 * max(1.0, float(np.max(np.abs(v0)))):
                    fail(f"{fmt} {fluid} at {n}: velocities differ from the .pdc's")
            if len(np.unique(i0)) != len(i0):
                fail(f"{fluid} at {n}: an id twice")
        counts = [len(per["pdc"][n][0]) for n in frames]
        births = deaths = 0
        for fmt, seq in per.items():
            pairs = worst = 0
            index_broke = False
            for a, b in zip(frames, frames[1:]):
                if b != a + 1:
                    continue
                n, excess, bad = violations(seq[a], seq[b], dt)
                pairs += n
                worst = max(worst, excess)
                if bad:
                    fail(f"{fmt} {fluid}: {bad} of {n} particles followed by id from frame {a} to {b} "
                         f"did not move by their velocity (worst by {excess:.3g})")
                ia, ib = seq[a][0], seq[b][0]
                died = np.setdiff1d(ia, ib)
                if fmt == "pdc":
                    births += len(np.setdiff1d(ib, ia))
                    deaths += len(died)
                # Paired by place instead: wrong wherever a particle before the end died.
                m = min(len(ia), len(ib))
                if m and len(died) and died.min() < ia[m - 1]:
                    _, _, wrong = judge(seq[a][1][:m], seq[a][2][:m], seq[b][1][:m], seq[b][2][:m], dt)
                    index_broke |= wrong > 0
            if pairs == 0:
                fail(f"{fmt} {fluid}: no particle is in two consecutive frames")
            if deaths and not index_broke:
                fail(f"{fmt} {fluid}: pairing by place passed too, so the check tells nothing")
            report[f"{fluid}_{fmt}_pairs"] = pairs
            report[f"{fluid}_{fmt}_index_pairing_fails"] = index_broke
        report[f"{fluid}_counts"] = [min(counts), max(counts), counts[-1]]
        report[f"{fluid}_births"] = births
        report[f"{fluid}_deaths"] = deaths
    print(json.dumps(report))


main()
