"""Blender glue with no UI: bake requests and their validation, gathering the scene into plain arrays, the lightmap and camera jobs, outputs, images."""
