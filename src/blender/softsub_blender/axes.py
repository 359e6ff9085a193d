"""Axes and numbers shared by the exporter and the importer.

softsub scenes are Y-up, right-handed; Blender is Z-up, right-handed. A point
(x, y, z) in Blender is (x, z, -y) in the scene, and a scene point (x, y, z) is
(x, -z, y) in Blender (what Blender's own OBJ exporter does with forward -Z, up Y).
The change of axes is a proper rotation (determinant 1), so rotations and
quaternions map by conjugation and a quaternion's axis maps like a point.

Numbers are written as the shortest decimal that reads back as the same 32-bit
float (Blender's properties and mesh coordinates are 32-bit), so a value that
goes through Blender and back is written with the same text.
"""

import math
import struct

from mathutils import Matrix, Quaternion, Vector

#: Blender coordinates to scene coordinates.
B2S = Matrix(((1.0, 0.0, 0.0), (0.0, 0.0, 1.0), (0.0, -1.0, 0.0)))
#: Scene coordinates to Blender coordinates.
S2B = B2S.transposed()


def to_scene(v):
    """A Blender point or vector in scene axes (a tuple of 3 floats)."""
    return (v[0], v[2], -v[1])


def to_blender(v):
    """A scene point or vector in Blender axes (a tuple of 3 floats)."""
    return (v[0], -v[2], v[1])


def rotation_to_scene(m3):
    """A Blender rotation matrix (3x3) in scene axes."""
    return B2S @ m3 @ S2B


def quaternion_to_blender(xyzw):
    """A scene quaternion written `x y z w` (the .sim's Rotation) as a Blender Quaternion."""
    x, y, z, w = xyzw
    bx, by, bz = to_blender((x, y, z))
    return Quaternion((w, bx, by, bz))


def euler_degrees_to_blender(deg):
    """A scene InitialRotation (degrees, X then Y then Z) as a Blender rotation matrix."""
    from mathutils import Euler

    m = Euler(tuple(math.radians(a) for a in deg), "XYZ").to_matrix()
    return S2B @ m @ B2S


def f32(x):
    """`x` rounded to the nearest 32-bit float (as a Python float)."""
    try:
        return struct.unpack("<f", struct.pack("<f", float(x)))[0]
    except OverflowError:
        return float(x)


def num(x):
    """The shortest text that reads back as the same 32-bit float as `x`."""
    x = f32(x)
    if x == 0.0:
        return "0"
    if x == int(x) and abs(x) < 1e9:
        return str(int(x))
    for digits in range(1, 10):
        text = f"{x:.{digits}g}"
        if f32(float(text)) == x:
            break
    return text.replace("e+", "e")


def vec(values):
    """Three numbers as a scene vector's text."""
    return " ".join(num(c) for c in values)


def world_matrix_parts(matrix_world):
    """(translation, rotation 3x3, scale vector) of a Blender world matrix."""
    loc, rot, scale = matrix_world.decompose()
    return Vector(loc), rot.to_matrix(), Vector(scale)
