"""Every check a bake makes before any work, in one place.

Both jobs (``lightmap_job``, ``camera_job``) and the panel's ``precheck``
call these functions, so what the panel reports and what the bake refuses
cannot disagree. A check returns ``(severity, message)`` problems
("ERROR": the bake cannot run, "WARNING": it runs) or raises ``BakeError``
with the one-line message the user sees.
"""
from __future__ import annotations

import math
import os

import numpy as np

from ..core.points import raster
from ..core.settings import Settings
from . import outputs
from .enums import BACKENDS, FORMATS, MODES
from .request import DEFAULT_UV_MAP, MAX_MARGIN, MAX_RESOLUTION, MAX_WORKERS, MIN_ATLAS_SIZE, BakeRequest

UV_OVERLAP_WARN = 0.001  # warn when more than 0.1 % of a receiver's texels are claimed twice
SHADOWMASK_LIGHTS = 4  # one light per RGBA channel


class BakeError(Exception):
    """A bake that cannot run, with a one-line message for the user."""


def raise_errors(problems, warnings: list | None = None) -> None:
    """Raise the first ERROR of ``problems`` as a BakeError; append the
    WARNING messages to ``warnings``."""
    for severity, message in problems:
        if severity == "ERROR":
            raise BakeError(message)
    if warnings is not None:
        warnings.extend(m for s, m in problems if s == "WARNING")


# ---------------------------------------------------------------- the request alone


def settings_from_request(request: BakeRequest) -> Settings:
    overrides = {k: getattr(request, k) for k in ("epsilon", "nu", "mu") if getattr(request, k) is not None}
    try:
        return Settings.preset(request.quality, seed=int(request.seed),
                               light_threshold=float(request.light_threshold), **overrides)
    except (ValueError, TypeError) as exc:
        raise BakeError(str(exc)) from None


def validate_request(request: BakeRequest) -> None:
    """Checks that need no scene: a clear BakeError for each bad value."""
    if request.mode not in MODES:
        raise BakeError(f"unknown mode {request.mode!r}; choose one of {', '.join(MODES)}")
    if request.file_format not in FORMATS:
        raise BakeError(f"unknown file format {request.file_format!r}; choose exr or png")
    if request.backend not in BACKENDS:
        raise BakeError(f"unknown visibility backend {request.backend!r}; choose one of {', '.join(BACKENDS)}")
    for name, res in [("resolution", request.resolution), *request.resolutions.items()]:
        if not isinstance(res, (int, np.integer)) or not 1 <= res <= MAX_RESOLUTION:
            raise BakeError(f"resolution of {name!r} must be between 1 and {MAX_RESOLUTION} texels, got {res!r}")
    if request.texel_density < 0 or not math.isfinite(request.texel_density):
        raise BakeError(f"texel density must be positive, got {request.texel_density!r}")
    if not 0 <= request.margin <= MAX_MARGIN:
        raise BakeError(f"margin must be between 0 and {MAX_MARGIN} texels, got {request.margin!r}")
    if request.png_bit_depth not in (8, 16):
        raise BakeError(f"PNG bit depth must be 8 or 16, got {request.png_bit_depth!r}")
    if request.chunk_points < 1:
        raise BakeError("chunk_points must be at least 1")
    if not isinstance(request.workers, (int, np.integer)) or not 0 <= request.workers <= MAX_WORKERS:
        raise BakeError(f"workers must be 0 (automatic) or a process count up to {MAX_WORKERS}, "
                        f"got {request.workers!r}")
    if not (isinstance(request.light_threshold, (int, float)) and 0.0 <= request.light_threshold < 1.0):
        raise BakeError(f"light threshold must be a fraction in [0, 1), got {request.light_threshold!r}")
    if not isinstance(request.atlas_size, (int, np.integer)) or not (
            request.atlas_size == 0 or MIN_ATLAS_SIZE <= request.atlas_size <= MAX_RESOLUTION):
        raise BakeError(f"atlas size must be 0 (no atlas) or {MIN_ATLAS_SIZE}..{MAX_RESOLUTION} texels, "
                        f"got {request.atlas_size!r}")
    if request.unwrap and request.uv_map not in ("", DEFAULT_UV_MAP):
        raise BakeError(f"unwrapping makes the {DEFAULT_UV_MAP!r} UV map and bakes into it; "
                        f"leave the UV map ({request.uv_map!r}) empty")
    if request.save_blend and not request.apply:
        raise BakeError("saving a copy of the file is for the lightmaps wired in: turn on apply")
    settings_from_request(request)


# ---------------------------------------------------------------- folders


def resolve_output_dir(path: str) -> str:
    """The absolute folder a path names ("" stays ""). A "//" path while the
    .blend is unsaved stays as it is, so ``output_folder_problem`` names the
    unsaved file."""
    import bpy

    if not path:
        return ""
    if path.startswith("//") and not bpy.data.filepath:
        return path
    return os.path.abspath(bpy.path.abspath(path))


def _nearest_existing(path: str) -> str:
    """``path`` or its nearest ancestor that exists (where a missing folder
    would be created)."""
    probe = path
    while not os.path.exists(probe):
        parent = os.path.dirname(probe)
        if parent == probe:
            break
        probe = parent
    return probe


def output_folder_problem(path: str, create: bool = False, probe_write: bool = True) -> str | None:
    """Why ``path`` cannot take the bake's files, or None: an existing
    writable folder or, with ``create``, one that can be made in its
    nearest existing parent (as Blender's render output does). Nothing is
    made here: the folder is created when the bake finishes, so a refused or
    cancelled bake leaves nothing behind. ``probe_write`` tests writing with
    a real temporary file (permission bits lie for root and on network
    drives); without it (the panel, while drawing) ``os.access`` decides."""
    if path.startswith("//"):
        return (f"output folder {path!r} is relative to the .blend file, but the file is not saved; "
                "save the .blend first or choose an absolute folder")
    if not create and not os.path.exists(path):
        return f"output folder {path!r} does not exist; create it or choose another folder"
    probe = _nearest_existing(path)
    where = "" if probe == path else f" (needed to create {path!r})"
    if probe_write:
        try:
            outputs.check_output_dir(probe)
        except (OSError, ValueError) as exc:
            return f"{exc}{where}"
        return None
    if not os.path.isdir(probe):
        return f"output path {probe!r} is not a folder{where}"
    if not os.access(probe, os.W_OK | os.X_OK):
        return f"output folder {probe!r} is not writable{where}"
    return None


def check_output_folder(path: str, create: bool = False) -> None:
    """``output_folder_problem`` as a BakeError."""
    problem = output_folder_problem(path, create)
    if problem:
        raise BakeError(problem)


# ---------------------------------------------------------------- lights


def light_problems(lights: list, requested, skipped: list, mode: str, matched=None) -> list:
    """The problems of the usable ``lights`` found (names) for the
    ``requested`` names (None: every light), given the messages of the
    ``skipped`` candidates: none usable, a requested one missing, too many
    for a shadowmask. ``matched``: the names a request may use for the
    lights found (their own, their instancers'), default ``lights``."""
    if requested:
        named = set(lights) if matched is None else set(matched)
        missing = [n for n in requested if n not in named]
        if missing:
            return [("ERROR", f"no usable light named {', '.join(map(repr, missing))} "
                              "(an area light, a point, spot or sun light, or an emissive mesh with non-zero "
                              "area and emission)")]
    if not lights:
        which = f" among {', '.join(map(repr, requested))}" if requested else ""
        why = f" ({'; '.join(skipped)})" if skipped else ""
        return [("ERROR", f"no lights found{which}: add an area light, a point, spot or sun light, "
                          "or a mesh with an emissive material"
                          f" (zero-strength and zero-area lights are skipped){why}")]
    if mode == "shadowmask" and len(lights) > SHADOWMASK_LIGHTS:
        return [("ERROR", f"a shadowmask holds at most {SHADOWMASK_LIGHTS} lights (one per RGBA channel); "
                          f"{len(lights)} found — choose up to {SHADOWMASK_LIGHTS} with the light list")]
    return []


# ---------------------------------------------------------------- receivers


def receiver_problems(scene, request: BakeRequest, view_layer) -> tuple[list, list]:
    """(receiver objects that can be read, problems) for the objects the
    request names: none named, missing, not a mesh, not in the scene, no UV
    map (or not the one asked for); hidden ones are a warning."""
    import bpy

    if not request.objects:
        return [], [("ERROR", "no receivers chosen: select the mesh objects to bake lightmaps for")]
    objs, problems = [], []
    for name in request.objects:
        obj = bpy.data.objects.get(name) if isinstance(name, str) else name
        if obj is None:
            problems.append(("ERROR", f"no object named {name!r} in this file"))
        elif obj.type != "MESH":
            problems.append(("ERROR", f"receiver {obj.name!r} is a {obj.type.lower()}, not a mesh; "
                                      "lightmaps need a mesh with a UV map"))
        elif scene.objects.get(obj.name) is None:
            problems.append(("ERROR", f"receiver {obj.name!r} is not in scene {scene.name!r}"))
        elif request.unwrap and DEFAULT_UV_MAP not in obj.data.uv_layers and len(obj.data.polygons) == 0:
            problems.append(("ERROR", f"cannot unwrap receiver {obj.name!r}: its mesh {obj.data.name!r} has no faces"))
        elif request.unwrap and DEFAULT_UV_MAP not in obj.data.uv_layers:
            # The bake gives it its Lightmap map (lightmap_uvs); nothing to check yet.
            if not obj.visible_get(view_layer=view_layer):
                problems.append(("WARNING", f"receiver {obj.name!r} is hidden; it will be baked anyway"))
            objs.append(obj)
        elif len(obj.data.uv_layers) == 0:
            problems.append(("ERROR", f"receiver {obj.name!r} has no UV map; add one and unwrap it"))
        elif request.uv_map and request.uv_map not in obj.data.uv_layers:
            problems.append(("ERROR", f"receiver {obj.name!r} has no UV map {request.uv_map!r}"))
        else:
            if not obj.visible_get(view_layer=view_layer):
                problems.append(("WARNING", f"receiver {obj.name!r} is hidden; it will be baked anyway"))
            objs.append(obj)
    return objs, problems


def triangle_problems(name: str, positions, uvs, scale: float, normals=None) -> tuple[list, np.ndarray]:
    """([problems], (T,) degenerate mask) of one receiver's (T, 3, 3)
    world-space triangles and (T, 3, 2) UVs: NaN or infinite data, or
    triangles of zero area relative to ``scale`` (both errors)."""
    finite = np.all(np.isfinite(positions), axis=(1, 2)) & np.all(np.isfinite(uvs), axis=(1, 2))
    if normals is not None:
        finite &= np.all(np.isfinite(normals), axis=(1, 2))
    if not np.all(finite):
        return [("ERROR", f"receiver {name!r}: {int((~finite).sum())} of {len(finite)} triangles have NaN or "
                          "infinite positions, normals or UVs")], np.zeros(len(finite), bool)
    with np.errstate(invalid="ignore", over="ignore"):
        area2 = np.linalg.norm(np.cross(positions[:, 1] - positions[:, 0], positions[:, 2] - positions[:, 0]), axis=1)
    degenerate = ~(area2 > 1e-12 * scale * scale)
    if np.any(degenerate):
        return [("ERROR", f"receiver {name!r}: {int(degenerate.sum())} of {len(degenerate)} triangles have zero "
                          "area (merge by distance or dissolve degenerate faces)")], degenerate
    return [], degenerate


def uv_problems(name: str, uv_map: str, tri_uv: np.ndarray, overlap=None) -> list:
    """UV checks of one receiver's (T, 3, 2) triangle UVs: outside [0, 1]
    or no UV area (errors), ``overlap`` (the fraction of texels claimed
    twice, when estimated) above ``UV_OVERLAP_WARN`` (a warning)."""
    bad = raster.uv_out_of_range(tri_uv)
    if np.any(bad):
        return [("ERROR", f"receiver {name!r}: {int(np.count_nonzero(bad))} triangles of UV map {uv_map!r} "
                          "lie outside [0, 1]; pack the UVs into the unit square")]
    if not uv_area(tri_uv) > 0:
        return [("ERROR", f"receiver {name!r}: every triangle of UV map {uv_map!r} has zero UV area; unwrap it")]
    if overlap is not None and overlap > UV_OVERLAP_WARN:
        return [("WARNING", f"receiver {name!r}: about {overlap:.1%} of its texels are claimed by "
                            f"overlapping UVs in {uv_map!r}")]
    return []


def cross2(a, b) -> np.ndarray:
    """z of the cross product of 2-D vectors (numpy 2 refuses 2-D np.cross)."""
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def uv_area(tri_uv: np.ndarray) -> float:
    """Total UV area of (T, 3, 2) triangle UVs."""
    return float(0.5 * np.abs(cross2(tri_uv[:, 1] - tri_uv[:, 0], tri_uv[:, 2] - tri_uv[:, 0])).sum())


def occluder_problem(vertices) -> str | None:
    """Occluders with NaN or infinite vertices would poison every ray."""
    if not np.all(np.isfinite(vertices)):
        return "a shadow-casting object has NaN or infinite vertex coordinates; fix or hide it"
    return None
