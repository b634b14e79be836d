"""Bake an emissive object's emission with Cycles into a linear float picture.

For emission colours Penumbra cannot evaluate itself (procedural textures,
Mapping, Blackbody, colour mixes, ...): Cycles' EMIT bake pass writes the
emitted radiance (colour x strength) over the object's UV map, and the
emission-image path (``core/emission_texture.py``) then integrates that
picture as it integrates an Image Texture.

The bake runs in a temporary scene holding only the object, with a
temporary image and a temporary Image Texture node made active in each of
the object's materials; all of them are removed afterwards and each
material's active node is put back, so the user's scenes, selection, active
object, render engine and images are as they were.
"""
from __future__ import annotations

import numpy as np

# Emission needs no light paths: a few samples only average the shader over
# each texel's area.
BAKE_SAMPLES = 4
BAKE_SIZE = 256
# Texels of margin around UV islands, so Linear interpolation at an island's
# border reads the border's colour rather than the empty background.
BAKE_MARGIN = 2


def bake_emission(obj, uv_map: str, size: int = BAKE_SIZE):
    """(size, size, 3) linear RGB emitted radiance of the ORIGINAL object
    ``obj`` over its UV map ``uv_map`` (row 0 at v = 0), baked by Cycles."""
    import bpy

    scene = bpy.data.scenes.new("Penumbra emission bake")
    image = bpy.data.images.new("Penumbra emission bake", size, size, alpha=False, float_buffer=True)
    added = []  # (node tree, node, previously active node)
    try:
        image.colorspace_settings.name = "Non-Color"
        scene.render.engine = "CYCLES"
        scene.cycles.device = "CPU"
        scene.cycles.samples = BAKE_SAMPLES
        scene.cycles.use_adaptive_sampling = False
        scene.cycles.use_denoising = False
        scene.cycles.max_bounces = 0
        scene.render.bake.margin = BAKE_MARGIN
        scene.collection.objects.link(obj)
        layer = scene.view_layers[0]
        layer.objects.active = obj
        obj.select_set(True, view_layer=layer)  # selection is per view layer: the user's is untouched
        for mat in {s.material for s in obj.material_slots if s.material is not None and s.material.node_tree}:
            tree = mat.node_tree
            node = tree.nodes.new("ShaderNodeTexImage")
            node.image = image
            added.append((tree, node, tree.nodes.active))
            tree.nodes.active = node
        with bpy.context.temp_override(scene=scene, view_layer=layer, active_object=obj, object=obj,
                                       selected_objects=[obj], selected_editable_objects=[obj]):
            bpy.ops.object.bake(type="EMIT", uv_layer=uv_map, margin=BAKE_MARGIN, use_clear=True,
                                target="IMAGE_TEXTURES", use_selected_to_active=False)
        px = np.empty(size * size * 4, dtype=np.float32)
        image.pixels.foreach_get(px)
        return px.reshape(size, size, 4)[..., :3].astype(np.float64)
    finally:
        for tree, node, active in added:
            tree.nodes.remove(node)
            if active is not None:
                tree.nodes.active = active
        bpy.data.images.remove(image)
        bpy.data.scenes.remove(scene)
