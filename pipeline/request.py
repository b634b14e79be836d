"""What to bake, as plain values: the one description every way in fills.

The panel (scene properties), the headless command (``--flags``) and the
Python API all build a ``BakeRequest`` and hand it to ``BakeJob``
(``bake_job.py``), so the three ways in run the same code and give the same
pixels for the same settings and seed.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from ..core.settings import DEFAULT_QUALITY

MODES = ("shadow", "irradiance", "shadowmask")
FORMATS = ("exr", "png")
BACKENDS = ("auto", "embree", "bvh")
MAX_RESOLUTION = 16384


@dataclass
class BakeRequest:
    objects: list = field(default_factory=list)  # receiver object names
    lights: list | None = None  # light object names; None = every light found
    mode: str = "shadow"  # shadow | irradiance | shadowmask
    per_light: bool = False  # shadow mode: one image per light instead of combined
    resolution: int = 512  # texels per side, unless texel_density is set
    resolutions: dict = field(default_factory=dict)  # per-object override {name: N}
    texel_density: float = 0.0  # texels per metre (> 0 overrides resolution)
    uv_map: str = ""  # "" = "Lightmap" if present, else the active render UV map
    quality: str = DEFAULT_QUALITY  # one of core.settings.QUALITY_PRESETS
    epsilon: float | None = None  # overrides of the preset's tolerances
    nu: float | None = None
    mu: float | None = None
    seed: int = 0
    # Skip, per texel, a light whose unshadowed light there is below this
    # fraction of the texel's strongest light (0 = bake every light everywhere).
    light_threshold: float = 0.0
    margin: int = 16  # dilation margin in texels
    disk_sides: int = 16  # polygon sides for disk/ellipse area lights
    backend: str = "auto"  # visibility backend
    output_dir: str = ""  # "" = write no files
    create_output_dir: bool = False  # make a missing output folder (the panel does, like render output)
    file_format: str = "exr"
    half_float: bool = False  # EXR half instead of float
    png_bit_depth: int = 16
    overwrite: bool = False
    write_images: bool = True  # create/update Blender Image datablocks
    stats_path: str = ""  # "" = <output_dir>/<scene>_stats.json when writing files
    camera: bool = False  # bake the camera render pass instead of lightmaps
    chunk_points: int = 32768  # work unit; never changes the result
    workers: int = 0  # worker processes baking chunks (Embree only); 0 = all cores, 1 = in this process alone
    # Lightmapping around the bake (pipeline/lightmap_uvs, atlas, material_hookup, bake_digest):
    unwrap: bool = False  # give receivers without a "Lightmap" UV map one (Smart UV Project)
    atlas_size: int = 0  # > 0: pack every receiver into shared atlas pages of this many texels a side
    apply: bool = False  # wire the lightmaps into the receivers' materials after the bake
    save_blend: str = ""  # save the baked, hooked-up file here (never over the opened file)
    changed_only: bool = False  # skip receivers whose digest matches the previous bake's stats
    fix_seams: bool = True  # blend the texels on both sides of UV seams so no line shows
