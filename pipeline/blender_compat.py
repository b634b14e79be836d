"""Every difference between the Blender versions Penumbra supports (4.2 LTS
to 5.3), in one place. The rest of the code calls these helpers instead of
testing for attributes itself.

Checked against the bpy wheels 4.2.0, 4.3.0, 4.4.0, 4.5.17, 5.0.1, 5.2.4 and 5.3.1:

- Materials: in 4.x a new material has no node tree until
  ``use_nodes = True``, and Cycles ignores the tree while ``use_nodes`` is
  off; from 5.0 every material has its tree and ``use_nodes`` is deprecated
  (always on, to be removed in 6.0).
- Lights: ``exposure`` (power x 2^exposure), ``normalize`` (off: power not
  divided by the area) and ``use_temperature``/``temperature`` (blackbody
  colour) arrived in 4.5 (4.2 to 4.4 lack them); such a light is exposure 0,
  normalised, and coloured by ``color`` alone.
- Compositor: 5.0 replaced the scene's embedded ``node_tree`` (made by
  ``scene.use_nodes = True``, output through a Composite node) with a node
  group assigned to ``scene.compositing_node_group`` (output through its
  Group Output); the multiply node is ``ShaderNodeMix`` there,
  ``CompositorNodeMixRGB`` in 4.x. 5.3 keeps that node group in the scene's
  active compositor effect (``scene.compositor_effects``) and deprecates
  ``compositing_node_group`` (to be removed in 6.0).
- Images: Blender's Python has the OpenImageIO module from 5.0 only
  (``outputs.image_writer`` picks the built-in encoders before that).

Decisions are by the running Blender's version (``bpy.app.version``) where a
release changed the API, so a missing attribute is never silently guessed.
"""
from __future__ import annotations

import numpy as np

# First versions with each feature.
NODE_TREE_ALWAYS = (5, 0, 0)       # materials always have their node tree
COMPOSITOR_NODE_GROUP = (5, 0, 0)  # scene.compositing_node_group
COMPOSITOR_EFFECTS = (5, 3, 0)     # scene.compositor_effects (compositing_node_group deprecated)
LIGHT_EXPOSURE = (4, 5, 0)         # Light.exposure, .normalize, .use_temperature


def version() -> tuple:
    import bpy

    return tuple(bpy.app.version)


def at_least(v: tuple) -> bool:
    return version() >= tuple(v)


# ---------------------------------------------------------------- materials


def material_node_tree(mat):
    """The node tree Cycles renders ``mat`` with, or None (no material, no
    tree, or, in 4.x, nodes switched off)."""
    if mat is None:
        return None
    if not at_least(NODE_TREE_ALWAYS) and not mat.use_nodes:
        return None
    return mat.node_tree


def ensure_material_nodes(mat):
    """Give ``mat`` its node tree (Blender's default Principled BSDF setup
    for a new material) and return it: in 4.x this switches ``use_nodes``
    on; from 5.0 the tree is always there."""
    if not at_least(NODE_TREE_ALWAYS) and not mat.use_nodes:
        mat.use_nodes = True
    return mat.node_tree


# ---------------------------------------------------------------- lights


def has_light_exposure() -> bool:
    """Whether lights have ``exposure``, ``normalize`` and colour
    temperature (4.5 and newer)."""
    return at_least(LIGHT_EXPOSURE)


def light_power_scale(light) -> float:
    """2^exposure: the factor on ``light.energy`` (1 where lights have no
    exposure)."""
    return 2.0 ** float(light.exposure) if has_light_exposure() else 1.0


def light_normalized(light) -> bool:
    """Whether the light's power is spread over its area (always so where
    lights have no ``normalize`` switch)."""
    return bool(light.normalize) if has_light_exposure() else True


def light_colour(light) -> np.ndarray:
    """The light's RGB colour: ``color`` times its blackbody colour where the
    light uses a temperature."""
    colour = np.array(light.color[:3], dtype=np.float64)
    if has_light_exposure() and light.use_temperature:
        colour = colour * np.array(light.temperature_color[:3], dtype=np.float64)
    return colour


def set_light_exposure(light, exposure: float):
    """Set a light's exposure; a clear error where Blender has none."""
    if not has_light_exposure():
        raise RuntimeError(f"Blender {'.'.join(map(str, version()))} lights have no exposure setting "
                           f"(added in {'.'.join(map(str, LIGHT_EXPOSURE[:2]))})")
    light.exposure = float(exposure)


# ---------------------------------------------------------------- compositor


def uses_compositor_node_group() -> bool:
    return at_least(COMPOSITOR_NODE_GROUP)


def scene_compositor(scene):
    """The compositor node tree the scene renders through, or None."""
    if at_least(COMPOSITOR_EFFECTS):
        effect = scene.compositor_effects.active
        return effect.node_group if effect is not None else None
    if uses_compositor_node_group():
        return scene.compositing_node_group
    return scene.node_tree if scene.use_nodes else None


def new_compositor(scene, name: str):
    """A compositor node tree for ``scene``, made its compositor, and the
    socket its result goes to: ``(tree, output socket)``. 5.0+: a new node
    group with an Image output, set as ``scene.compositing_node_group``
    (5.3+: the node group of a new, active compositor effect of that name),
    result into its Group Output; 4.x: the scene's own tree
    (``use_nodes``), result into its Composite node."""
    import bpy

    if uses_compositor_node_group():
        tree = bpy.data.node_groups.new(name, "CompositorNodeTree")
        tree.interface.new_socket(name="Image", in_out="OUTPUT", socket_type="NodeSocketColor")
        out = tree.nodes.new("NodeGroupOutput")
        if at_least(COMPOSITOR_EFFECTS):
            effect = scene.compositor_effects.new(name)
            effect.node_group = tree
            scene.compositor_effects.active = effect
        else:
            scene.compositing_node_group = tree
        return tree, out.inputs[0]
    scene.use_nodes = True
    tree = scene.node_tree
    comp = next((n for n in tree.nodes if n.type == "COMPOSITE"), None) or tree.nodes.new("CompositorNodeComposite")
    return tree, comp.inputs["Image"]


def new_multiply_node(tree):
    """A colour Multiply node at full factor in a compositor tree:
    ``(node, input A, input B, output)``."""
    if uses_compositor_node_group():
        mix = tree.nodes.new("ShaderNodeMix")
        mix.data_type = "RGBA"
        mix.blend_type = "MULTIPLY"
        mix.inputs["Factor"].default_value = 1.0
        a = next(s for s in mix.inputs if s.identifier == "A_Color")
        b = next(s for s in mix.inputs if s.identifier == "B_Color")
        result = next(s for s in mix.outputs if s.identifier == "Result_Color")
        return mix, a, b, result
    mix = tree.nodes.new("CompositorNodeMixRGB")
    mix.blend_type = "MULTIPLY"
    mix.inputs[0].default_value = 1.0
    return mix, mix.inputs[1], mix.inputs[2], mix.outputs[0]
