"""Driven by tests/integration/blender.rs in headless bpy: install the add-on from the zip that
`softsub blender-addon` wrote, import a pouring run (a count that rises from none and falls to
none again, particles dying out of id order) through its PLY sequences and then through
Blender's own USD importer, and follow each particle by its `id` attribute from frame to frame
(through USD only where Blender's importer reads `ids`: 4.5's does not, and the add-on then
gives the pouring fluid no `id` rather than indices that are not ids).

Usage: python pour.py ZIP RUN_DIR FLUID FPS

For every pair of consecutive frames, each id in both must have moved (in world space) by the
mean of its two velocities times the frame time, within half the change of its velocity times
the frame time plus 5 % of the step plus 0.01, and the ids must be those of the run's PLY
frame; pairing by place in the arrays instead must break that rule where a particle died.
Prints `ok: ...` lines; any failed check raises (non-zero exit).
"""

import os
import sys

import bpy
import numpy as np

zip_path, run_dir = (os.path.abspath(a) for a in sys.argv[1:3])
fluid, fps = sys.argv[3], float(sys.argv[4])
dt = 1.0 / fps


def ok(msg):
    print("ok:", msg, flush=True)


bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.preferences.addon_install(filepath=zip_path, overwrite=True)
bpy.ops.preferences.addon_enable(module="softsub_blender")
import softsub_blender  # noqa: E402  (installed just above)

scene = bpy.context.scene


def state(obj):
    """The fluid's (ids, world positions, world velocities) at the current frame."""
    ev = obj if obj.type == "MESH" else obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    attrs = ev.data.attributes
    if "position" not in attrs or len(attrs["position"].data) == 0:
        return np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 3))
    n = len(attrs["position"].data)
    pos = np.empty(3 * n, dtype=np.float32)
    attrs["position"].data.foreach_get("vector", pos)
    vel = np.empty(3 * n, dtype=np.float32)
    attrs["velocity"].data.foreach_get("vector", vel)
    ids = np.empty(n, dtype=np.int32)
    attrs["id"].data.foreach_get("value", ids)
    m = np.array(ev.matrix_world, dtype=np.float64)
    pos = pos.reshape(-1, 3).astype(np.float64) @ m[:3, :3].T + m[:3, 3]
    vel = vel.reshape(-1, 3).astype(np.float64) @ m[:3, :3].T
    return ids.astype(np.int64), pos, vel


def judge(pa, va, pb, vb):
    step = (va + vb) * 0.5 * dt
    err = np.linalg.norm((pb - pa) - step, axis=1)
    allowed = 0.5 * np.linalg.norm(vb - va, axis=1) * dt + 0.05 * np.linalg.norm(step, axis=1) + 1e-2
    return int(np.count_nonzero(err > allowed)), float(np.max(err - allowed)) if len(err) else 0.0


def follow(label, frames):
    obj = bpy.data.objects[fluid]
    seq = {}
    for f in frames:
        scene.frame_set(f)
        seq[f] = state(obj)
        ply = softsub_blender.importer.read_ply(os.path.join(run_dir, "ply", f"{fluid}.{f:04d}.ply"))
        want = np.asarray(ply["id"], dtype=np.int64)
        assert np.array_equal(seq[f][0], want), (label, f, seq[f][0][:6], want[:6])
    pairs = deaths = 0
    index_broke = False
    for a, b in zip(frames, frames[1:]):
        (ia, pa, va), (ib, pb, vb) = seq[a], seq[b]
        common, ka, kb = np.intersect1d(ia, ib, assume_unique=True, return_indices=True)
        if len(common):
            bad, worst = judge(pa[ka], va[ka], pb[kb], vb[kb])
            assert bad == 0, (label, a, b, bad, len(common), worst)
            pairs += len(common)
        died = np.setdiff1d(ia, ib)
        deaths += len(died)
        m = min(len(ia), len(ib))
        if m and len(died) and died.min() < ia[m - 1]:
            index_broke |= judge(pa[:m], va[:m], pb[:m], vb[:m])[0] > 0
    assert pairs > 0, label
    assert deaths == 0 or index_broke, (label, "pairing by place passed too")
    counts = [len(seq[f][0]) for f in frames]
    return pairs, deaths, counts


def clear():
    for o in list(bpy.data.objects):
        bpy.data.objects.remove(o)
    for m in list(bpy.data.meshes):
        bpy.data.meshes.remove(m)
    for c in list(bpy.data.collections):
        bpy.data.collections.remove(c)


assert bpy.ops.softsub.import_run(directory=run_dir) == {"FINISHED"}
frames = list(range(scene.frame_start, scene.frame_end + 1))
pairs, deaths, counts = follow("PLY", frames)
assert counts[0] == 0 and counts[-1] == 0 and max(counts) > 0, counts
ok(f"imported (PLY sequences): {fluid}'s ids follow its particles over frames {frames[0]}..{frames[-1]} "
   f"({pairs} pairs, {deaths} deaths, at most {max(counts)} particles)")

clear()
assert bpy.ops.softsub.import_run(directory=run_dir, source="USD") == {"FINISHED"}
peak = frames[int(np.argmax(counts))]
scene.frame_set(peak)
obj = bpy.data.objects[fluid]
got = obj.evaluated_get(bpy.context.evaluated_depsgraph_get()).data.attributes
assert "position" in got and len(got["position"].data) == max(counts), (peak, list(got.keys()))
if "id" in got:
    pairs, deaths, counts = follow("USD", frames)
    ok(f"imported (USD stage): {fluid}'s ids follow its particles over frames {frames[0]}..{frames[-1]} "
       f"({pairs} pairs, {deaths} deaths)")
else:
    # Blender 4.5's USD importer does not read UsdGeomPoints `ids` (later readers do); the
    # add-on then gives a pouring fluid no `id` rather than its indices, which are not ids.
    ok(f"imported (USD stage): {fluid} has its {max(counts)} points at frame {peak} and no `id` "
       f"attribute (Blender {bpy.app.version_string}'s importer reads no `ids`; indices are not ids)")
