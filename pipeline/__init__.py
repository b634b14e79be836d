"""Blender glue with no UI: the bake request, its validation and precheck,
gathering the scene, the job skeleton and its lightmap and camera jobs, the
modal driver, outputs."""
