"""Penumbra: soft shadows from area and mesh lights, baked into lightmaps and
camera passes with Ouellette & Fiume's visible-domain approximation.

The Blender-facing parts are imported lazily in ``register`` so that the pure
numpy core (``core/``) can be imported and tested without Blender.
"""


def register():
    from . import ui

    ui.register()


def unregister():
    from . import ui

    ui.unregister()
