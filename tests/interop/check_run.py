"""Reads a softsub run's USD, PLY and VTK outputs back with the libraries artists' and
engineers' applications use (usd-core's pxr, plyfile, vtk) and compares them with the
run's .sim frames and .pdc caches. Used by tests/integration/interop.rs.

usage: check_run.py DIR FPS [--frames A,B,...] [--expect-start N] [--expect-end N]
                            [--velocities pdc|none|unchecked] [--formats usd,ply,vtk]
                            [--surfaces]

--surfaces: every fluid must also have a UsdGeomMesh <Fluid>_surface whose points,
normals and triangles at each frame are those of surface/<Fluid>.<frame>.obj in DIR.

DIR is the run's output folder (the .sim files, pdc/, ply/, vtk/, usd/, <Scene>.usd).
Frames checked: --frames, else every .sim frame in DIR. Exits 1 with a message on the
first mismatch; prints one JSON line of what it checked otherwise.
"""

import argparse
import glob
import json
import math
import os
import struct
import sys
import xml.etree.ElementTree as ET

import numpy as np


def fail(msg):
    print("MISMATCH: " + msg, file=sys.stderr)
    sys.exit(1)


def floats(text):
    return [float(x) for x in text.split()]


def read_sim(path):
    root = ET.parse(path).getroot()
    frame = {
        "number": int(root.get("Number")),
        "time": float(root.get("Time")),
        "objects": [],
        "fluids": [],
    }
    for child in root:
        if child.tag == "Object":
            frame["objects"].append(
                {
                    "name": child.get("Name"),
                    "scale": float(child.get("UniformScale")),
                    "position": floats(child.get("Position")),
                    "rotation": floats(child.get("Rotation")),  # x y z w
                }
            )
        elif child.tag == "Fluid":
            p = floats(child.find("Particles").text or "")
            pos = np.array(p, dtype=np.float64).reshape(-1, 3)
            if len(pos) != int(child.get("ParticleNumber")):
                fail(f"{path}: ParticleNumber does not match")
            # A pouring run (emitters, sinks, lifespans) lists each particle's id.
            ids_el = child.find("Ids")
            ids = None
            if ids_el is not None:
                ids = np.array([int(x) for x in (ids_el.text or "").split()], dtype=np.int64)
                if len(ids) != len(pos):
                    fail(f"{path}: <Ids> count does not match")
            frame["fluids"].append({"name": child.get("Name"), "positions": pos, "ids": ids})
    return frame


def read_pdc(path):
    with open(path, "rb") as f:
        data = f.read()
    if data[:4] != b"PDC ":
        fail(f"{path}: not a PDC file")
    count, nattr = struct.unpack(">ii", data[20:28])
    at = 28
    attrs = {}
    for _ in range(nattr):
        (length,) = struct.unpack(">i", data[at : at + 4])
        at += 4
        name = data[at : at + length].decode()
        at += length
        (kind,) = struct.unpack(">i", data[at : at + 4])
        at += 4
        if kind == 5:
            values = np.frombuffer(data, dtype=">f8", count=3 * count, offset=at).reshape(-1, 3)
            at += 24 * count
        elif kind == 3:
            values = np.frombuffer(data, dtype=">f8", count=count, offset=at)
            at += 8 * count
        else:
            fail(f"{path}: unexpected attribute type {kind}")
        attrs[name] = values
    return attrs


def read_obj(path):
    """The v, vn and f lines of a softsub surface OBJ (f a//a b//b c//c, 1-based)."""
    v, vn, f = [], [], []
    with open(path) as fh:
        for line in fh:
            parts = line.split()
            if not parts:
                continue
            if parts[0] == "v":
                v.append([float(x) for x in parts[1:4]])
            elif parts[0] == "vn":
                vn.append([float(x) for x in parts[1:4]])
            elif parts[0] == "f":
                f.append([int(x.split("/")[0]) - 1 for x in parts[1:]])
    return np.array(v).reshape(-1, 3), np.array(vn).reshape(-1, 3), f


def close(a, b, what, rel=1e-6):
    """Positions within f32 printing precision: the same float32 after a round trip."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.shape != b.shape:
        fail(f"{what}: shape {a.shape} != {b.shape}")
    tol = rel * np.maximum(1.0, np.abs(b))
    bad = np.abs(a - b) > tol
    if bad.any():
        i = np.argwhere(bad)[0]
        fail(f"{what}: {a[tuple(i)]} != {b[tuple(i)]} at {tuple(i)}")


def prim_name(name):
    """softsub::output::usd::prim_name: a USD identifier."""
    out = "".join(c if (c.isascii() and c.isalnum()) or c == "_" else "_" for c in name)
    if not out or out[0].isdigit():
        out = "_" + out
    return out


def rotate(q, v):
    """Rotates v by the unit quaternion q = (x, y, z, w)."""
    x, y, z, w = q
    u = np.array([x, y, z])
    v = np.asarray(v, dtype=np.float64)
    return v + 2.0 * np.cross(u, np.cross(u, v) + w * v)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("dir")
    ap.add_argument("fps", type=float)
    ap.add_argument("--frames")
    ap.add_argument("--expect-start", type=int)
    ap.add_argument("--expect-end", type=int)
    ap.add_argument(
        "--velocities",
        choices=["pdc", "none", "unchecked"],
        default="pdc",
        help="pdc: compare with the .pdc caches; none: there must be none; unchecked: not compared",
    )
    ap.add_argument("--sim-dir", help="where the .sim/.pdc are (default: DIR)")
    ap.add_argument("--formats", default="usd,ply,vtk")
    ap.add_argument("--surfaces", action="store_true")
    args = ap.parse_args()
    formats = set(args.formats.split(","))
    out = args.dir
    sim_dir = args.sim_dir or out

    sims = sorted(glob.glob(os.path.join(sim_dir, "*.sim")))
    if not sims:
        fail(f"no .sim in {sim_dir}")
    frames = {}
    for p in sims:
        f = read_sim(p)
        frames[f["number"]] = f
    scene = os.path.basename(sims[0]).rsplit(".", 2)[0]
    wanted = sorted(frames) if not args.frames else [int(x) for x in args.frames.split(",")]
    for n in wanted:
        if n not in frames:
            fail(f"frame {n} has no .sim in {sim_dir}")

    # particleId: the index in the scene (fluids in order, each in file order).
    first_ids = {}
    k = 0
    for fl in frames[wanted[0]]["fluids"]:
        first_ids[fl["name"]] = k
        k += len(fl["positions"])

    def want_ids(fl):
        if fl.get("ids") is not None:
            return fl["ids"]
        return np.arange(first_ids[fl["name"]], first_ids[fl["name"]] + len(fl["positions"]))

    def velocities(n, fluid):
        if args.velocities != "pdc":
            return None
        tick = int(math.floor(n * 6000.0 / args.fps + 0.5))
        path = os.path.join(sim_dir, "pdc", f"{fluid}.{tick}.pdc")
        attrs = read_pdc(path)
        ids = attrs["particleId"]
        fl = next(f for f in frames[n]["fluids"] if f["name"] == fluid)
        if not np.array_equal(ids, want_ids(fl)):
            fail(f"{path}: particleId")
        return attrs["velocity"].astype(np.float32)

    report = {"frames": wanted, "scene": scene}

    if "usd" in formats:
        from pxr import Gf, Usd, UsdGeom

        stage_path = os.path.join(out, scene + ".usd")
        stage = Usd.Stage.Open(stage_path)
        if stage is None:
            fail(f"{stage_path}: USD cannot open it")
        if UsdGeom.GetStageUpAxis(stage) != "Y":
            fail("upAxis")
        if UsdGeom.GetStageMetersPerUnit(stage) != 1.0:
            fail("metersPerUnit")
        if stage.GetTimeCodesPerSecond() != args.fps or stage.GetFramesPerSecond() != args.fps:
            fail("timeCodesPerSecond/framesPerSecond")
        report["usd_start"] = stage.GetStartTimeCode()
        report["usd_end"] = stage.GetEndTimeCode()
        if args.expect_start is not None and stage.GetStartTimeCode() != args.expect_start:
            fail(f"startTimeCode {stage.GetStartTimeCode()} != {args.expect_start}")
        if args.expect_end is not None and stage.GetEndTimeCode() != args.expect_end:
            fail(f"endTimeCode {stage.GetEndTimeCode()} != {args.expect_end}")
        root = stage.GetDefaultPrim()
        if not root:
            fail("no defaultPrim")
        base = root.GetPath()
        children = {p.GetName(): p for p in root.GetChildren()}
        xf_cache = None
        for n in wanted:
            f = frames[n]
            t = Usd.TimeCode(n)
            for fl in f["fluids"]:
                name = prim_name(fl["name"])
                prim = children.get(name)
                if prim is None or not prim.IsA(UsdGeom.Points):
                    fail(f"no UsdGeomPoints {base}/{name}")
                pts = UsdGeom.Points(prim)
                close(np.array(pts.GetPointsAttr().Get(t)), fl["positions"], f"USD {name} points at {n}")
                ids = np.array(pts.GetIdsAttr().Get(t))
                want = want_ids(fl)
                if not np.array_equal(ids, want):
                    fail(f"USD {name} ids at {n}")
                v = velocities(n, fl["name"])
                got_v = pts.GetVelocitiesAttr().Get(t)
                if v is not None:
                    # A fluid with no particles yet (a pour's first frames) may leave
                    # its empty velocities unauthored.
                    if got_v is None and len(v) > 0:
                        fail(f"USD {name} has no velocities at {n}")
                    if got_v is None:
                        got_v = np.zeros((0, 3))
                    close(np.array(got_v), v, f"USD {name} velocities at {n}")
                if args.velocities == "none" and got_v is not None:
                    fail(f"USD {name} has velocities at {n}, expected none")
                widths = pts.GetWidthsAttr().Get(t)
                if widths is None or len(widths) != len(fl["positions"]):
                    fail(f"USD {name} widths")
                colour = UsdGeom.PrimvarsAPI(prim).GetPrimvar("displayColor")
                if not colour or colour.Get(t) is None:
                    fail(f"USD {name} displayColor")
            if args.surfaces:
                for fl in f["fluids"]:
                    name = prim_name(fl["name"] + "_surface")
                    prim = children.get(name)
                    if prim is None or not prim.IsA(UsdGeom.Mesh):
                        fail(f"no UsdGeomMesh {base}/{name}")
                    mesh = UsdGeom.Mesh(prim)
                    obj = os.path.join(out, "surface", f"{fl['name']}.{n:04d}.obj")
                    v, vn, tris = read_obj(obj)
                    if not tris or any(len(t) != 3 for t in tris):
                        fail(f"{obj}: not a non-empty triangle mesh")
                    close(np.array(mesh.GetPointsAttr().Get(t)), v, f"USD {name} points at {n}")
                    got_n = mesh.GetNormalsAttr().Get(t)
                    if got_n is None:
                        fail(f"USD {name} has no normals at {n}")
                    # The OBJ's normals have 4 decimals.
                    if np.max(np.abs(np.array(got_n) - vn)) > 1e-4:
                        fail(f"USD {name} normals at {n} differ from {obj}")
                    counts = np.array(mesh.GetFaceVertexCountsAttr().Get(t))
                    if len(counts) != len(tris) or np.any(counts != 3):
                        fail(f"USD {name} faceVertexCounts at {n}: {len(counts)} faces, {len(tris)} in {obj}")
                    idx = np.array(mesh.GetFaceVertexIndicesAttr().Get(t))
                    if not np.array_equal(idx, np.array(tris).reshape(-1)):
                        fail(f"USD {name} faceVertexIndices at {n} differ from {obj}")
                    ext = mesh.GetExtentAttr().Get(t)
                    if ext is None or np.any(np.array(ext[0]) > v.min(axis=0) + 1e-6) or np.any(np.array(ext[1]) < v.max(axis=0) - 1e-6):
                        fail(f"USD {name} extent at {n} does not hold its points")
                    report["usd_surface_triangles"] = report.get("usd_surface_triangles", 0) + len(tris)
            xf_cache = UsdGeom.XformCache(t)
            for ob in f["objects"]:
                name = prim_name(ob["name"])
                prim = children.get(name)
                if prim is None:
                    fail(f"no prim {base}/{name}")
                m = xf_cache.GetLocalToWorldTransform(prim)
                probe = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.3, -0.7, 2.0]]
                for p in probe:
                    got = m.Transform(Gf.Vec3d(*p))
                    want = np.array(ob["position"]) + rotate(ob["rotation"], ob["scale"] * np.array(p))
                    if np.max(np.abs(np.array(got) - want)) > 1e-6:
                        fail(f"USD {name} world transform at {n}: {p} -> {got}, want {want}")
                if prim.IsA(UsdGeom.Mesh) and not UsdGeom.Mesh(prim).GetPointsAttr().Get(t):
                    fail(f"USD {name}: mesh without points")
                if prim.IsA(UsdGeom.Mesh):
                    # The object's Colour, one constant value (4 decimals: float32).
                    colour = UsdGeom.PrimvarsAPI(prim).GetPrimvar("displayColor")
                    value = colour.Get(t) if colour else None
                    if value is None or len(value) != 1 or colour.GetInterpolation() != "constant":
                        fail(f"USD {name}: no constant displayColor at {n}")
                    report.setdefault("usd_object_colours", {})[ob["name"]] = [round(c, 4) for c in value[0]]
        report["usd_prims"] = sorted(children)

    if "ply" in formats:
        from plyfile import PlyData

        for n in wanted:
            for fl in frames[n]["fluids"]:
                path = os.path.join(out, "ply", f"{fl['name']}.{n:04d}.ply")
                ply = PlyData.read(path)
                if ply.text or ply.byte_order != "<":
                    fail(f"{path}: not binary_little_endian")
                vert = ply["vertex"]
                types = {p.name: p.val_dtype for p in vert.properties}
                with_v = args.velocities == "pdc" or (args.velocities == "unchecked" and "vx" in types)
                expect = ["x", "y", "z"] + (["vx", "vy", "vz"] if with_v else []) + ["id"]
                if [p.name for p in vert.properties] != expect:
                    fail(f"{path}: properties {list(types)}")
                if any(types[c] not in ("f4", "<f4", "float32") for c in expect[:-1]) or types["id"] not in ("i4", "<i4", "int32"):
                    fail(f"{path}: property types {types}")
                d = vert.data
                close(np.stack([d["x"], d["y"], d["z"]], axis=1), fl["positions"], f"{path} positions")
                want = want_ids(fl)
                if not np.array_equal(d["id"], want):
                    fail(f"{path}: ids")
                v = velocities(n, fl["name"])
                if v is not None:
                    close(np.stack([d["vx"], d["vy"], d["vz"]], axis=1), v, f"{path} velocities")

    if "vtk" in formats:
        # The XML readers alone (no rendering modules, so no libGL needed).
        from vtkmodules.util.numpy_support import vtk_to_numpy
        from vtkmodules.vtkIOXML import vtkXMLPolyDataReader

        pvd_path = os.path.join(out, "vtk", scene + ".pvd")
        pvd = ET.parse(pvd_path).getroot()
        if pvd.get("type") != "Collection":
            fail(f"{pvd_path}: not a Collection")
        listed = {}
        for ds in pvd.iter("DataSet"):
            listed.setdefault(float(ds.get("timestep")), []).append(ds.get("file"))
        report["pvd_timesteps"] = len(listed)
        for n in wanted:
            f = frames[n]
            files = None
            for ts, fs in listed.items():
                if abs(ts - f["time"]) <= 1e-9 * max(1.0, abs(ts)):
                    files = fs
            if files is None:
                fail(f"{pvd_path}: no timestep {f['time']} (frame {n})")
            want_files = [f"{fl['name']}.{n:04d}.vtp" for fl in f["fluids"]]
            if files != want_files:
                fail(f"{pvd_path}: timestep {f['time']} lists {files}, want {want_files}")
            for fl in f["fluids"]:
                path = os.path.join(out, "vtk", f"{fl['name']}.{n:04d}.vtp")
                r = vtkXMLPolyDataReader()
                r.SetFileName(path)
                r.Update()
                if r.GetErrorCode() != 0:
                    fail(f"{path}: VTK read error {r.GetErrorCode()}")
                poly = r.GetOutput()
                if poly.GetNumberOfVerts() != len(fl["positions"]):
                    fail(f"{path}: {poly.GetNumberOfVerts()} vertex cells")
                close(vtk_to_numpy(poly.GetPoints().GetData()), fl["positions"], f"{path} points")
                ids = poly.GetPointData().GetArray("id")
                want = want_ids(fl)
                if ids is None or not np.array_equal(vtk_to_numpy(ids), want):
                    fail(f"{path}: ids")
                v = velocities(n, fl["name"])
                if args.velocities == "none" and poly.GetPointData().GetArray("velocity") is not None:
                    fail(f"{path}: has velocities, expected none")
                if v is not None:
                    arr = poly.GetPointData().GetArray("velocity")
                    if arr is None or arr.GetNumberOfComponents() != 3:
                        fail(f"{path}: no 3-component velocity")
                    close(vtk_to_numpy(arr), v, f"{path} velocities")

    print(json.dumps(report))


if __name__ == "__main__":
    main()
