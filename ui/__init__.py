"""Penumbra's user interface: scene settings, add-on preferences, panels, the
Bake operator (``penumbra.bake``) and the headless command
(``blender --command penumbra``).

``register`` attaches the settings group as ``bpy.types.Scene.penumbra``.
"""
import bpy

from . import bake_operator, cli, panels, precheck_cache, preferences, properties

classes = (
    *properties.classes,
    *preferences.classes,
    *panels.classes,
    *bake_operator.classes,
)

_register_classes, _unregister_classes = bpy.utils.register_classes_factory(classes)


def register():
    _register_classes()
    properties.attach()
    precheck_cache.add_handlers()
    cli.register()


def unregister():
    cli.unregister()
    precheck_cache.remove_handlers()
    properties.detach()
    _unregister_classes()
