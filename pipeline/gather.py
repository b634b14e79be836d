"""Gather Blender scene data into the plain arrays the core works on.

The ONLY module (with ``lamps.py``, its part for point, spot and sun lamps)
that reads ``bpy`` scene data for the core, in the style of
glTF-Blender-IO's gather functions: an evaluated depsgraph in, numpy arrays
and dataclasses out (``core/light.PolygonLight``, occluder triangles, a
``ReceiverMesh``). Everything is in world space, read from the EVALUATED
depsgraph (modifiers, geometry nodes, instances applied), with per-vertex
data read via ``foreach_get`` (no Python loop per vertex or texel; loops run
per object, instance or light only).

Units match Cycles (see docs/ARCHITECTURE.md): a light's ``radiance`` is
what Cycles' DIFFUSE direct bake (colour off) divides by the form factor F.
 - Area light: L = colour x power x 2^exposure / (pi x A), A the world-space
   area of its shape when "Normalize" is on (Cycles' default), else
   colour x power x 2^exposure / pi. Verified against a Cycles bake in
   tests/test_cycles_units.py.
 - Emissive mesh: L = emission colour x strength, emitted from both sides
   (Cycles' mesh lights are two-sided; the material's emission sampling
   setting only changes how Cycles samples, not what is emitted).

Visibility follows what Cycles renders: objects with ``hide_render`` (or an
instancer with it) are skipped; a viewport depsgraph already leaves out
viewport-hidden objects. Occluders are objects with ``visible_shadow``.
Emissive meshes stay in the occluder set (they cast shadows in Cycles, and
may shadow other lights and their own back faces); the segment trim of
``core/visibility/interface.Visibility`` keeps a light from shadowing the very point
a segment ends on.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from ..core.emission_texture import affine_uv_maps, srgb_to_linear
from ..core.light import PolygonLight
from . import blender_compat, emission_bake, lamps, validation
from .request import DEFAULT_UV_MAP

# Object types Blender can turn into a mesh with ``to_mesh``.
MESH_LIKE = {"MESH", "CURVE", "SURFACE", "FONT", "META"}


# ---------------------------------------------------------------------------
# Small helpers


def _matrix(m) -> np.ndarray:
    return np.array(m, dtype=np.float64).reshape(4, 4)


def _transform_points(mat: np.ndarray, pts: np.ndarray) -> np.ndarray:
    return pts @ mat[:3, :3].T + mat[:3, 3]


def _mesh_arrays(mesh):
    """Vertex positions (V,3), loop-triangle vertex indices (T,3), corner
    indices (T,3) and polygon index (T,) of a mesh, via foreach_get."""
    nv = len(mesh.vertices)
    co = np.empty(nv * 3, dtype=np.float64)
    mesh.vertices.foreach_get("co", co)
    mesh.calc_loop_triangles()
    nt = len(mesh.loop_triangles)
    tv = np.empty(nt * 3, dtype=np.int64)
    tl = np.empty(nt * 3, dtype=np.int64)
    tp = np.empty(nt, dtype=np.int64)
    mesh.loop_triangles.foreach_get("vertices", tv)
    mesh.loop_triangles.foreach_get("loops", tl)
    mesh.loop_triangles.foreach_get("polygon_index", tp)
    return co.reshape(nv, 3), tv.reshape(nt, 3), tl.reshape(nt, 3), tp


def _hidden_from_render(inst) -> bool:
    obj = inst.object
    if obj.hide_render or obj.original.hide_render:
        return True
    # An instancer hidden from render hides what it instances.
    return bool(inst.is_instance and inst.parent is not None and inst.parent.original.hide_render)


def _instances(depsgraph):
    """(evaluated object, world matrix (4,4), display name, instancer name)
    for every render-visible object instance of the depsgraph."""
    seen = {}
    for inst in depsgraph.object_instances:
        if inst.is_instance and not inst.show_self:
            continue
        if _hidden_from_render(inst):
            continue
        obj = inst.object
        name = obj.name
        k = seen.get(name, 0)
        seen[name] = k + 1
        parent = inst.parent.name if (inst.is_instance and inst.parent is not None) else None
        # Instances of the same object get "#k" so light names stay unique.
        yield obj, _matrix(inst.matrix_world), (name if k == 0 else f"{name}#{k}"), parent


def scene_scale(vertices) -> float:
    """Length of the bounding-box diagonal of ``vertices`` (N,3), at least
    1e-6: the yardstick for absolute ray offsets (e.g. 1e-6 x scene_scale)."""
    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    if len(v) == 0:
        return 1.0
    finite = v[np.all(np.isfinite(v), axis=1)]
    if len(finite) == 0:
        return 1.0
    return max(float(np.linalg.norm(finite.max(axis=0) - finite.min(axis=0))), 1e-6)


# ---------------------------------------------------------------------------
# Emission of materials


def _socket_value(sock, warnings, where):
    if sock.is_linked:
        warnings.append(f"{where}: input {sock.name!r} is linked; using its unlinked value")
    v = sock.default_value
    try:
        return np.array(v[:3], dtype=np.float64)
    except TypeError:
        return float(v)


def _shader_emission(node, warnings, where, depth=0) -> np.ndarray:
    """RGB radiance a surface shader node emits (0 where it emits nothing)."""
    zero = np.zeros(3)
    if node is None or depth > 16 or node.mute:
        return zero
    t = node.type
    if t == "EMISSION":
        c = _socket_value(node.inputs["Color"], warnings, where)
        return c * _socket_value(node.inputs["Strength"], warnings, where)
    if t == "BSDF_PRINCIPLED":
        strength = node.inputs["Emission Strength"]
        if not strength.is_linked and strength.default_value == 0.0:
            return zero
        c = _socket_value(node.inputs["Emission Color"], warnings, where)
        return c * _socket_value(strength, warnings, where)
    if t == "ADD_SHADER":
        return sum(
            (_shader_emission(_linked_node(s), warnings, where, depth + 1) for s in node.inputs[:2]), zero
        )
    if t == "MIX_SHADER":
        fac = float(np.clip(_socket_value(node.inputs[0], warnings, where), 0.0, 1.0))
        a = _shader_emission(_linked_node(node.inputs[1]), warnings, where, depth + 1)
        b = _shader_emission(_linked_node(node.inputs[2]), warnings, where, depth + 1)
        return (1.0 - fac) * a + fac * b
    return zero


def _linked_socket(sock):
    """(node, output socket) feeding input ``sock`` through any reroutes, or
    (None, None) when it is unlinked or the link is muted (Cycles then uses
    the input's own value)."""
    if not sock.is_linked:
        return None, None
    link = sock.links[0]
    if link.is_muted:
        return None, None
    while link.from_node.type == "REROUTE":
        inp = link.from_node.inputs[0]
        if not inp.is_linked or inp.links[0].is_muted:
            return None, None
        link = inp.links[0]
    return link.from_node, link.from_socket


def _linked_node(sock):
    return _linked_socket(sock)[0]


def _surface_node(mat):
    tree = blender_compat.material_node_tree(mat)
    if tree is None:
        return None
    outputs = [n for n in tree.nodes if n.type == "OUTPUT_MATERIAL"]
    active = [n for n in outputs if n.is_active_output and n.target in ("ALL", "CYCLES")]
    out = (active or [n for n in outputs if n.target in ("ALL", "CYCLES")] or [None])[0]
    return None if out is None else _linked_node(out.inputs["Surface"])


def _emission_sockets(mat):
    """(shader node, emission colour input, strength input) of the material's
    active surface when it is an unmuted Emission or Principled shader, else None."""
    node = _surface_node(mat)
    if node is None or node.mute:
        return None
    if node.type == "EMISSION":
        return node, node.inputs["Color"], node.inputs["Strength"]
    if node.type == "BSDF_PRINCIPLED":
        return node, node.inputs["Emission Color"], node.inputs["Emission Strength"]
    return None


def emission_colour_attribute(mat):
    """(attribute name, strength) when the material's surface is an Emission
    (or Principled emission) shader whose colour comes straight from a
    Color Attribute node (name "" = the mesh's active render colour
    attribute) and whose strength is a plain number; else None. Cycles
    interpolates such colours linearly over each triangle, so each triangle
    is an exactly affine emitter (``PolygonLight.radiance_gradient``)."""
    sockets = _emission_sockets(mat)
    if sockets is None:
        return None
    _node, colour, strength = sockets
    src = _linked_node(colour)
    if src is None or src.type != "VERTEX_COLOR" or strength.is_linked:
        return None
    return src.layer_name, float(strength.default_value)


# Colour spaces whose byte texels Cycles takes as they are (data, or already linear).
LINEAR_COLOUR_SPACES = ("Non-Color", "Linear Rec.709", "scene_linear")


@dataclass(frozen=True)
class ImageEmission:
    """An Emission (or Principled emission) colour fed by an Image Texture
    node: the node, its UV map (name; "" = the mesh's active render map),
    the strength, and ``problem``: None when Penumbra can integrate it as
    Cycles renders it, else what it cannot follow (the light then uses the
    image's mean colour)."""

    node: object
    uv_map: str
    strength: float
    problem: str | None
    baked: str | None = None  # what Cycles baked (the graph), for a picture from ``emission_bake``


# The sampling of a picture Cycles baked (``emission_bake``): linear texels, read as Linear with EXTEND.
_BAKED_SAMPLING = SimpleNamespace(image=None, extension="EXTEND", interpolation="Linear")


def emission_needs_bake(mat):
    """What the emission of ``mat`` comes from when it is a node graph the
    gatherer does not read (an Emission or Principled emission colour or
    strength linked to anything but a Color Attribute or an Image Texture:
    procedural textures, Mapping, Blackbody, colour mixes, ...), else None.
    Such emission is baked by Cycles (``emission_bake``)."""
    sockets = _emission_sockets(mat)
    if sockets is None:
        return None
    node, colour, strength = sockets
    if node.type == "BSDF_PRINCIPLED" and not strength.is_linked and strength.default_value == 0.0:
        return None
    src, ssrc = _linked_node(colour), _linked_node(strength)
    if src is not None and src.type == "TEX_IMAGE":
        # An Image Texture the image path cannot follow (a Mapping on its
        # Vector, a Box projection, a linked strength, ...): Cycles can.
        info = emission_image_texture(mat)
        return info.problem
    if src is not None and src.type == "VERTEX_COLOR":
        return None
    if src is not None:
        return f"the emission colour comes from a {src.bl_label} node"
    if ssrc is not None:
        return f"the emission strength comes from a {ssrc.bl_label} node"
    return None


def _uv_overlap(mesh, layer) -> str | None:
    """Why a UV map cannot hold a baked picture of the mesh, cheaply
    detected (UVs outside [0, 1], or triangles' UV areas summing to more than
    the unit square, so some overlap), or None."""
    uv = np.empty(len(mesh.loops) * 2, dtype=np.float64)
    mesh.uv_layers[layer].uv.foreach_get("vector", uv)
    uv = uv.reshape(-1, 2)
    if not np.all(np.isfinite(uv)) or uv.min(initial=0.0) < 0.0 or uv.max(initial=0.0) > 1.0:
        return f"UV map {layer!r} reaches outside the unit square"
    mesh.calc_loop_triangles()
    tl = np.empty(len(mesh.loop_triangles) * 3, dtype=np.int64)
    mesh.loop_triangles.foreach_get("loops", tl)
    t = uv[tl.reshape(-1, 3)]
    e1, e2 = t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]
    if 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]).sum() > 1.0 + 1e-6:
        return f"UV map {layer!r} overlaps itself"
    return None


def _bake_unreadable_emission(depsgraph, names, warnings) -> dict:
    """{original object name: (H, W, 3) linear picture, UV map name} of the
    emissive meshes whose emission is a graph the gatherer does not read
    (``emission_needs_bake``), baked by Cycles; meshes that cannot be baked
    (no UV map, overlapping UVs, a failed bake) are left out with a warning and
    keep the mean-colour fallback. The bakes run after the depsgraph's
    instances have been walked (they add and remove data)."""
    todo = {}
    for obj, _mat, name, parent in _instances(depsgraph):
        if names is not None and obj.name not in names and parent not in names:
            continue
        if obj.type not in MESH_LIKE or obj.original.name_full in todo:
            continue
        slots = [s.material for s in obj.material_slots]
        why = [w for w in map(emission_needs_bake, slots) if w is not None]
        readable = [emission_image_texture(m) for m in slots]
        if not why or any(im is not None and im.problem is None for im in readable):
            continue  # nothing to bake, or the light shows an image already (one image per light)
        mesh = obj.to_mesh()
        try:
            layer = _uv_layer_name(mesh, "")
            problem = "the mesh has no UV map" if layer is None else _uv_overlap(mesh, layer)
        finally:
            obj.to_mesh_clear()
        if problem is not None:
            warnings.append(f"light {name!r}: {why[0]}, which Penumbra cannot evaluate, and {problem} to bake it "
                            f"over; uses the emission's unlinked colour")
            continue
        todo[obj.original.name_full] = (obj.original, layer, why[0], name)
    baked = {}
    for key, (orig, layer, why, name) in todo.items():
        try:
            baked[key] = (emission_bake.bake_emission(orig, layer), layer)
        except RuntimeError as exc:
            warnings.append(f"light {name!r}: {why}; Cycles could not bake it ({exc}); "
                            f"uses the emission's unlinked colour")
    return baked


def emission_image_texture(mat):
    """``ImageEmission`` when the material's surface is an Emission or
    Principled shader whose emission colour comes from an Image Texture
    node's Color output; else None (other graphs keep ``material_emission``)."""
    sockets = _emission_sockets(mat)
    if sockets is None:
        return None
    _node, colour, strength = sockets
    src, src_socket = _linked_socket(colour)
    if src is None or src.type != "TEX_IMAGE" or src.mute:
        return None
    problem = None
    if src_socket.name != "Color":
        problem = f"the emission colour comes from the node's {src_socket.name} output"
    elif strength.is_linked:
        problem = "its emission strength is linked (only a plain number is read)"
    elif src.projection != "FLAT":
        problem = f"the Image Texture's projection is {src.projection} (only Flat is read)"
    uv_map = ""
    vec = src.inputs["Vector"]
    vnode, vsock = _linked_socket(vec)
    if vnode is not None and problem is None:  # unlinked or muted: the active render UV map
        if vnode.type == "UVMAP" and not vnode.from_instancer:
            uv_map = vnode.uv_map
        elif not (vnode.type == "TEX_COORD" and vsock.name == "UV"):
            problem = f"the Image Texture's Vector input comes from {vnode.type} (only UV maps are read)"
    return ImageEmission(src, uv_map, float(strength.default_value) if not strength.is_linked else 1.0, problem)


def image_texels(image):
    """``((H, W, 3) RGB texels, srgb)`` of an image as Cycles reads it for
    emission (alpha ignored; row 0 at v = 0), or ``(None, why not)``.
    ``srgb``: byte sRGB texels, still encoded (Cycles decodes them after
    interpolating); byte data and linear colour spaces are read as they
    are, and float images Blender holds in scene linear already."""
    if image is None:
        return None, "the Image Texture node has no image"
    if image.source not in ("FILE", "GENERATED"):
        return None, f"image {image.name!r} is a {image.source.lower()} (only single images are read)"
    w, h = image.size[:]
    n = w * h
    if n == 0:
        where = f" (file {image.filepath!r} not found?)" if image.source == "FILE" else ""
        return None, f"image {image.name!r} has no pixels{where}"
    space = image.colorspace_settings.name
    if not image.is_float and space != "sRGB" and space not in LINEAR_COLOUR_SPACES:
        return None, f"image {image.name!r} is in colour space {space!r} (only sRGB, Non-Color and linear are read)"
    channels = image.channels
    px = np.empty(n * channels, dtype=np.float32)
    image.pixels.foreach_get(px)
    rgb = px.reshape(h, w, channels)[..., :3].astype(np.float64)
    if channels < 3:
        rgb = np.repeat(px.reshape(h, w, channels)[..., :1], 3, axis=2).astype(np.float64)
    if not np.all(np.isfinite(rgb)):
        return None, f"image {image.name!r} has NaN or infinite pixels"
    return (np.maximum(rgb, 0.0), not image.is_float and space == "sRGB"), None


def _texels_mean(texels):
    """The mean linear colour of ``image_texels``' texels."""
    rgb, srgb = texels
    return (srgb_to_linear(rgb) if srgb else rgb).mean(axis=(0, 1))


def _uv_layer_name(mesh, name):
    """The UV map ``name`` ("" = active render) of ``mesh``, or None."""
    if name:
        return name if name in mesh.uv_layers else None
    for layer in mesh.uv_layers:
        if layer.active_render:
            return layer.name
    return None


def _slot_images(obj, name, warnings, baked=None):
    """Per material slot: ``(ImageEmission, pixels)`` for a slot whose
    emission image Penumbra integrates, the uniform RGB it falls back to
    (reported in ``warnings``), or None (no emission image). ``baked``:
    ``(picture, UV map)`` Cycles baked of the object's emission, shown by
    the slots whose graph the gatherer does not read."""
    out, chosen = [], None
    for slot in obj.material_slots:
        info = emission_image_texture(slot.material)
        why = emission_needs_bake(slot.material) if baked is not None else None
        if why is not None:
            info = ImageEmission(_BAKED_SAMPLING, baked[1], 1.0, None, baked=why)
            chosen = ("baked",)
            out.append((info, (baked[0], False)))
            continue
        if info is None:
            out.append(None)
            continue
        where = f"light {name!r}, material {slot.material.name!r}"
        pixels, why = image_texels(info.node.image)
        if pixels is None:
            fallback = material_emission(slot.material, [])
            warnings.append(f"{where}: {why}; uses the Emission node's own colour {np.round(fallback, 3).tolist()} "
                            f"(Cycles renders a missing image magenta)")
            out.append(fallback)
            continue
        mean = _texels_mean(pixels) * info.strength
        key = (info.node.image.name_full, info.node.extension, info.node.interpolation, info.uv_map, info.strength)
        if info.problem is None and chosen not in (None, key):
            info = ImageEmission(info.node, info.uv_map, info.strength,
                                 "the light already shows another image (one image per light)")
        if info.problem is not None:
            warnings.append(f"{where}: {info.problem}; uses the image's mean colour {np.round(mean, 3).tolist()}")
            out.append(mean)
            continue
        chosen = key
        out.append((info, pixels))
    return out


def _corner_colours(mesh, name):
    """(L, 3) linear RGB of colour attribute ``name`` ("" = active render) per loop, or None."""
    attrs = mesh.color_attributes
    attr = attrs.get(name) if name else (attrs[attrs.render_color_index] if len(attrs) and
                                         attrs.render_color_index >= 0 else None)
    if attr is None:
        return None
    vals = np.empty(len(attr.data) * 4, dtype=np.float64)
    attr.data.foreach_get("color", vals)
    vals = vals.reshape(-1, 4)[:, :3]
    if attr.domain == "CORNER":
        return vals
    if attr.domain == "POINT":
        lv = np.empty(len(mesh.loops), dtype=np.int64)
        mesh.loops.foreach_get("vertex_index", lv)
        return vals[lv]
    return None


def _triangle_gradients(p, c):
    """Gradients (T, 3, 3) and centroid values (T, 3) of the affine fields
    taking values c (T, 3 corners, 3 channels) at triangle corners p (T, 3, 3)."""
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    n = np.cross(e1, e2)
    m = np.stack([e1, e2, n], axis=2)  # columns
    dc = np.stack([c[:, 1] - c[:, 0], c[:, 2] - c[:, 0], np.zeros_like(c[:, 0])], axis=2)  # (T, ch, 3)
    return dc @ np.linalg.inv(m), c.mean(axis=1)


def material_emission(mat, warnings=None) -> np.ndarray:
    """RGB emitted radiance of a material's surface (Cycles' active output):
    Emission colour x strength, Principled emission colour x strength, through
    Add/Mix shaders with unlinked factors. Zero for None or non-emissive."""
    warnings = [] if warnings is None else warnings
    tree = blender_compat.material_node_tree(mat)
    if tree is None:
        return np.zeros(3)
    outputs = [n for n in tree.nodes if n.type == "OUTPUT_MATERIAL"]
    active = [n for n in outputs if n.is_active_output and n.target in ("ALL", "CYCLES")]
    out = (active or [n for n in outputs if n.target in ("ALL", "CYCLES")] or [None])[0]
    if out is None:
        return np.zeros(3)
    return np.maximum(_shader_emission(_linked_node(out.inputs["Surface"]), warnings, f"material {mat.name!r}"), 0.0)


# ---------------------------------------------------------------------------
# Lights


def _area_light(obj, mat, name, disk_sides, warnings):
    light = obj.data
    a = float(light.size)
    b = float(light.size_y) if light.shape in ("RECTANGLE", "ELLIPSE") else a
    if light.shape in ("SQUARE", "RECTANGLE"):
        # Clockwise seen from +Z, so the Newell normal is local -Z (the
        # emitting side) and the polygon is CCW seen from below.
        local = np.array([[-a, -b], [-a, b], [a, b], [a, -b]]) * 0.5
        shape_area = a * b
    else:
        n = int(disk_sides)
        ang = -2.0 * math.pi * np.arange(n) / n
        # Scale the inscribed n-gon so its area equals the ellipse's: same
        # power, and Cycles' normalisation by the ellipse area is matched.
        s = math.sqrt(math.pi / (0.5 * n * math.sin(2.0 * math.pi / n)))
        local = 0.5 * s * np.stack([a * np.cos(ang), b * np.sin(ang)], axis=1)
        shape_area = math.pi * a * b / 4.0
    local3 = np.concatenate([local, np.zeros((len(local), 1))], axis=1)
    verts = _transform_points(mat, local3)
    # World area: the shape's area scaled by the transformed local X/Y axes.
    ax, ay = mat[:3, 0], mat[:3, 1]
    area = shape_area * float(np.linalg.norm(np.cross(ax, ay)))
    if not (area > 0.0 and math.isfinite(area)):
        warnings.append(f"light {name!r}: zero area (size {a:g} x {b:g} with its scale); skipped")
        return None
    colour = blender_compat.light_colour(light)
    power = float(light.energy) * blender_compat.light_power_scale(light)
    radiance = colour * power / math.pi
    if blender_compat.light_normalized(light):
        radiance = radiance / area
    if not np.any(radiance > 0.0):
        warnings.append(f"light {name!r}: zero emission (power or colour is 0); skipped")
        return None
    spread = min(float(light.spread), math.pi)
    if not spread > 0.0:
        warnings.append(f"light {name!r}: spread 0 (a parallel beam) is not modelled; skipped")
        return None
    return PolygonLight(name, verts, (np.arange(len(verts)),), radiance, one_sided=True, spread=spread)


def _planar_convex(co, loop_vert, start, count):
    """Per polygon: True where it is planar and convex (so it can be one
    PolygonLight face as is); vectorised over all polygons."""
    p = co[loop_vert]  # (L,3) corner positions
    idx = np.arange(len(loop_vert))
    poly = np.repeat(np.arange(len(start)), count)
    nxt = np.where(idx + 1 < start[poly] + count[poly], idx + 1, start[poly])
    n = np.add.reduceat(np.cross(p, p[nxt]), start, axis=0)  # Newell
    nlen = np.linalg.norm(n, axis=1)
    ok = nlen > 0.0
    n = n / np.maximum(nlen, 1e-300)[:, None]
    centre = np.add.reduceat(p, start, axis=0) / count[:, None]
    ext = np.maximum.reduceat(np.linalg.norm(p - centre[poly], axis=1), start)
    dev = np.maximum.reduceat(np.abs(np.einsum("ij,ij->i", p - centre[poly], n[poly])), start)
    ok &= dev <= 1e-6 * np.maximum(ext, 1e-300)
    e1 = p[nxt] - p
    turn = np.einsum("ij,ij->i", np.cross(e1, e1[nxt]), n[poly])
    ok &= np.minimum.reduceat(turn, start) >= -1e-12 * np.maximum(ext, 1e-300) ** 2
    # One revolution in all: a self-intersecting (star) polygon turns the
    # same way at every corner but twice around; PolygonLight refuses it.
    winding = np.add.reduceat(np.arctan2(turn, np.einsum("ij,ij->i", e1, e1[nxt])), start)
    ok &= np.abs(winding - 2.0 * np.pi) <= 1e-6
    return ok


def _mesh_light(obj, mat, name, warnings, baked=None):
    """One PolygonLight of the emissive faces of an evaluated mesh object, or
    None if it emits nothing. ``baked``: see ``_slot_images``."""
    slot_attr = [emission_colour_attribute(s.material) for s in obj.material_slots]
    slot_img = _slot_images(obj, name, warnings, baked)
    slot_emission = []
    for s, a, im in zip(obj.material_slots, slot_attr, slot_img):
        if isinstance(im, tuple):
            slot_emission.append(np.full(3, max(im[0].strength, 0.0)))
        elif im is not None:
            slot_emission.append(np.maximum(im, 0.0))
        else:
            slot_emission.append(material_emission(s.material, warnings) if a is None else np.full(3, a[1]))
    image = next((im for im in slot_img if isinstance(im, tuple)), None)
    memo = {material_key(s.material): e for s, e in zip(obj.material_slots, slot_emission)}
    if light_kind(obj, memo) != "emissive":
        if any(has_emitter(s.material) for s in obj.material_slots):
            warnings.append(f"light {name!r}: emissive material with zero strength; skipped")
        return None
    mesh = obj.to_mesh()
    try:
        co, tri_v, _tri_l, tri_p = _mesh_arrays(mesh)
        npoly = len(mesh.polygons)  # (_tri_l: loop triangles' corners, for colour attributes)
        start = np.empty(npoly, dtype=np.int64)
        count = np.empty(npoly, dtype=np.int64)
        mat_idx = np.empty(npoly, dtype=np.int64)
        mesh.polygons.foreach_get("loop_start", start)
        mesh.polygons.foreach_get("loop_total", count)
        mesh.polygons.foreach_get("material_index", mat_idx)
        loop_vert = np.empty(len(mesh.loops), dtype=np.int64)
        mesh.loops.foreach_get("vertex_index", loop_vert)
        corner = {a[0]: _corner_colours(mesh, a[0]) for a in slot_attr if a is not None}
        corner_uv = None
        if image is not None:
            layer = _uv_layer_name(mesh, image[0].uv_map)
            if layer is not None:
                corner_uv = np.empty(len(mesh.loops) * 2, dtype=np.float64)
                mesh.uv_layers[layer].uv.foreach_get("vector", corner_uv)
                corner_uv = corner_uv.reshape(-1, 2)
    finally:
        obj.to_mesh_clear()
    for a, c in corner.items():
        if c is None:
            warnings.append(f"light {name!r}: colour attribute {a or '(active)'!r} not found; using white")
    if image is not None and corner_uv is None:
        info, pixels = image
        mean = _texels_mean(pixels) * info.strength
        what = f"UV map {info.uv_map!r}" if info.uv_map else "UV map"
        shown = "the baked emission" if info.baked else f"image {info.node.image.name!r}"
        warnings.append(f"light {name!r}: the mesh has no {what} for {shown}; "
                        f"uses the image's mean colour {np.round(mean, 3).tolist()}")
        slot_emission = [mean if isinstance(im, tuple) else e for im, e in zip(slot_img, slot_emission)]
        image = None
    if npoly == 0:
        return None
    table = np.array(slot_emission)
    emission = table[np.clip(mat_idx, 0, len(table) - 1)]
    emits = np.any(emission > 0.0, axis=1)
    co_w = _transform_points(mat, co)
    good = _planar_convex(co_w, loop_vert, start, count)
    # Faces whose colour comes from a colour attribute: their loop triangles,
    # each an affine emitter (the cubature path).
    slot_of = np.clip(mat_idx, 0, len(table) - 1)
    varying = np.array([slot_attr[k] is not None and corner.get(slot_attr[k][0]) is not None for k in slot_of],
                       dtype=bool) & emits
    good &= ~varying
    # Faces showing the emission image: their loop triangles (Cycles
    # interpolates UVs linearly over each), each with its affine UV map.
    pictured = np.array([isinstance(slot_img[k], tuple) for k in slot_of], dtype=bool) & emits
    pictured = pictured if image is not None else np.zeros_like(emits)
    varying &= ~pictured
    good &= ~pictured
    faces, rad = [], []
    # Planar convex polygons stay whole; others are split into their triangles.
    for i in np.flatnonzero(emits & good):
        faces.append(loop_vert[start[i] : start[i] + count[i]])
        rad.append(emission[i])
    bad = emits & ~good & ~varying & ~pictured
    if np.any(bad):
        sel = bad[tri_p]
        faces.extend(tri_v[sel])
        rad.extend(emission[tri_p[sel]])
    n_flat = len(faces)
    grads = []
    if np.any(varying):
        sel = np.flatnonzero(varying[tri_p])
        cols = np.stack([corner[slot_attr[slot_of[tri_p[t]]][0]][_tri_l[t]] for t in sel])  # (T, 3, 3)
        strength = np.array([slot_attr[slot_of[tri_p[t]]][1] for t in sel])
        g, mean = _triangle_gradients(co_w[tri_v[sel]], np.maximum(cols, 0.0) * strength[:, None, None])
        faces.extend(tri_v[sel])
        rad.extend(mean)
        grads = list(g)
        warnings.append(f"light {name!r}: emission varies over its faces (colour attribute); "
                        f"integrated by cubature over the visible domain")
    n_grad = len(faces)
    uv_maps = None
    if image is not None and np.any(pictured):
        info, pixels = image
        sel = np.flatnonzero(pictured[tri_p])
        uv_maps = affine_uv_maps(co_w[tri_v[sel]], corner_uv[_tri_l[sel]])
        faces.extend(tri_v[sel])
        rad.extend(np.broadcast_to(_texels_mean(pixels) * info.strength, (sel.size, 3)))
        img = info.node.image
        if info.baked:
            h, w = pixels[0].shape[:2]
            warnings.append(f"light {name!r}: {info.baked}, which Penumbra cannot evaluate: emission baked by "
                            f"Cycles to a {w} x {h} linear image over UV map {info.uv_map!r}; integrated by "
                            f"cubature over the visible domain")
        else:
            warnings.append(f"light {name!r}: emission from image {img.name!r} ({img.size[0]} x {img.size[1]}, "
                            f"{img.colorspace_settings.name}, {info.node.interpolation}, {info.node.extension}); "
                            f"integrated by cubature over the visible domain"
                            + (" (Cubic read as Linear)" if info.node.interpolation in ("Cubic", "Smart") else ""))
    # Drop zero-area faces (PolygonLight rejects them) and report them.
    p = [co_w[f] for f in faces]
    areas = np.array([np.linalg.norm(np.cross(q, np.roll(q, -1, axis=0)).sum(axis=0)) * 0.5 for q in p])
    scale = scene_scale(co_w)
    keep = areas > 1e-12 * scale * scale
    if not np.all(keep):
        warnings.append(f"light {name!r}: {int((~keep).sum())} emissive face(s) of zero area ignored")
    grad = np.concatenate([np.zeros((n_flat, 3, 3)), np.array(grads).reshape(-1, 3, 3),
                           np.zeros((len(faces) - n_grad, 3, 3))])[keep]
    if uv_maps is not None:
        uv_maps = np.concatenate([np.full((n_grad, 2, 4), np.nan), uv_maps])[keep]
        # Non-finite UVs: the face shows the image's mean (its uniform radiance).
        uv_maps[~np.all(np.isfinite(uv_maps), axis=(1, 2))] = np.nan
    faces = [f for f, k in zip(faces, keep) if k]
    rad = [r for r, k in zip(rad, keep) if k]
    if not faces:
        warnings.append(f"light {name!r}: emissive faces have zero area; skipped")
        return None
    used, inverse = np.unique(np.concatenate(faces), return_inverse=True)
    splits = np.cumsum([len(f) for f in faces])[:-1]
    # Faces share (compacted) vertex indices, as the core expects.
    faces = tuple(np.split(inverse, splits))
    extra = {}
    if uv_maps is not None:
        info, pixels = image
        extra = dict(emission_image=pixels[0], emission_srgb=pixels[1], emission_strength=max(info.strength, 0.0),
                     emission_uv=uv_maps, emission_extension=info.node.extension,
                     emission_interpolation=info.node.interpolation)
    return PolygonLight(name, co_w[used], faces, np.array(rad), one_sided=False,
                        radiance_gradient=grad if np.any(grad) else None, **extra)


def has_emitter(mat) -> bool:
    """True when the material has an emitting node at all (even of zero
    strength): the difference between "not a light" and "a light that
    emits nothing"."""
    tree = blender_compat.material_node_tree(mat)
    if tree is None:
        return False
    for n in tree.nodes:
        if n.type == "EMISSION":
            return True
        strength = n.inputs["Emission Strength"] if n.type == "BSDF_PRINCIPLED" else None
        if strength is not None and (strength.is_linked or strength.default_value != 0.0):
            return True
    return False


def _world_corners(depsgraph) -> np.ndarray:
    """World bounding-box corners (M, 3) of every render-visible mesh-like
    instance: every occluder and receiver lies inside their box."""
    corners = [_transform_points(mat, np.array(obj.bound_box, dtype=np.float64))
               for obj, mat, _n, _p in _instances(depsgraph) if obj.type in MESH_LIKE]
    return np.concatenate(corners) if corners else np.zeros((0, 3))


def material_key(mat):
    """The key of a material in a ``light_kind`` memo."""
    return mat.name_full if mat is not None else None


def light_kind(obj, memo=None) -> str | None:
    """What Penumbra bakes as a light, decided in this one place (the bake,
    the panel's light list and the pre-bake checks ask it): "area" for an
    Area light, "point" / "spot" / "sun" for those lamps (``lamps.py``),
    "emissive" for a mesh-like object with a material that emits
    (``material_emission`` > 0), None for anything else. ``memo``
    ({material_key: RGB emission}) spares re-reading shared materials."""
    if obj is None:
        return None
    if obj.type == "LIGHT":
        if obj.data is None:
            return None
        if obj.data.type in lamps.LAMP_TYPES:
            return obj.data.type.lower()
        return "area" if obj.data.type == "AREA" else None
    if obj.type not in MESH_LIKE or not obj.material_slots:
        return None
    memo = {} if memo is None else memo
    for slot in obj.material_slots:
        key = material_key(slot.material)
        if key not in memo:
            memo[key] = material_emission(slot.material)
        if np.any(memo[key] > 0.0):
            return "emissive"
    return None


def gather_lights(depsgraph, include=None, disk_sides: int = 16, warnings=None, emission_baked=None) -> list:
    """Every light Penumbra can bake, as ``PolygonLight`` in world space.

    POINT, SPOT and SUN lamps become the core's soft lights
    (``lamps.lamp_light``: per-point polygons, hard shadows at radius 0).
    Blender AREA lights become one one-sided polygon (square/rectangle: a
    quad; disk/ellipse: a ``disk_sides``-gon of the ellipse's area) facing
    local -Z. Mesh-like objects whose materials emit become one two-sided
    light whose faces are their emissive polygons (non-planar or concave
    polygons are split into triangles). ``include``: optional object names
    to restrict to (an instance matches by its own or its instancer's name).
    Skipped lights and approximations are reported by appending a line to
    ``warnings`` (a list) when given; the names of lights whose emission
    Cycles baked (``emission_bake``) are added to ``emission_baked`` (a set)
    when given.
    """
    if not (isinstance(disk_sides, int) and disk_sides >= 3):
        raise ValueError(f"disk_sides must be an integer >= 3, got {disk_sides!r}")
    warnings = [] if warnings is None else warnings
    names = None if include is None else set(include)
    lights = []
    baked = _bake_unreadable_emission(depsgraph, names, warnings)
    bounds = None  # the scene's box, for suns' far ends (computed once, when a sun needs it)
    for obj, mat, name, parent in _instances(depsgraph):
        if names is not None and obj.name not in names and parent not in names:
            continue
        if obj.type == "LIGHT":
            kind = light_kind(obj)
            if kind in ("point", "spot", "sun"):
                if bounds is None:
                    bounds = lamps.scene_bounds(_world_corners(depsgraph))
                pl = lamps.lamp_light(obj, mat, name, bounds, warnings)
            elif kind != "area":
                warnings.append(f"light {name!r}: {obj.data.type.lower()} lights are not supported; ignored")
                continue
            else:
                pl = _area_light(obj, mat, name, disk_sides, warnings)
        elif obj.type in MESH_LIKE:
            picture = baked.get(obj.original.name_full)
            pl = _mesh_light(obj, mat, name, warnings, picture)
            if pl is not None and picture is not None and emission_baked is not None:
                emission_baked.add(pl.name)
        else:
            continue
        if pl is not None:
            lights.append(pl)
    return lights


# ---------------------------------------------------------------------------
# Occluders


def gather_occluders(depsgraph, exclude=()):
    """World-space triangles of everything that casts shadows.

    Every render-visible mesh-like object instance of the evaluated
    depsgraph with ``visible_shadow`` on (modifiers, geometry-node and
    collection instances, world transforms applied). ``exclude``: object
    names to leave out (matched against the object and its instancer).
    Returns ``(vertices (V,3) float64, triangles (T,3) int64)``.
    """
    exclude = set(exclude)
    cache = {}  # evaluated geometry shared by several instances
    verts, tris, offset = [], [], 0
    for obj, mat, _name, parent in _instances(depsgraph):
        if obj.type not in MESH_LIKE or obj.name in exclude or parent in exclude:
            continue
        if not getattr(obj, "visible_shadow", True):
            continue
        key = obj.data.as_pointer() if (obj.data is not None and obj.type == "MESH") else None
        if key is not None and key in cache:
            co, tri = cache[key]
        else:
            try:
                mesh = obj.to_mesh()
            except RuntimeError:
                continue
            try:
                co, tri, _l, _p = _mesh_arrays(mesh)
            finally:
                obj.to_mesh_clear()
            if key is not None:
                cache[key] = (co, tri)
        if len(tri) == 0:
            continue
        verts.append(_transform_points(mat, co))
        tris.append(tri + offset)
        offset += len(co)
    if not verts:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    return np.concatenate(verts), np.concatenate(tris)


# ---------------------------------------------------------------------------
# Receivers


@dataclass(frozen=True)
class ReceiverMesh:
    """The triangles of one lightmap receiver, in world space.

    ``uv`` (T,3,2) in the UV map ``uv_map``; ``positions`` (T,3,3) and unit
    corner ``normals`` (T,3,3) world space; ``polygon_index`` (T,) and
    ``material_index`` (T,) of the Blender polygon each triangle came from.
    """

    name: str
    uv_map: str
    uv: np.ndarray
    positions: np.ndarray
    normals: np.ndarray
    polygon_index: np.ndarray
    material_index: np.ndarray

    @property
    def n_triangles(self) -> int:
        return len(self.uv)


def default_uv_map(mesh) -> str | None:
    """"Lightmap" if the mesh has it, else its active render UV map, else
    its first, else None."""
    layers = mesh.uv_layers
    if len(layers) == 0:
        return None
    if DEFAULT_UV_MAP in layers:
        return DEFAULT_UV_MAP
    for layer in layers:
        if layer.active_render:
            return layer.name
    return layers[0].name


def gather_receiver(depsgraph, obj, uv_map=None, drop_degenerate: bool = False) -> ReceiverMesh:
    """The evaluated, world-space triangles of the lightmap receiver ``obj``.

    ``uv_map``: the UV map to bake into (default: see ``default_uv_map``).
    Raises ValueError if ``obj`` is not a mesh, has no (or not that) UV map,
    or has zero-area or non-finite triangles; ``drop_degenerate=True`` drops
    zero-area triangles instead (non-finite data always raises).
    """
    if obj is None or getattr(obj, "type", None) != "MESH":
        kind = getattr(obj, "type", type(obj).__name__)
        name = getattr(obj, "name", repr(obj))
        raise ValueError(f"receiver {name!r} is not a mesh (it is {kind}); lightmaps need a mesh with a UV map")
    obj_eval = obj.evaluated_get(depsgraph)
    mat = _matrix(obj_eval.matrix_world)
    mesh = obj_eval.to_mesh()
    try:
        name = obj.name
        if len(mesh.uv_layers) == 0:
            raise ValueError(f"receiver {name!r} has no UV map; "
                             f"add one (ideally named {DEFAULT_UV_MAP!r}) and unwrap it")
        if uv_map is None:
            uv_map = default_uv_map(mesh)
        elif uv_map not in mesh.uv_layers:
            have = ", ".join(repr(u.name) for u in mesh.uv_layers)
            raise ValueError(f"receiver {name!r} has no UV map {uv_map!r} (it has {have})")
        co, tri_v, tri_l, tri_p = _mesh_arrays(mesh)
        if len(tri_v) == 0:
            raise ValueError(f"receiver {name!r} has no faces")
        nl = len(mesh.loops)
        uv = np.empty(nl * 2, dtype=np.float64)
        mesh.uv_layers[uv_map].uv.foreach_get("vector", uv)
        cn = np.empty(nl * 3, dtype=np.float64)
        mesh.corner_normals.foreach_get("vector", cn)
        mat_idx = np.empty(len(mesh.polygons), dtype=np.int64)
        mesh.polygons.foreach_get("material_index", mat_idx)
    finally:
        obj_eval.to_mesh_clear()
    uv = uv.reshape(nl, 2)[tri_l]
    pos = _transform_points(mat, co)[tri_v]
    # Normals transform by the inverse transpose of the linear part.
    nmat = np.linalg.inv(mat[:3, :3]).T
    nrm = cn.reshape(nl, 3)[tri_l] @ nmat.T
    nrm /= np.maximum(np.linalg.norm(nrm, axis=-1, keepdims=True), 1e-300)
    problems, degenerate = validation.triangle_problems(name, pos, uv, scene_scale(pos), nrm)
    if problems and not (drop_degenerate and np.any(degenerate)):
        raise ValueError(problems[0][1])
    if np.any(degenerate):
        keep = ~degenerate
        uv, pos, nrm, tri_p = uv[keep], pos[keep], nrm[keep], tri_p[keep]
    return ReceiverMesh(name, uv_map, uv, pos, nrm, tri_p, mat_idx[tri_p])
