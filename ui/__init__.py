"""Penumbra's user interface: scene settings, add-on preferences and panels.

``register`` attaches the settings group as ``bpy.types.Scene.penumbra``.
"""
import bpy

from . import panels, preferences, properties

classes = (
    *properties.classes,
    *preferences.classes,
    *panels.classes,
)

_register_classes, _unregister_classes = bpy.utils.register_classes_factory(classes)


def register():
    _register_classes()
    properties.attach()
    panels.add_handlers()


def unregister():
    panels.remove_handlers()
    properties.detach()
    _unregister_classes()
