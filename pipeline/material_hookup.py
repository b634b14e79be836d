"""Wire baked lightmaps into the receivers' materials.

Per material, nodes named ``Penumbra …`` (inside a frame "Penumbra Lightmap
Nodes", so they are easy to find and delete): a UV Map node reading the
``Lightmap`` map, two Attribute nodes (Object mode) reading the object's
atlas scale and offset (``atlas.SCALE_ATTRIBUTE`` / ``OFFSET_ATTRIBUTE``),
a Mapping node (``uv * scale + offset``), an Image Texture with the tiled
image of every page (one UDIM tile per page or receiver, ``atlas.py``), and
ONE node group, "Penumbra Lightmap (<mode>)", that combines the map into
the lighting:

- shadow: the Base Color is multiplied by the shadow factor;
- shadowmask: by the mean of the channels of the lights baked (the unused
  channels hold 1), one channel per light as engines read it;
- irradiance: light is added: emission = base colour × E / π, the
  radiance a Lambertian surface of that albedo reflects under irradiance E
  (Penumbra's irradiance is in Cycles' units, docs/ARCHITECTURE.md).

The switch: the group's "Enable" input (1 on, 0 off, the same for every
material using the group when set inside it, or per material on the node);
muting the group node (M) also turns it off, as its Base Color passes
through. Objects without the stored scale read 0 for it, and the group
leaves them unchanged, so a material shared with an object that was not
baked still renders as before.

An object without material slots gets a new material (Principled BSDF)
rather than an error. The operator that calls this must have
``bl_options = {'REGISTER', 'UNDO'}`` so Ctrl+Z restores the materials.
"""
from __future__ import annotations

import math

from . import atlas, blender_compat
from .lightmap_uvs import LIGHTMAP_UV_NAME

NODE_PREFIX = "Penumbra "
FRAME_NAME = "Penumbra Lightmap Nodes"
GROUP_NODE_NAME = "Penumbra Lightmap"
IMAGE_NODE_NAME = "Penumbra Lightmap Image"
MODES = ("shadow", "irradiance", "shadowmask")


class HookupError(Exception):
    """A material that cannot be hooked up, with a one-line message."""


def group_name(mode: str) -> str:
    return f"Penumbra Lightmap ({mode})"


def _interface_socket(tree, name, in_out, socket_type, default=None):
    sock = tree.interface.new_socket(name=name, in_out=in_out, socket_type=socket_type)
    if default is not None:
        sock.default_value = default
    return sock


def lightmap_group(mode: str):
    """The node group for ``mode``, made once per file."""
    import bpy

    if mode not in MODES:
        raise HookupError(f"unknown lightmap mode {mode!r}; choose one of {', '.join(MODES)}")
    name = group_name(mode)
    tree = bpy.data.node_groups.get(name)
    if tree is not None:
        return tree
    tree = bpy.data.node_groups.new(name, "ShaderNodeTree")
    _interface_socket(tree, "Base Color", "INPUT", "NodeSocketColor", (0.8, 0.8, 0.8, 1.0))
    _interface_socket(tree, "Lightmap", "INPUT", "NodeSocketColor", (1.0, 1.0, 1.0, 1.0))
    _interface_socket(tree, "Lightmap Alpha", "INPUT", "NodeSocketFloat", 1.0)
    _interface_socket(tree, "Scale", "INPUT", "NodeSocketVector", (0.0, 0.0, 0.0))
    enable = _interface_socket(tree, "Enable", "INPUT", "NodeSocketFloat", 1.0)
    enable.min_value, enable.max_value = 0.0, 1.0
    lights = _interface_socket(tree, "Lights", "INPUT", "NodeSocketFloat", 1.0)
    lights.min_value, lights.max_value = 1.0, 4.0
    _interface_socket(tree, "Base Color", "OUTPUT", "NodeSocketColor")
    _interface_socket(tree, "Emission", "OUTPUT", "NodeSocketColor")
    n, l = tree.nodes, tree.links
    gin = n.new("NodeGroupInput")
    gout = n.new("NodeGroupOutput")
    gin.location, gout.location = (-900, 0), (700, 0)

    def math_node(op, a, b, loc):
        m = n.new("ShaderNodeMath")
        m.operation = op
        m.location = loc
        for sock, v in zip(m.inputs[:2], (a, b)):
            if isinstance(v, (int, float)):
                sock.default_value = float(v)
            else:
                l.new(v, sock)
        return m.outputs[0]

    # on = Enable × (the object has a lightmap: the stored scale's z is 1).
    sep = n.new("ShaderNodeSeparateXYZ")
    sep.location = (-700, -250)
    l.new(gin.outputs["Scale"], sep.inputs[0])
    on = math_node("MULTIPLY", gin.outputs["Enable"], sep.outputs["Z"], (-500, -250))
    on = math_node("MINIMUM", math_node("MAXIMUM", on, 0.0, (-350, -250)), 1.0, (-200, -250))

    col = n.new("ShaderNodeSeparateColor")
    col.location = (-700, 150)
    l.new(gin.outputs["Lightmap"], col.inputs[0])
    if mode == "irradiance":
        factor = None
    elif mode == "shadow":
        factor = col.outputs[0]  # the grey factor (R = G = B)
    else:
        # Mean of the used channels; the unused ones hold 1: (R+G+B+A - (4 - n)) / n.
        s = math_node("ADD", col.outputs[0], col.outputs[1], (-500, 250))
        s = math_node("ADD", s, col.outputs[2], (-350, 250))
        s = math_node("ADD", s, gin.outputs["Lightmap Alpha"], (-200, 250))
        s = math_node("ADD", s, math_node("SUBTRACT", gin.outputs["Lights"], 4.0, (-350, 400)), (-50, 250))
        factor = math_node("DIVIDE", s, gin.outputs["Lights"], (100, 250))

    mix = n.new("ShaderNodeMix")
    mix.data_type = "RGBA"
    mix.blend_type = "MULTIPLY"
    mix.location = (400, 100)
    l.new(on, mix.inputs["Factor"])
    l.new(gin.outputs["Base Color"], mix.inputs[6])  # A
    if factor is None:
        mix.inputs[7].default_value = (1.0, 1.0, 1.0, 1.0)
    else:
        l.new(factor, mix.inputs[7])  # B: a float into a colour socket is grey
    l.new(mix.outputs[2], gout.inputs["Base Color"])

    if mode == "irradiance":
        # emission = on × base × E / π
        em = n.new("ShaderNodeMix")
        em.data_type = "RGBA"
        em.blend_type = "MULTIPLY"
        em.location = (200, -100)
        em.inputs["Factor"].default_value = 1.0
        l.new(gin.outputs["Base Color"], em.inputs[6])
        l.new(gin.outputs["Lightmap"], em.inputs[7])
        sc = n.new("ShaderNodeVectorMath")
        sc.operation = "SCALE"
        sc.location = (400, -150)
        l.new(em.outputs[2], sc.inputs[0])
        l.new(math_node("DIVIDE", on, math.pi, (200, -300)), sc.inputs["Scale"])
        l.new(sc.outputs[0], gout.inputs["Emission"])
    else:
        # Nothing to add: the output is black, kept so every mode has the same sockets.
        pass
    return tree


def _active_output(tree):
    outs = [nd for nd in tree.nodes if nd.type == "OUTPUT_MATERIAL"]
    active = [nd for nd in outs if nd.is_active_output]
    return (active or outs or [None])[0]


def _shading_node(tree):
    """The BSDF whose base colour the lightmap multiplies: the Principled or
    Diffuse BSDF feeding the active output (through Mix/Add shaders, the
    first found), else None."""
    out = _active_output(tree)
    if out is None or not out.inputs["Surface"].is_linked:
        return None
    todo, seen = [out.inputs["Surface"].links[0].from_node], set()
    while todo:
        nd = todo.pop(0)
        if nd.name in seen:
            continue
        seen.add(nd.name)
        if nd.type in ("BSDF_PRINCIPLED", "BSDF_DIFFUSE"):
            return nd
        for s in nd.inputs:
            if s.is_linked and s.type == "SHADER":
                todo.append(s.links[0].from_node)
    return None


def new_material(name: str):
    import bpy

    mat = bpy.data.materials.new(name)
    blender_compat.ensure_material_nodes(mat)
    return mat


def ensure_material(obj):
    """The object's materials; one is created (and assigned) when it has no
    slot or only empty slots. Returns (materials, created material or None)."""
    mats = [s.material for s in obj.material_slots if s.material is not None]
    if mats:
        return mats, None
    mat = new_material(f"{obj.name} Lightmapped")
    if len(obj.material_slots) == 0:
        obj.data.materials.append(mat)
    else:
        for s in obj.material_slots:
            s.material = mat
    return [mat], mat


def _remove_hookup(tree) -> None:
    """Take out a previous hookup, relinking what it was inserted between."""
    grp = tree.nodes.get(GROUP_NODE_NAME)
    if grp is not None:
        src = grp.inputs["Base Color"]
        upstream = src.links[0].from_socket if src.is_linked else None
        value = tuple(src.default_value)
        for link in list(grp.outputs["Base Color"].links):
            to = link.to_socket
            tree.links.remove(link)
            if upstream is not None:
                tree.links.new(upstream, to)
            else:
                to.default_value = value
        for link in list(grp.outputs["Emission"].links):
            # Linked only where the material did not emit: it goes back to no emission.
            strength = link.to_node.inputs.get("Emission Strength")
            tree.links.remove(link)
            if strength is not None and not strength.is_linked:
                strength.default_value = 0.0
    for nd in [nd for nd in tree.nodes if nd.name.startswith(NODE_PREFIX) or nd.name == FRAME_NAME]:
        tree.nodes.remove(nd)


def hook_material(mat, image, mode: str, lights: int = 1, warnings=None) -> bool:
    """Insert (or refresh) the lightmap nodes in ``mat``; True when done,
    False with a warning when it has no Principled or Diffuse BSDF."""
    import bpy  # noqa: F401

    warnings = [] if warnings is None else warnings
    tree = blender_compat.ensure_material_nodes(mat)
    _remove_hookup(tree)
    bsdf = _shading_node(tree)
    if bsdf is None:
        warnings.append(f"material {mat.name!r}: no Principled or Diffuse BSDF feeds its output; lightmap not wired in")
        return False
    n, l = tree.nodes, tree.links
    x, y = bsdf.location.x - 1300, bsdf.location.y
    frame = n.new("NodeFrame")
    frame.name = frame.label = FRAME_NAME

    def node(kind, name, dx, dy):
        nd = n.new(kind)
        nd.name = nd.label = name
        nd.location = (x + dx, y + dy)
        nd.parent = frame
        return nd

    uvn = node("ShaderNodeUVMap", "Penumbra Lightmap UV", 0, -300)
    uvn.uv_map = LIGHTMAP_UV_NAME
    scale = node("ShaderNodeAttribute", "Penumbra Lightmap Scale", 0, -450)
    scale.attribute_type, scale.attribute_name = "OBJECT", atlas.SCALE_ATTRIBUTE
    offset = node("ShaderNodeAttribute", "Penumbra Lightmap Offset", 0, -650)
    offset.attribute_type, offset.attribute_name = "OBJECT", atlas.OFFSET_ATTRIBUTE
    mapping = node("ShaderNodeMapping", "Penumbra Lightmap Mapping", 250, -350)
    mapping.vector_type = "POINT"
    l.new(uvn.outputs["UV"], mapping.inputs["Vector"])
    l.new(scale.outputs["Vector"], mapping.inputs["Scale"])
    l.new(offset.outputs["Vector"], mapping.inputs["Location"])
    tex = node("ShaderNodeTexImage", IMAGE_NODE_NAME, 500, -300)
    tex.image = image
    tex.interpolation = "Linear"
    tex.extension = "EXTEND"
    l.new(mapping.outputs["Vector"], tex.inputs["Vector"])
    grp = node("ShaderNodeGroup", GROUP_NODE_NAME, 850, -100)
    grp.node_tree = lightmap_group(mode)
    grp.inputs["Lights"].default_value = float(max(1, min(4, lights)))
    l.new(tex.outputs["Color"], grp.inputs["Lightmap"])
    l.new(tex.outputs["Alpha"], grp.inputs["Lightmap Alpha"])
    l.new(scale.outputs["Vector"], grp.inputs["Scale"])

    base = bsdf.inputs["Base Color"] if bsdf.type == "BSDF_PRINCIPLED" else bsdf.inputs["Color"]
    if base.is_linked:
        l.new(base.links[0].from_socket, grp.inputs["Base Color"])
    else:
        grp.inputs["Base Color"].default_value = tuple(base.default_value)
    l.new(grp.outputs["Base Color"], base)
    if mode == "irradiance":
        if bsdf.type != "BSDF_PRINCIPLED":
            warnings.append(f"material {mat.name!r}: a Diffuse BSDF has no emission; irradiance not added")
        else:
            em, strength = bsdf.inputs["Emission Color"], bsdf.inputs["Emission Strength"]
            if em.is_linked or (strength.is_linked or strength.default_value > 0.0) and any(em.default_value[:3]):
                warnings.append(f"material {mat.name!r} already emits; irradiance not added to its emission")
            else:
                l.new(grp.outputs["Emission"], em)
                strength.default_value = 1.0
    return True


def lightmap_image(paths_by_tile: dict, name: str):
    """A tiled (UDIM) Image datablock reading the bake's files, one tile per
    page or receiver: ``paths_by_tile`` {tile number: file path}, the files
    named ``<stem>.<tile>.<ext>`` in one folder."""
    import os
    import re

    import bpy

    if not paths_by_tile:
        raise HookupError("no lightmap files to wire in")
    first = paths_by_tile[min(paths_by_tile)]
    pattern = re.sub(r"\.(\d{4})\.(\w+)$", r".<UDIM>.\2", first)
    if pattern == first:
        raise HookupError(f"lightmap file {first!r} is not named <stem>.<tile>.<ext>")
    old = bpy.data.images.get(name)
    if old is not None:
        bpy.data.images.remove(old)
    img = bpy.data.images.load(first, check_existing=False)
    img.name = name
    img.source = "TILED"
    img.filepath = pattern
    for tile in sorted(paths_by_tile):
        if img.tiles.get(tile) is None:
            img.tiles.new(tile)
    img.reload()
    img.colorspace_settings.name = "Non-Color"
    missing = [p for p in paths_by_tile.values() if not os.path.exists(p)]
    if missing:
        raise HookupError(f"lightmap file {missing[0]!r} is missing")
    return img


def hook_up(objects, image_of, mode: str, lights: int = 1) -> dict:
    """Wire each object's lightmap, ``image_of(obj)`` (an Image), into its
    materials (each object must carry its stored scale and offset,
    ``atlas.store`` / ``store_whole``). A material shared by objects whose
    lightmaps are different images is copied for each image after the
    first (named "<material> <image>") and the copy assigned in the
    objects' slots (linked to the object, so a shared mesh keeps its
    material for other objects). Returns {"materials": [names],
    "created": [names], "copied": [names], "warnings": [...]}."""
    warnings, created, copied = [], [], []
    for obj in objects:
        if obj.get(atlas.SCALE_ATTRIBUTE) is None:
            raise HookupError(f"object {obj.name!r} has no lightmap placement; bake it first")
    image_for_material = {}  # material name -> image it was hooked up with
    done = []
    for obj in objects:
        image = image_of(obj)
        mats, new = ensure_material(obj)
        if new is not None:
            created.append(new.name)
        for slot_index, slot in enumerate(obj.material_slots):
            mat = slot.material
            if mat is None:
                continue
            have = image_for_material.get(mat.name)
            if have is None:
                if hook_material(mat, image, mode, lights, warnings):
                    done.append(mat.name)
                image_for_material[mat.name] = image
            elif have != image:
                name = f"{mat.name} {image.name}"
                copy = bpy_materials().get(name)
                if copy is None:
                    copy = mat.copy()
                    copy.name = name
                    hook_material(copy, image, mode, lights, warnings)
                    copied.append(copy.name)
                    image_for_material[copy.name] = image
                slot.link = "OBJECT"
                obj.material_slots[slot_index].material = copy
    return {"materials": done, "created": created, "copied": copied, "warnings": warnings}


def bpy_materials():
    import bpy

    return bpy.data.materials
