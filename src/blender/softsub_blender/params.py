"""The scene parameters, read from `params.json` (`softsub params --json`, written
into the zip by `softsub blender-addon`), and the Blender property groups built from
them: one group per scene element, one property per attribute, with the declared
unit, default, range and rule in its tooltip. Nothing here repeats a parameter.

Attributes that come from the Blender scene itself (names, a container's size, a
box's corners, a rigid object's transform and mesh, the camera) are left out of the
groups: the exporter computes them (:data:`DERIVED`).
"""

import json
import os

import bpy

_HERE = os.path.dirname(os.path.abspath(__file__))

with open(os.path.join(_HERE, "params.json"), encoding="utf-8") as _f:
    SPEC = json.load(_f)

#: element name -> its parameters (dicts of `softsub params --json`), in table order.
BY_ELEMENT = {}
for _p in SPEC["params"]:
    BY_ELEMENT.setdefault(_p["element"], []).append(_p)

#: Attributes the exporter takes from the Blender scene, per element.
DERIVED = {
    "Scene": {"Name"},
    "Camera": {"Eye", "VerticalAngle", "HorizontalAngle", "FieldOfView"},
    "Environment": {"Width", "Height", "Depth"},
    "Fluid": {"Name", "NumberOfParticles"},
    "Box": {"Min", "Max"},
    "Object": {
        "Name", "Filename", "Shape", "Radius", "Width", "Height", "Depth",
        "UniformScale", "InitialPosition", "InitialRotation",
    },
}

#: Elements that get a property group.
GROUPED = ["Scene", "Environment", "FluidFluid", "FluidObject", "Pair", "Fluid", "Box", "Object"]

INT_MAX = 2**31 - 1


def param(element, name):
    """The declaration of `element/@name`."""
    for p in BY_ELEMENT.get(element, []):
        if p["name"] == name:
            return p
    raise KeyError(f"{element}/@{name}")


#: Attributes the add-on does not author yet (pouring: emitters, lifespans), per
#: element; left out of the panel and the export, so the scene's defaults hold.
NOT_AUTHORED = {
    "Fluid": {"MaxParticles", "Lifespan", "LifespanSpread", "LifespanSeed"},
}


def own_params(element):
    """The parameters of `element` that its property group holds, in table order."""
    skip = DERIVED.get(element, set()) | NOT_AUTHORED.get(element, set())
    return [p for p in BY_ELEMENT.get(element, []) if p["name"] not in skip]


def parse_text(p, text):
    """The attribute text `text` as the Python value of `p`'s property."""
    t = p["kind"]["type"]
    if t == "float":
        return float(text)
    if t == "integer":
        return int(text.strip())
    if t in ("vec3", "colour"):
        return tuple(float(x) for x in text.split())
    if t == "bool":
        return text.strip() in ("true", "1")
    return text


def default_of(p):
    """The property default of `p`: its declared default, or a neutral value."""
    d = p["default"].get("value")
    t = p["kind"]["type"]
    if d is not None:
        return parse_text(p, d)
    if t == "float":
        lo = p["kind"].get("min", 0.0)
        return 1.0 if p["kind"].get("min_exclusive") or lo > 0 else max(lo, 0.0)
    if t == "integer":
        return int(p["kind"]["min"])
    if t in ("vec3", "colour"):
        return (0.0, 0.0, 0.0)
    if t == "bool":
        return False
    if t == "enum":
        return p["kind"]["words"][0]
    return ""


def tooltip(p):
    k = p["kind"]
    parts = [p["doc"].replace("`", "")]
    parts.append(f"unit {p['unit']}; {k['values']}")
    if p["rule"]:
        parts.append(p["rule"])
    d = p["default"]
    if "value" in d:
        parts.append(f"default {d['value']}")
    elif "depends" in d:
        parts.append(f"default: {d['depends']}")
    return ". ".join(parts)


def make_property(p):
    """The bpy property of one parameter."""
    k = p["kind"]
    t = k["type"]
    kw = {"name": p["name"], "description": tooltip(p), "default": default_of(p)}
    if t == "float":
        if "min" in k:
            kw["min"] = k["min"]
        if "max" in k:
            kw["max"] = k["max"]
        return bpy.props.FloatProperty(precision=4, **kw)
    if t == "integer":
        kw["min"] = int(k["min"])
        kw["max"] = min(int(k["max"]), INT_MAX)
        return bpy.props.IntProperty(**kw)
    if t == "vec3":
        if "min" in k:
            kw["min"], kw["max"] = k["min"], k["max"]
        return bpy.props.FloatVectorProperty(size=3, precision=4, **kw)
    if t == "colour":
        return bpy.props.FloatVectorProperty(size=3, subtype="COLOR", min=0.0, max=1.0, **kw)
    if t == "bool":
        return bpy.props.BoolProperty(**kw)
    if t == "enum":
        kw["items"] = [(w, w, "") for w in k["words"]]
        return bpy.props.EnumProperty(**kw)
    return bpy.props.StringProperty(**kw)


def make_group(element):
    ann = {p["name"]: make_property(p) for p in own_params(element)}
    return type(f"SOFTSUB_PG_{element}", (bpy.types.PropertyGroup,), {"__annotations__": ann})


#: element -> its PropertyGroup class.
GROUPS = {e: make_group(e) for e in GROUPED}


def text_of(p, value):
    """A property value as the attribute's text (see :func:`axes.num`)."""
    from .axes import num, vec

    t = p["kind"]["type"]
    if t == "float":
        return num(value)
    if t == "integer":
        return str(int(value))
    if t in ("vec3", "colour"):
        return vec(value)
    if t == "bool":
        return "true" if value else "false"
    return str(value)


def set_from_attrs(group, element, attrs):
    """Sets the properties of `group` from the scene attributes `attrs` (name -> text);
    attributes left out get their declared defaults."""
    for p in own_params(element):
        text = attrs.get(p["name"])
        value = parse_text(p, text) if text is not None else default_of(p)
        setattr(group, p["name"], value)


def classes():
    return list(GROUPS.values())
