"""Penumbra's core: Ouellette & Fiume's visible-domain approximation for
polygonal area lights, vectorised over shading points with numpy.

Nothing in this package imports ``bpy``: Blender-facing code lives in
``operators/`` and hands the core plain numpy arrays (see ``light.py`` for the
light model and ``visibility.py`` for the narrow visibility interface).
"""
