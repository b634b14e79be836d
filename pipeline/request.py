"""What to bake, as plain values: the one description every way in fills.

The panel (scene properties), the headless command (``--flags``) and the
Python API (where it is also called ``api.BakeSettings``) all build a
``BakeRequest`` and hand it to a job (``job.create_job``), so the three ways
in run the same code and give the same pixels for the same settings and
seed. The defaults and limits of its values are declared here once.

Four fields may be None, "not said": the way in fills them (the API and the
panel from the add-on preferences, ``complete`` with the defaults below), so
a script can leave them to the preferences.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from ..core.settings import DEFAULT_QUALITY, Settings
from .enums import BACKENDS, FORMATS, MODES  # noqa: F401  (the choices, re-exported with the request)

MAX_RESOLUTION = 16384  # texels per side
DEFAULT_RESOLUTION = 512
DEFAULT_MARGIN = 16
MAX_MARGIN = 256  # texels of dilation past the UV islands
DEFAULT_CHUNK_POINTS = 32768
MIN_CHUNK_POINTS = 256  # the preference's lower limit (keeps a step worth its overhead)
MAX_WORKERS = 64
DEFAULT_OUTPUT_DIR = "//lightmaps/"  # the panel's default: next to the .blend
DEFAULT_TOLERANCES = Settings.preset(DEFAULT_QUALITY)  # the tolerances (epsilon, nu, mu) a new scene starts with
DEFAULT_UV_MAP = "Lightmap"  # the UV map baked into when none is named and the mesh has it
MIN_ATLAS_SIZE = 16  # texels a side of an atlas page


@dataclass
class BakeRequest:
    objects: list = field(default_factory=list)  # receiver object names
    lights: list | None = None  # light object names; None = every light found
    mode: str = "shadow"  # shadow | irradiance | shadowmask
    per_light: bool = False  # shadow mode: one image per light instead of combined
    resolution: int | None = None  # texels per side, unless texel_density is set; None = the preference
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
    margin: int = DEFAULT_MARGIN  # dilation margin in texels
    disk_sides: int = 16  # polygon sides for disk/ellipse area lights
    backend: str | None = None  # visibility backend; None = the preference
    output_dir: str = ""  # "" = write no files
    create_output_dir: bool = False  # make a missing output folder (the panel does, like render output)
    file_format: str = "exr"
    half_float: bool = False  # EXR half instead of float
    png_bit_depth: int = 16
    overwrite: bool = False
    # Create/update Blender Image datablocks; None = the way in decides (the
    # API: no; the panel and a job given the request as it is: yes).
    write_images: bool | None = None
    stats_path: str = ""  # "" = <output_dir>/<scene>_stats.json when writing files
    camera: bool = False  # bake the camera pass instead of lightmaps
    chunk_points: int | None = None  # work unit; never changes the result; None = the preference
    workers: int | None = None  # worker processes baking chunks (Embree only); 0 = all cores, 1 = in this process alone
    # Lightmapping around the bake (pipeline/lightmap_uvs, atlas, material_hookup, bake_digest):
    unwrap: bool = False  # give receivers without a "Lightmap" UV map one (Smart UV Project)
    atlas_size: int = 0  # > 0: pack every receiver into shared atlas pages of this many texels a side
    apply: bool = False  # wire the lightmaps into the receivers' materials after the bake
    save_blend: str = ""  # save the baked, hooked-up file here (never over the opened file)
    changed_only: bool = False  # skip receivers whose digest matches the previous bake's stats
    fix_seams: bool = True  # blend the texels on both sides of UV seams so no line shows
    # Bake the chunks on a Dask cluster: "tcp://HOST:PORT", or "local:N" for N
    # worker processes here; "" = this machine's cores; None = the preference.
    dask: str | None = None
    # "I/N": bake only tile I of N (rows of every receiver) into a partial
    # result for ``penumbra merge``; "" = the whole bake.
    tile: str = ""


@dataclass(frozen=True)
class Preferences:
    """The preference values a request falls back on (the add-on preferences
    have the same attribute names; these are their defaults)."""

    backend: str = "auto"
    chunk_points: int = DEFAULT_CHUNK_POINTS
    workers: int = 0
    default_resolution: int = DEFAULT_RESOLUTION
    dask: str = ""  # Dask scheduler address; "" = bake on this machine


def complete(request: BakeRequest, preferences=None, write_images: bool = True) -> BakeRequest:
    """``request`` with every None field filled: from ``preferences`` (any
    object with ``Preferences``' attributes) or the defaults, and
    ``write_images`` for an unsaid ``request.write_images``."""
    p = Preferences() if preferences is None else preferences
    fill = {
        "resolution": int(p.default_resolution),
        "backend": p.backend,
        "chunk_points": int(p.chunk_points),
        "workers": int(getattr(p, "workers", 0)),
        "dask": str(getattr(p, "dask", "") or ""),
        "write_images": write_images,
    }
    changes = {k: v for k, v in fill.items() if getattr(request, k) is None}
    return dataclasses.replace(request, **changes) if changes else request
