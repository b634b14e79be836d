"""Every bpy.types class and entry point: scene settings, preferences, panels,
the Bake operator and the headless command; ``register`` attaches the settings
as ``Scene.penumbra``."""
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
    from ..core.parallel import process_pool

    process_pool.release_idle_workers()  # workers parked for the next bake
    cli.unregister()
    precheck_cache.remove_handlers()
    properties.detach()
    _unregister_classes()
