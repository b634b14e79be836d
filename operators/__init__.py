"""Penumbra's operators: the Bake operator (``penumbra.bake``) and the
headless command (``blender --command penumbra``)."""
import bpy

from . import bake_operator, cli

classes = (*bake_operator.classes,)

_register_classes, _unregister_classes = bpy.utils.register_classes_factory(classes)


def register():
    _register_classes()
    cli.register()


def unregister():
    cli.unregister()
    _unregister_classes()
